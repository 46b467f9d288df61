"""1 000 accepted submissions → 1 000 results, none lost, none duplicated (SQLite and PostgreSQL), with
the real input layer and real correlations run by a pool of worker processes.

The input is the vehicle H alone (a family of one vehicle, which the regulation allows) of a dev case
with a manual gearbox, whose calibration fits no automatic shift model, and the queue's work is the
same as for any case: its correlation took 0.11 s, the demo's vehicle H alone 0.18 s and the demo's
H + L family 0.36 s (2026-12-18, one BLAS thread). With the demo's vehicle H these 2 000 correlations
were a third of the suite's CPU.

``CO2TA_TEST_MANY_SUBMISSIONS`` lowers the count for a quick local run; CI uses the default."""

from __future__ import annotations

import json
import os
import time
from collections import Counter

import pytest
from helpers.shared_data import SHARED_DATA
from sqlalchemy import func, select

from app.db.models import Job, Result
from app.inputs import load_input, load_input_path
from app.jobs.worker import WorkerPool
from app.security import SERVICE
from app.services.submissions import submit

pytestmark = pytest.mark.slow
SUBMISSIONS = int(os.environ.get("CO2TA_TEST_MANY_SUBMISSIONS", "1000"))


# shared/ lies beside the repository (in a session and in CI alike)
MANUAL_CASE = SHARED_DATA / "dev-cases" / "case-006" / "case.xlsx"


@pytest.fixture(scope="module")
def case_json() -> bytes:
    case = json.loads(load_input_path(MANUAL_CASE, mode="declaration").canonical_json())
    assert case["drivetrain"]["gearbox_type"] == "manual"
    case["wltp_l"] = case["nedc_l"] = None
    return load_input(json.dumps(case).encode(), mode="declaration").canonical_json()


def test_every_accepted_submission_gets_exactly_one_result(session_factory, settings, case_json):
    settings = settings.model_copy(update={"lease_seconds": 30.0, "heartbeat_seconds": 5.0})
    with WorkerPool(settings, concurrency=2):
        job_ids = [
            submit(
                session_factory, settings, case_json, mode="declaration", principal=SERVICE,
                content_type="application/json",
            ).job_id
            for _ in range(SUBMISSIONS)
        ]
        deadline = time.monotonic() + 60 + SUBMISSIONS * 1.0
        while time.monotonic() < deadline:
            with session_factory() as session:
                unfinished = session.scalar(
                    select(func.count()).select_from(Job).where(Job.status.in_(("queued", "running")))
                )
            if unfinished == 0:
                break
            time.sleep(1)
    with session_factory() as session:
        statuses = Counter(session.scalars(select(Job.status)).all())
        result_ids = session.scalars(select(Result.id)).all()
    assert statuses == {"succeeded": SUBMISSIONS}
    assert len(result_ids) == len(set(result_ids)) == SUBMISSIONS
    assert set(result_ids) == set(job_ids)
