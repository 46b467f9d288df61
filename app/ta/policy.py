"""The verdict: is each declared NEDC value confirmed by the correlation?

Deviation per NEDC vehicle (H and L), as the official tool reports it:
``deviation_pct = (predicted / declared − 1) · 100`` — positive when the model predicts more CO2 than
the manufacturer declared. A deviation above the policy's tolerance (default 4 %) means the declared
value is not confirmed and a physical test may be requested; otherwise it is confirmed. A result whose
calibration failed its quality limits is flagged ``model_quality_failed`` instead of passing silently.

Each cycle's verdict carries the prediction's 95 % interval (``simcore.uncertainty``) and the deviation
interval it gives against the declared value. The decision stays the regulation's (the deviation against
the tolerance), and a "not confirmed" decision says whether the declared value lies inside the interval:
inside, the model cannot tell the declared value from its own prediction, and the exceedance may be model
error; outside, the declared value is below what the model predicts beyond its uncertainty. Policy version
2026.2 added the interval.

A family of one vehicle (the regulation allows an interpolation family of vehicle H alone, or of L
alone) is judged on that vehicle's NEDC: its declared value is the one required in type-approval mode
(``app.inputs.rules``), the vehicle it lacks is ``null`` in ``cycles``, and the message says so.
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


def cycle_verdict(
    predicted_g_km: float | None,
    declared_g_km: float | None,
    tolerance_pct: float,
    interval_g_km: list[float] | None = None,
) -> dict:
    interval = list(interval_g_km) if interval_g_km and all(v is not None for v in interval_g_km) else None
    if predicted_g_km is None or not declared_g_km or not math.isfinite(predicted_g_km):
        return {
            "declared_g_km": declared_g_km,
            "predicted_g_km": predicted_g_km,
            "interval_g_km": interval,
            "deviation_pct": None,
            "deviation_interval_pct": None,
            "declared_in_interval": None,
            "outcome": NOT_DECLARED,
            "message": "no declared value to compare with",
        }
    deviation = deviation_pct(predicted_g_km, declared_g_km)
    confirmed = deviation <= tolerance_pct
    inside = None if interval is None else interval[0] <= declared_g_km <= interval[1]
    message = "confirmed"
    if not confirmed:
        message = NOT_CONFIRMED_MESSAGE
        if inside is not None:
            message += (
                "; the declared value lies inside the prediction's 95 % interval (the exceedance may be model error)"
                if inside
                else "; the declared value lies below the prediction's 95 % interval"
            )
    return {
        "declared_g_km": declared_g_km,
        "predicted_g_km": predicted_g_km,
        "interval_g_km": interval,
        "deviation_pct": deviation,
        "deviation_interval_pct": None if interval is None else [deviation_pct(v, declared_g_km) for v in interval],
        "declared_in_interval": inside,
        "outcome": CONFIRMED if confirmed else NOT_CONFIRMED,
        "message": message,
    }


def decide(document: dict, policy: VerdictPolicy) -> dict:
    """The verdict for a correlation result document, with the policy that produced it."""
    cycles: dict[str, dict | None] = {}
    for cycle in NEDC_CYCLES:
        values = document.get(cycle)
        cycles[cycle] = None if values is None else cycle_verdict(
            values.get("co2_g_km"), values.get("declared_g_km"), policy.tolerance_pct, values.get("interval_g_km")
        )
    outcomes = {verdict["outcome"] for verdict in cycles.values() if verdict}
    failures = list(document.get("failures") or [])
    if failures:
        overall = MODEL_QUALITY_FAILED
    elif NOT_CONFIRMED in outcomes:
        overall = NOT_CONFIRMED
    elif outcomes == {CONFIRMED}:
        overall = CONFIRMED
    else:
        overall = NOT_DECLARED
    vehicles = [cycle[-1].upper() for cycle, verdict in cycles.items() if verdict]
    family = f" (a one-vehicle family: vehicle {vehicles[0]} only)" if len(vehicles) == 1 else ""
    return {
        "overall": overall,
        "message": {
            CONFIRMED: "declared values confirmed",
            NOT_CONFIRMED: NOT_CONFIRMED_MESSAGE,
            MODEL_QUALITY_FAILED: "model quality limits failed: the declared values are not confirmed, "
            "physical test may be requested",
            NOT_DECLARED: "no declared values to compare with",
        }[overall]
        + family,
        "vehicles": vehicles,
        "cycles": cycles,
        "flags": [MODEL_QUALITY_FAILED] if failures else [],
        "failures": failures,
        "policy": policy.model_dump(),
    }
