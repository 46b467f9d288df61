"""The verdict: is each declared NEDC value confirmed by the correlation?

Deviation per NEDC vehicle (H and L), as the official tool reports it:
``deviation_pct = (predicted / declared − 1) · 100`` — positive when the model predicts more CO2 than
the manufacturer declared. A deviation above the policy's tolerance (default 4 %) means the declared
value is not confirmed and a physical test may be requested; otherwise it is confirmed. A result whose
calibration failed its quality limits is flagged ``model_quality_failed`` instead of passing silently.
"""

from __future__ import annotations

import math

from app.config import VerdictPolicy

NEDC_CYCLES = ("nedc_h", "nedc_l")
CONFIRMED = "confirmed"
NOT_CONFIRMED = "not_confirmed"
NOT_DECLARED = "not_declared"
MODEL_QUALITY_FAILED = "model_quality_failed"
NOT_CONFIRMED_MESSAGE = "not confirmed: physical test may be requested"


def deviation_pct(predicted_g_km: float, declared_g_km: float) -> float:
    return (predicted_g_km / declared_g_km - 1.0) * 100.0


def cycle_verdict(predicted_g_km: float | None, declared_g_km: float | None, tolerance_pct: float) -> dict:
    if predicted_g_km is None or not declared_g_km or not math.isfinite(predicted_g_km):
        return {
            "declared_g_km": declared_g_km,
            "predicted_g_km": predicted_g_km,
            "deviation_pct": None,
            "outcome": NOT_DECLARED,
            "message": "no declared value to compare with",
        }
    deviation = deviation_pct(predicted_g_km, declared_g_km)
    confirmed = deviation <= tolerance_pct
    return {
        "declared_g_km": declared_g_km,
        "predicted_g_km": predicted_g_km,
        "deviation_pct": deviation,
        "outcome": CONFIRMED if confirmed else NOT_CONFIRMED,
        "message": "confirmed" if confirmed else NOT_CONFIRMED_MESSAGE,
    }


def decide(document: dict, policy: VerdictPolicy) -> dict:
    """The verdict for a correlation result document, with the policy that produced it."""
    cycles = {}
    for cycle in NEDC_CYCLES:
        values = document.get(cycle) or {}
        cycles[cycle] = cycle_verdict(
            values.get("co2_g_km"), values.get("declared_g_km"), policy.tolerance_pct
        )
    outcomes = {verdict["outcome"] for verdict in cycles.values()}
    failures = list(document.get("failures") or [])
    if failures:
        overall = MODEL_QUALITY_FAILED
    elif NOT_CONFIRMED in outcomes:
        overall = NOT_CONFIRMED
    elif outcomes == {CONFIRMED}:
        overall = CONFIRMED
    else:
        overall = NOT_DECLARED
    return {
        "overall": overall,
        "message": {
            CONFIRMED: "declared values confirmed",
            NOT_CONFIRMED: NOT_CONFIRMED_MESSAGE,
            MODEL_QUALITY_FAILED: "model quality limits failed: the declared values are not confirmed, "
            "physical test may be requested",
            NOT_DECLARED: "no declared values to compare with",
        }[overall],
        "cycles": cycles,
        "flags": [MODEL_QUALITY_FAILED] if failures else [],
        "failures": failures,
        "policy": policy.model_dump(),
    }
