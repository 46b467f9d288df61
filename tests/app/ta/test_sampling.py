"""The family draw: uniform over 0–99, 10 % sampled, recomputable and not re-rollable."""

from __future__ import annotations

import base64
import hashlib
from datetime import UTC, datetime

import numpy as np
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from scipy import stats

from app.ta.sampling import draw_from_signature, draw_record, is_sampled, make_draw, verify_draw
from app.ta.signing import ServiceKey

# A fixed key, so that the 100 000-family test judges the draw rule and not the luck of one key: with a
# fresh key each run, the ±0.3 % bound (3.2 standard deviations) fails one run in about 600 by chance.
KEY = ServiceKey(Ed25519PrivateKey.from_private_bytes(hashlib.sha256(b"co2ta draw uniformity test").digest()))


def a_record(family_id: str, result_id: str = "result-1") -> dict:
    return draw_record(
        family_id=family_id,
        result_id=result_id,
        input_sha256=hashlib.sha256(family_id.encode()).hexdigest(),
        drawn_at=datetime(2026, 12, 13, 12, 0, tzinfo=UTC),
        sampling_rate_pct=10,
        key_id=KEY.key_id,
    )


def test_draws_over_100_000_families_are_uniform_and_sample_ten_percent():
    draws = np.array([make_draw(KEY, a_record(f"IP-{n:06d}-WMI-1")).draw for n in range(100_000)])
    assert draws.min() == 0 and draws.max() == 99
    sampled_share = np.mean(draws >= 90)
    assert abs(sampled_share - 0.10) <= 0.003
    counts = np.bincount(draws, minlength=100)
    assert stats.chisquare(counts).pvalue > 0.001


def test_rejection_skips_bytes_that_would_bias_the_draw():
    # Find a signature whose first digest byte is rejected (>= 200): the draw must come from a later byte.
    for n in range(10_000):
        signature = n.to_bytes(64, "big")
        digest = hashlib.sha256(signature + (0).to_bytes(4, "big")).digest()
        if digest[0] >= 200:
            accepted = next(byte for byte in digest if byte < 200)
            assert draw_from_signature(signature) == accepted % 100
            return
    raise AssertionError("no signature with a rejected first byte found")


def test_sampled_threshold_follows_the_rate():
    assert [is_sampled(draw, 10) for draw in (0, 89, 90, 99)] == [False, False, True, True]
    assert not any(is_sampled(draw, 0) for draw in range(100))
    assert all(is_sampled(draw, 100) for draw in range(100))


def test_a_draw_verifies_and_tampering_is_found():
    signed = make_draw(KEY, a_record("IP-000001-WMI-1"))
    assert verify_draw(KEY.public_key, signed.record, signed.signature, signed.draw, signed.sampled) == []
    assert verify_draw(
        KEY.public_key, signed.record, signed.signature, (signed.draw + 1) % 100, signed.sampled
    )
    assert verify_draw(KEY.public_key, signed.record, signed.signature, signed.draw, not signed.sampled)
    edited = {**signed.record, "family_id": "IP-000002-WMI-1"}
    assert verify_draw(KEY.public_key, edited, signed.signature, signed.draw, signed.sampled)
    other_key = ServiceKey(Ed25519PrivateKey.generate()).public_key
    assert verify_draw(other_key, signed.record, signed.signature, signed.draw, signed.sampled)


def test_signing_the_same_record_again_gives_the_same_draw():
    record = a_record("IP-000003-WMI-1")
    assert make_draw(KEY, record) == make_draw(KEY, dict(record))
    assert base64.b64decode(make_draw(KEY, record).signature) != b""
