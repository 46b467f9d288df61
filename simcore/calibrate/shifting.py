"""Calibration of the automatic shifting model: CMV and GSPV fitted on WLTP, chosen by engine speed."""

from __future__ import annotations

import numpy as np

from simcore.gearshift.automatic import ShiftLimits, feasible_gears, fit_limits, predict_gears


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
    """Fit both candidate models; keep the one whose predicted gears best reproduce the engine speed.

    Returns the chosen limits and, per candidate, the mean absolute engine-speed error [rpm] on the
    moving samples (the selection score).
    """
    n_gears = svr.size - 1
    feasible = feasible_gears(velocity_kmh, gearbox_power_kw, svr, min_driving_speed_rpm, *full_load)
    moving = (velocity_kmh > 0.0) & (engine_speed_rpm > 0.0)
    scores: dict[str, float] = {}
    best: ShiftLimits | None = None
    for kind in ("CMV", "GSPV"):
        limits = fit_limits(gears, velocity_kmh, wheel_power_kw, n_gears, kind, feasible)
        predicted = predict_gears(limits, velocity_kmh, wheel_power_kw, feasible)
        error = float(np.mean(np.abs(velocity_kmh[moving] * svr[predicted[moving]] - velocity_kmh[moving] * svr[gears[moving]])))
        scores[kind] = error
        if best is None or error < scores[best.kind]:
            best = limits
    assert best is not None
    return best, scores
