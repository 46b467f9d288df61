"""Calibration of the automatic shifting model: CMV and GSPV, plain and cold/hot, fitted on WLTP and chosen by
the engine speed they reproduce."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from simcore.gearshift.automatic import (
    COLD_HOT_TRANSITION_S,
    ShiftLimits,
    feasible_gears,
    fit_limits,
    predict_gears,
)

# A cold/hot model must cut the plain model's engine-speed error by at least 15 % to be chosen.
COLD_HOT_MARGIN = 1.0 / 0.85


def calibrate_shifting(
    gears: np.ndarray,
    velocity_kmh: np.ndarray,
    wheel_power_kw: np.ndarray,
    gearbox_power_kw: np.ndarray,
    engine_speed_rpm: np.ndarray,
    svr: np.ndarray,
    min_driving_speed_rpm: float,
    full_load: tuple[np.ndarray, np.ndarray],
) -> tuple[ShiftLimits, dict[str, float]]:
    """Fit the four candidate models; keep the one whose predicted gears best reproduce the engine speed.

    The cold/hot variants fit their cold limits on the first ``COLD_HOT_TRANSITION_S`` seconds (gears
    without a shift there keep the plain model's limits) and their hot limits on the rest.

    Returns the chosen limits and, per candidate, the mean absolute engine-speed error [rpm] on the
    moving samples (the selection score).
    """
    n_gears = svr.size - 1
    feasible = feasible_gears(velocity_kmh, gearbox_power_kw, svr, min_driving_speed_rpm, *full_load)
    moving = (velocity_kmh > 0.0) & (engine_speed_rpm > 0.0)
    scores: dict[str, float] = {}
    cold = np.arange(velocity_kmh.size) < COLD_HOT_TRANSITION_S
    candidates = []
    for kind in ("CMV", "GSPV"):
        plain = fit_limits(gears, velocity_kmh, wheel_power_kw, n_gears, kind, feasible)
        hot = fit_limits(gears[~cold], velocity_kmh[~cold], wheel_power_kw[~cold], n_gears, kind, feasible[~cold], plain)
        cold_limits = fit_limits(gears[cold], velocity_kmh[cold], wheel_power_kw[cold], n_gears, kind, feasible[cold], plain)
        candidates += [plain, replace(hot, kind=f"{kind}_Cold_Hot", cold=cold_limits, transition_s=COLD_HOT_TRANSITION_S)]
    for limits in candidates:
        predicted = predict_gears(limits, velocity_kmh, wheel_power_kw, feasible)
        error = float(np.mean(np.abs(velocity_kmh[moving] * (svr[predicted[moving]] - svr[gears[moving]]))))
        scores[limits.kind] = error
    # A cold/hot variant has twice the limits of its plain model: it must earn them with a clearly better
    # fit, not an in-sample gain that need not carry over to the NEDC.
    effective = {k: v * (COLD_HOT_MARGIN if k.endswith("_Cold_Hot") else 1.0) for k, v in scores.items()}
    best = min(candidates, key=lambda limits: effective[limits.kind])
    return best, scores
