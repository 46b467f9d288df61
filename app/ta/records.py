"""The EC notification record: one signed JSON document per TA result, chained to the previous one.

Record fields (schema ``co2ta.ec-notification/3``; version 1 had no interval, version 2 no phase intervals):
``record_id``, ``sequence`` (1, 2, … in issue order), ``previous_record_sha256`` (SHA-256 of the previous
record's canonical JSON including its signature; ``null`` for the first), ``family_id``,
``manufacturer``, ``authority``, ``result_id``, ``submission_id``, ``input_sha256``, ``model_version``,
``policy`` (version, tolerance_pct, sampling_rate_pct), ``verdict`` (overall outcome and flags),
``cycles`` (per ``nedc_h`` / ``nedc_l``: declared_g_km, predicted_g_km, the prediction's 95 % interval_g_km,
deviation_pct, declared_in_interval, outcome, and ``phase_intervals_g_km``: the 95 % interval of each NEDC
phase, ``udc`` and ``eudc``; ``null`` for the vehicle a one-vehicle family does not have),
``draw`` (draw, sampled, reused, and the signed draw record with its signature, so the draw can be
recomputed), ``submitted_at``, ``completed_at``, ``issued_at`` (ISO 8601 UTC), ``key_id`` and finally
``signature``: Ed25519 over the canonical JSON of every other field (see ``app.ta.signing``).
"""

from __future__ import annotations

from datetime import datetime

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from app.canonical import canonical_json
from app.ta.sampling import SignedDraw, verify_draw
from app.ta.signing import ServiceKey, sha256_hex, verify_signature

RECORD_SCHEMA = "co2ta.ec-notification/3"
RECORD_CYCLE_FIELDS = (
    "declared_g_km", "predicted_g_km", "interval_g_km", "deviation_pct", "declared_in_interval", "outcome"
)


def build_record(
    *,
    key: ServiceKey,
    record_id: str,
    sequence: int,
    previous_record_sha256: str | None,
    result_id: str,
    submission_id: str,
    family_id: str,
    manufacturer: str | None,
    authority: str,
    input_sha256: str,
    model_version: str | None,
    verdict: dict,
    draw: SignedDraw,
    draw_reused: bool,
    submitted_at: datetime,
    completed_at: datetime,
    phase_intervals_g_km: dict[str, dict[str, list[float]] | None] | None = None,
) -> dict:
    """The signed record; ``phase_intervals_g_km`` maps an NEDC cycle to its phases' intervals (the result
    document's)."""
    unsigned = {
        "schema": RECORD_SCHEMA,
        "record_id": record_id,
        "sequence": sequence,
        "previous_record_sha256": previous_record_sha256,
        "family_id": family_id,
        "manufacturer": manufacturer,
        "authority": authority,
        "result_id": result_id,
        "submission_id": submission_id,
        "input_sha256": input_sha256,
        "model_version": model_version,
        "policy": verdict["policy"],
        "verdict": {"overall": verdict["overall"], "message": verdict["message"], "flags": verdict["flags"]},
        "cycles": {
            cycle: None if values is None else
            {name: values.get(name) for name in RECORD_CYCLE_FIELDS}
            | {"phase_intervals_g_km": (phase_intervals_g_km or {}).get(cycle)}
            for cycle, values in verdict["cycles"].items()
        },
        "draw": {
            "draw": draw.draw,
            "sampled": draw.sampled,
            "reused": draw_reused,
            "record": draw.record,
            "signature": draw.signature,
        },
        "submitted_at": submitted_at.isoformat(),
        "completed_at": completed_at.isoformat(),
        "issued_at": completed_at.isoformat(),
        "key_id": key.key_id,
    }
    return {**unsigned, "signature": key.sign(canonical_json(unsigned))}


def record_sha256(record: dict) -> str:
    return sha256_hex(canonical_json(record))


def verify_record(record: dict, public_key: Ed25519PublicKey) -> list[str]:
    """The problems found with a record (empty when its signature and its draw both verify)."""
    if problems := signature_problems(record, public_key):
        return problems
    draw = record["draw"]
    problems = verify_draw(public_key, draw["record"], draw["signature"], draw["draw"], draw["sampled"])
    if draw["record"]["family_id"] != record["family_id"]:
        problems.append("the draw belongs to another family")
    return problems


# A life-cycle step's record (``app.ta.lifecycle``), after a family's first EC record. Fields (schema
# ``co2ta.ec-case-step/1``): ``record_id``, ``family_id``, ``sequence`` (its place in the family's time
# line, the EC records included: 2, 3, …), ``step``, ``state`` (the case's state after it),
# ``first_record_id`` and ``first_record_sha256`` (the family's first EC record, never changed),
# ``previous_record_sha256`` (the family's previous record, signature included), ``result_id`` (the
# correlation the step follows), ``manufacturer``, ``actor`` (organisation, role, key id), ``vehicles``
# (per H / L: declared, predicted, official value and its source once known, the physical test and the
# deviation and verification factors once recorded), ``deviation_rule`` (``app.ta.policy.DEVIATION_RULE``,
# with ``provisional``) where a vehicle carries a De, ``reason``, ``policy`` (the life-cycle policy),
# ``issued_at``, ``key_id``, ``signature`` (Ed25519 over the canonical JSON of every other field).
STEP_RECORD_SCHEMA = "co2ta.ec-case-step/1"


def build_step_record(*, key: ServiceKey, **fields) -> dict:
    unsigned = {"schema": STEP_RECORD_SCHEMA, **fields, "key_id": key.key_id}
    return {**unsigned, "signature": key.sign(canonical_json(unsigned))}


def signature_problems(record: dict, public_key: Ed25519PublicKey) -> list[str]:
    unsigned = {name: value for name, value in record.items() if name != "signature"}
    if "signature" not in record or not verify_signature(public_key, canonical_json(unsigned), record["signature"]):
        return ["the record's signature does not verify with this public key"]
    return []


def verify_chain(records: list[dict], public_key: Ed25519PublicKey) -> list[str]:
    """The problems found with a family's time line of records, in order (empty when every record's
    signature verifies, the first is the family's EC record, and each step record points to it and to
    the record before it)."""
    if not records:
        return ["the chain holds no record"]
    return [
        f"record {position} ({record.get('record_id')}): {problem}"
        for position, (record, found) in enumerate(zip(records, chain_problems(records, public_key), strict=True), start=1)
        for problem in found
    ]


def chain_problems(records: list[dict], public_key: Ed25519PublicKey) -> list[list[str]]:
    """Per record of a family's time line (oldest first), the problems found with it."""
    first = records[0] if records else {}
    if first.get("schema") != RECORD_SCHEMA:
        return [[f"the first record is a {first.get('schema')!r}, not an EC record ({RECORD_SCHEMA})"]] * len(records)
    problems = []
    for position, record in enumerate(records, start=1):
        if record.get("schema") == RECORD_SCHEMA:
            found = verify_record(record, public_key)
        elif record.get("schema") == STEP_RECORD_SCHEMA:
            found = signature_problems(record, public_key)
            if record.get("first_record_sha256") != record_sha256(first):
                found.append("does not point to the family's first EC record")
            if record.get("previous_record_sha256") != record_sha256(records[position - 2]):
                found.append("does not link to the record before it")
            if record.get("sequence") != position:
                found.append(f"has sequence {record.get('sequence')} at place {position}")
        else:
            found = [f"unknown schema {record.get('schema')!r}"]
        if record.get("family_id") != first["family_id"]:
            found.append("belongs to another family")
        problems.append(found)
    return problems
