"""The random-sampling draw: one per vehicle family, derived from the service's signature.

How anyone recomputes a draw from its record and signature (base64 of the 64 signature bytes):
1. check the Ed25519 signature over the record's canonical JSON with the published public key;
2. for counter = 0, 1, 2, … compute SHA-256(signature bytes ‖ counter as 4 bytes big-endian) and walk
   its 32 bytes in order: the first byte below 200 gives ``draw = byte mod 100`` (bytes 200–255 are
   rejected, so each of 0–99 has probability exactly 1/100 — no modulo bias);
3. the family is sampled for a physical test when ``draw ≥ 100 − sampling_rate_pct`` (≥ 90 at 10 %).
Ed25519 signatures are deterministic, so the service cannot re-roll a record it has signed.
"""

from __future__ import annotations

import base64
import hashlib
from dataclasses import dataclass
from datetime import datetime

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from app.canonical import canonical_json
from app.ta.signing import ServiceKey, verify_signature

DRAW_RECORD_SCHEMA = "co2ta.family-draw/1"
_ACCEPTED_BYTE_LIMIT = 200  # the largest multiple of 100 not above 256


@dataclass(frozen=True)
class SignedDraw:
    record: dict
    signature: str
    draw: int
    sampled: bool


def draw_record(
    *,
    family_id: str,
    result_id: str,
    input_sha256: str,
    drawn_at: datetime,
    sampling_rate_pct: int,
    key_id: str,
) -> dict:
    return {
        "schema": DRAW_RECORD_SCHEMA,
        "family_id": family_id,
        "result_id": result_id,
        "input_sha256": input_sha256,
        "drawn_at": drawn_at.isoformat(),
        "sampling_rate_pct": sampling_rate_pct,
        "key_id": key_id,
    }


def draw_from_signature(signature: bytes) -> int:
    """An integer 0–99, uniform when the signature bytes are, by SHA-256 and rejection sampling."""
    counter = 0
    while True:
        digest = hashlib.sha256(signature + counter.to_bytes(4, "big")).digest()
        for byte in digest:
            if byte < _ACCEPTED_BYTE_LIMIT:
                return byte % 100
        counter += 1


def is_sampled(draw: int, sampling_rate_pct: int) -> bool:
    return draw >= 100 - sampling_rate_pct


def make_draw(key: ServiceKey, record: dict) -> SignedDraw:
    signature = key.sign(canonical_json(record))
    draw = draw_from_signature(base64.b64decode(signature))
    return SignedDraw(record, signature, draw, is_sampled(draw, record["sampling_rate_pct"]))


def verify_draw(
    public_key: Ed25519PublicKey, record: dict, signature: str, draw: int, sampled: bool
) -> list[str]:
    """The problems found with a claimed draw (empty when the signature, draw and decision all hold)."""
    if not verify_signature(public_key, canonical_json(record), signature):
        return ["the draw record's signature does not verify with this public key"]
    problems = []
    recomputed = draw_from_signature(base64.b64decode(signature))
    if recomputed != draw:
        problems.append(f"the draw is {draw} but the signature gives {recomputed}")
    if is_sampled(recomputed, record["sampling_rate_pct"]) != sampled:
        problems.append(
            f"sampled is {sampled} but draw {recomputed} at {record['sampling_rate_pct']} % says otherwise"
        )
    return problems
