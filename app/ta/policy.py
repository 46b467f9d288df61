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

from app.config import LifeCyclePolicy, VerdictPolicy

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


# After the verdict: which vehicle a sampled family tests, the official NEDC value, De and the verification
# factor (policy ``LifeCyclePolicy``, versioned; the states and who takes each step: ``app.ta.lifecycle``).
#
# The regulation: Regulation (EU) 1014/2010 Art. 5(b), as replaced by Art. 8 of Implementing Regulation
# (EU) 2017/1153, has Member States report "for each vehicle, the deviation factor (De) and the
# verification factor determined in accordance with point 3.2.8 of Annex I to Implementing Regulation (EU)
# 2017/1153" (2017/1152 for vans); Annex I point 3.2.6 of 2017/1152 selects a vehicle for one physical
# NEDC measurement (Annex XII to Regulation (EC) No 692/2008) when the random number is 90 to 99. The text
# of point 3.2.8 itself could not be read here, so ``DEVIATION_RULE`` is the provisional rule,
# marked provisional in every record that carries a De or a verification factor:
#   De = (NEDC measured − NEDC declared) / NEDC declared, rounded to ``deviation_decimals`` (4);
#   verification factor 1 where a randomly selected vehicle's measured value exceeds its declared value
#   by more than ``verification_tolerance_pct`` (4 %), else 0.
DEVIATION_RULE = {
    "point": "Implementing Regulation (EU) 2017/1153, Annex I, point 3.2.8",
    "formula": "De = (NEDC measured - NEDC declared) / NEDC declared; verification factor 1 where a randomly "
    "selected vehicle's measured value exceeds its declared value by more than the tolerance, else 0",
    "provisional": True,
    "why_provisional": "the text of point 3.2.8 could not be read; the rule of issue #38 is applied",
}
VEHICLES = ("H", "L")
OFFICIAL_SOURCES = ("declared", "correlation", "measured")


def vehicle_cycle(vehicle: str) -> str:
    return f"nedc_{vehicle.lower()}"


def tested_vehicle(draw: int, sampling_rate_pct: int, vehicles: list[str], policy: LifeCyclePolicy) -> str:
    """The vehicle a sampled family tests: ``policy.lower_draws_test`` for the lower half of the draws its
    sampling rate samples (90-94 at 10 %), the other vehicle for the upper half (95-99); a one-vehicle
    family tests its vehicle (``one_vehicle_family``). The rate is the draw's own, so a draw keeps its
    vehicle when the sampling rate changes later."""
    if len(vehicles) == 1:
        return vehicles[0]
    lower = policy.lower_draws_test
    return lower if draw < 100 - sampling_rate_pct / 2 else next(vehicle for vehicle in VEHICLES if vehicle != lower)


def deviation_factor(measured_g_km: float, declared_g_km: float, policy: LifeCyclePolicy) -> float:
    return round((measured_g_km - declared_g_km) / declared_g_km, policy.deviation_decimals)


def verification_factor(measured_g_km: float, declared_g_km: float, policy: LifeCyclePolicy) -> int:
    return int(measured_g_km > declared_g_km * (1.0 + policy.verification_tolerance_pct / 100.0))


def far_from_prediction(measured_g_km: float, predicted_g_km: float, policy: LifeCyclePolicy) -> bool:
    return abs(deviation_pct(measured_g_km, predicted_g_km)) > policy.far_from_prediction_pct


def confirmed_vehicles(verdict: dict) -> list[str]:
    """The vehicles whose declared value the correlation confirmed (none when the model failed its
    quality limits: then no declared value is confirmed)."""
    if verdict["overall"] == MODEL_QUALITY_FAILED:
        return []
    return [
        vehicle for vehicle in VEHICLES
        if (verdict["cycles"].get(vehicle_cycle(vehicle)) or {}).get("outcome") == CONFIRMED
    ]  # fmt: skip


def official_value(
    cycle: dict, *, confirmed: bool, measured_g_km: float | None, correlation_accepted: bool
) -> tuple[float | None, str | None]:
    """The official NEDC CO2 of one vehicle (what enters the certificate of conformity and the monitoring
    data) and where it comes from (``OFFICIAL_SOURCES``), or ``(None, None)`` while not yet known:

    - its declared value when the correlation confirmed it (a random test then gives De and the
      verification factor, which correct the fleet, not the vehicle);
    - otherwise the measured value once a physical test of it is recorded (the test the manufacturer
      requested, or the random one);
    - otherwise the correlation value when the manufacturer accepted it, or when its family was sampled
      and the random test is of the other vehicle (``correlation_accepted``).
    """
    if confirmed:
        return cycle["declared_g_km"], "declared"
    if measured_g_km is not None:
        return measured_g_km, "measured"
    if correlation_accepted:
        return cycle["predicted_g_km"], "correlation"
    return None, None
