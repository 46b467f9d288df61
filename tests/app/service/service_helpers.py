"""Rows and documents the result and outbox tests build on (imported by name: this folder is on the path)."""

from __future__ import annotations

import hashlib

from app.db.models import Submission
from app.jobs import queue
from app.services.submissions import manufacturer_of

FAMILY = "IP-10-WMI-2017-0001"


def correlation_document(predicted_h=121.0, declared_h=120.0, failures=()):
    """A result document in the shape ``app.correlation.run_correlation`` returns."""
    return {
        "family_id": FAMILY,
        "model_version": "test-model",
        "engineering": False,
        "nedc_h": {
            "co2_g_km": predicted_h,
            "declared_g_km": declared_h,
            "phases_g_km": {"udc": 150.0, "eudc": 100.0},
        },
        "nedc_l": {"co2_g_km": 99.0, "declared_g_km": 101.0, "phases_g_km": {"udc": 120.0, "eudc": 85.0}},
        "deviation_pct": {"nedc_h": (predicted_h / declared_h - 1) * 100, "nedc_l": (99.0 / 101.0 - 1) * 100},
        "failures": list(failures),
    }


def claimed_job(session_factory, mode="ta", family_id=FAMILY, raw=b"{}") -> queue.ClaimedJob:
    queued_job(session_factory, mode, family_id, raw)
    return queue.claim(session_factory, "worker-test", 30)


def queued_job(session_factory, mode="ta", family_id=FAMILY, raw=b"{}") -> str:
    """A stored submission (a stand-in input) and its queued job's id."""
    with session_factory.begin() as session:
        submission = Submission(
            mode=mode,
            family_id=family_id,
            manufacturer=manufacturer_of(family_id),
            source_format="json",
            raw_input=raw,
            canonical_sha256=hashlib.sha256(raw).hexdigest(),
            canonical_json=raw,
            input_sha256=hashlib.sha256(raw).hexdigest(),
            warnings=[],
        )
        session.add(submission)
        session.flush()
        return queue.enqueue(session, submission.id, 3)
