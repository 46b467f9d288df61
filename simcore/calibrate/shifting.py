"""Calibration of the automatic shifting model: CMV and GSPV fitted on WLTP, chosen by the engine speed they
reproduce."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from simcore.gearshift.automatic import ShiftLimits, feasible_gears, fit_limits, predict_gears

# The common offsets of the limits tried [km/h]: a lead or lag of a few seconds of a WLTP acceleration.
LIMIT_OFFSETS_KMH = tuple(np.arange(-4.0, 4.01, 0.5))
# The minimum times in gear tried [s]: none, or a box that holds each gear it engages up to 4 s (the dev
# generator's boxes hold 3 s; GTR 15's manual gear use asks for at least 3 s per gear).
MIN_TIMES_IN_GEAR_S = (1, 2, 3, 4)


def calibrate_shifting(
    gears: np.ndarray,
    velocity_kmh: np.ndarray,
    wheel_power_kw: np.ndarray,
    gearbox_power_kw: np.ndarray,
    engine_speed_rpm: np.ndarray,
    svr: np.ndarray,
    min_driving_speed_rpm: float,
    full_load: tuple[np.ndarray, np.ndarray],
) -> tuple[ShiftLimits, dict[str, float], float]:
    """Fit both candidate models, each with every minimum time in gear (``MIN_TIMES_IN_GEAR_S``); keep the one
    whose predicted gears best reproduce the engine speed, its limits then moved together by the offset that
    reproduces the engine speed best.

    A box that holds each gear it engages for a few seconds passes its gears at that pace through a hard
    acceleration: without that minimum the limits fitted to its seconds come out too high (the seconds it held
    a gear just engaged look like seconds below the limit) and it holds a low gear on a light cruise.

    Each limit is fitted to classify the seconds that held or left a gear, not to reproduce the engine speed,
    which is what the CO2 follows; the official tool optimises its limits on the engine-speed error for that
    reason. A common offset (``LIMIT_OFFSETS_KMH``) does that with one parameter: it removes a systematic lead
    or lag of the predicted shifts (the box shifting up earlier than the data, lugging the engine).

    Returns the chosen limits, per candidate the mean absolute engine-speed error [rpm] on the moving samples
    (the selection score), and the offset [km/h].
    """
    n_gears = svr.size - 1
    feasible = feasible_gears(velocity_kmh, gearbox_power_kw, svr, min_driving_speed_rpm, *full_load)
    moving = (velocity_kmh > 0.0) & (engine_speed_rpm > 0.0)
    scores: dict[str, float] = {}

    def speed_error_rpm(limits: ShiftLimits) -> float:
        predicted = predict_gears(limits, velocity_kmh, wheel_power_kw, feasible)
        return float(np.mean(np.abs(velocity_kmh[moving] * (svr[predicted[moving]] - svr[gears[moving]]))))

    best, best_error = None, np.inf
    for kind in ("CMV", "GSPV"):
        for min_time_s in MIN_TIMES_IN_GEAR_S:
            limits = fit_limits(gears, velocity_kmh, wheel_power_kw, n_gears, kind, feasible, min_time_s)
            error = speed_error_rpm(limits)
            scores[kind] = min(scores.get(kind, np.inf), error)
            if error < best_error:
                best, best_error = limits, error
    offset = min(LIMIT_OFFSETS_KMH, key=lambda kmh: speed_error_rpm(shifted(best, kmh)))
    return shifted(best, offset), scores, float(offset)


def shifted(limits: ShiftLimits, offset_kmh: float) -> ShiftLimits:
    """Every up-shift and down-shift limit moved by ``offset_kmh`` (first gear's down-shift stays at 0)."""
    return replace(
        limits,
        up_kmh=tuple(u + offset_kmh for u in limits.up_kmh),
        down_kmh=(limits.down_kmh[0], *(d + offset_kmh for d in limits.down_kmh[1:])),
    )
