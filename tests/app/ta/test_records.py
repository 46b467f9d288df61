"""EC records: signed over canonical JSON, chained by hash, with a draw anyone can recompute."""

from __future__ import annotations

import copy
import os
from datetime import UTC, datetime
from multiprocessing import get_context

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from app.canonical import canonical_json
from app.config import VerdictPolicy
from app.ta.policy import decide
from app.ta.records import build_record, record_sha256, verify_record
from app.ta.sampling import draw_record, make_draw
from app.ta.signing import ServiceKey, load_or_create_key, load_public_key

KEY = ServiceKey(Ed25519PrivateKey.generate())
NOW = datetime(2026, 12, 13, 12, 0, tzinfo=UTC)


def a_record(sequence=1, previous=None) -> dict:
    verdict = decide(
        {
            "nedc_h": {"co2_g_km": 121.0, "declared_g_km": 120.0, "interval_g_km": [117.0, 125.0]},
            "nedc_l": {"co2_g_km": 99.0, "declared_g_km": 101.0},
        },
        VerdictPolicy(),
    )
    draw = make_draw(
        KEY,
        draw_record(
            family_id="IP-10-WMI-1",
            result_id="r1",
            input_sha256="a" * 64,
            drawn_at=NOW,
            sampling_rate_pct=10,
            key_id=KEY.key_id,
        ),
    )
    return build_record(
        key=KEY,
        record_id=f"record-{sequence}",
        sequence=sequence,
        previous_record_sha256=previous,
        result_id="r1",
        submission_id="s1",
        family_id="IP-10-WMI-1",
        manufacturer="ACME",
        authority="TAA",
        input_sha256="a" * 64,
        model_version="m1",
        verdict=verdict,
        draw=draw,
        draw_reused=False,
        submitted_at=NOW,
        completed_at=NOW,
        phase_intervals_g_km={"nedc_h": {"udc": [130.0, 142.0], "eudc": [108.0, 114.0]}},
    )


def test_a_record_verifies_with_the_public_key_and_names_what_it_states():
    record = a_record()
    assert verify_record(record, KEY.public_key) == []
    assert record["cycles"]["nedc_h"]["outcome"] == "confirmed"
    assert record["cycles"]["nedc_h"]["interval_g_km"] == [117.0, 125.0]
    assert record["cycles"]["nedc_h"]["declared_in_interval"] is True
    assert record["cycles"]["nedc_h"]["phase_intervals_g_km"] == {"udc": [130.0, 142.0], "eudc": [108.0, 114.0]}
    assert record["cycles"]["nedc_l"]["phase_intervals_g_km"] is None
    assert record["schema"] == "co2ta.ec-notification/3"
    assert record["draw"]["record"]["family_id"] == record["family_id"]
    published = load_public_key(KEY.public_description()["public_key_pem"])
    assert verify_record(record, published) == []
    assert verify_record(record, load_public_key(KEY.public_description()["public_key_base64"])) == []


def test_any_edit_breaks_the_signature():
    record = a_record()
    for path, value in (("manufacturer", "OTHER"), ("previous_record_sha256", "b" * 64)):
        edited = copy.deepcopy(record)
        edited[path] = value
        assert verify_record(edited, KEY.public_key)
    edited = copy.deepcopy(record)
    edited["cycles"]["nedc_h"]["deviation_pct"] = 0.0
    assert verify_record(edited, KEY.public_key)
    assert verify_record(record, ServiceKey(Ed25519PrivateKey.generate()).public_key)


def test_the_chain_hash_covers_the_signed_record():
    first = a_record()
    second = a_record(2, record_sha256(first))
    assert second["previous_record_sha256"] == record_sha256(first) != record_sha256(second)
    assert canonical_json({"b": 1, "a": [1.5, "é"]}) == '{"a":[1.5,"é"],"b":1}'.encode()


def _load_key(path: str) -> str:
    return load_or_create_key(__import__("pathlib").Path(path)).key_id


def test_processes_racing_to_create_the_key_end_up_with_one_key(tmp_path):
    path = tmp_path / "keys" / "signing-key.pem"
    with get_context("spawn").Pool(4) as pool:
        key_ids = pool.map(_load_key, [str(path)] * 8)
    assert len(set(key_ids)) == 1
    assert oct(os.stat(path).st_mode & 0o777) == "0o600"
