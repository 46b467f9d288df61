"""Calibration of the automatic shifting model: CMV and GSPV fitted on WLTP, chosen by the engine speed they
reproduce.

The limits are fitted for the cycle they predict. A WLTP test is mostly transient, and its few steady seconds
decide little of a limit fitted to count every second alike; the NEDC is one third steady cruises, where a limit
extrapolated from the WLTP's accelerations to a cruise's light load puts the box in its higher gear: on the dev
generator's automatics the predicted gear at the WLTP's own steady 60-80 km/h ran 0.1-0.3 gears above the
measured one on 6 of 10 vehicles (40-150 rpm low; below on none), and the NEDC's EUDC came out 2.5 % low on average (its WLTP phases within 0.7 %).
Each second therefore counts in the limits' fit with the weight that makes the test's seconds, by operating
class (velocity band and steady, accelerating or braking: ``operating_class``), distributed as the NEDC's
(``operating_weights``; importance weights, the correction of a covariate shift between training and prediction).
So weighted, the dev automatics' EUDC came out −0.96 % on average (UDC −0.42 %, σ 2.49 % against 2.86 %), their
WLTP self-checks 0.5 % higher (high phase +1.45 % against +0.73 %: the limits now suit the NEDC's driving, not the
WLTP's); on a synthetic box whose limits saturate with the load the NEDC's engine-speed error fell from 126 to
24 rpm (``tests/simcore/test_gearshift.py``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from simcore.gearshift.automatic import ShiftLimits, feasible_gears, fit_limits, predict_gears
from simcore.vehicle import acceleration_ms2

# The common offsets of the limits tried [km/h]: a lead or lag of a few seconds of a WLTP acceleration.
LIMIT_OFFSETS_KMH = tuple(np.arange(-4.0, 4.01, 0.5))
# The minimum times in gear tried [s]: none, or a box that holds each gear it engages up to 4 s (the dev
# generator's boxes hold 3 s; GTR 15's manual gear use asks for at least 3 s per gear).
MIN_TIMES_IN_GEAR_S = (1, 2, 3, 4)
# The operating classes (``operating_class``), set before any fit and not fitted: velocity bands [km/h], and
# braking, steady and accelerating [m/s²]. Narrower classes make noisier weights (``docs/benchmarks.md``).
VELOCITY_BANDS_KMH = (0.0, 20.0, 40.0, 60.0, 80.0, 100.0)
ACCELERATION_BANDS_MS2 = (-0.1, 0.1)


def operating_class(velocity_kmh: np.ndarray) -> np.ndarray:
    """Each second's operating class [int] of a trace at 1 Hz: its velocity band (``VELOCITY_BANDS_KMH``, the
    last open above) times the acceleration classes plus its acceleration class (``ACCELERATION_BANDS_MS2``)."""
    velocity = np.asarray(velocity_kmh, dtype=float)
    acceleration = acceleration_ms2(np.arange(velocity.size, dtype=float), velocity)
    band = np.clip(np.searchsorted(VELOCITY_BANDS_KMH, velocity, side="right") - 1, 0, len(VELOCITY_BANDS_KMH) - 1)
    return band * (len(ACCELERATION_BANDS_MS2) + 1) + np.searchsorted(ACCELERATION_BANDS_MS2, acceleration)


def operating_weights(velocity_kmh: np.ndarray, target_velocity_kmh: np.ndarray) -> np.ndarray:
    """Importance weights [-] of a trace's seconds at 1 Hz: the target's share of moving seconds in each second's
    operating class over the trace's own (``operating_class``); 0 at standstill and in a class the target never
    drives in."""
    velocity = np.asarray(velocity_kmh, dtype=float)
    target = np.asarray(target_velocity_kmh, dtype=float)
    n_classes = len(VELOCITY_BANDS_KMH) * (len(ACCELERATION_BANDS_MS2) + 1)
    classes = operating_class(velocity)
    moving = velocity > 0.0

    def shares(classes_of_moving: np.ndarray) -> np.ndarray:
        return np.bincount(classes_of_moving, minlength=n_classes) / max(classes_of_moving.size, 1)

    own = shares(classes[moving])
    ratio = np.divide(shares(operating_class(target)[target > 0.0]), own, out=np.zeros(n_classes), where=own > 0.0)
    return np.where(moving, ratio[classes], 0.0)


def calibrate_shifting(
    gears: np.ndarray,
    velocity_kmh: np.ndarray,
    wheel_power_kw: np.ndarray,
    gearbox_power_kw: np.ndarray,
    engine_speed_rpm: np.ndarray,
    svr: np.ndarray,
    min_driving_speed_rpm: float,
    full_load: tuple[np.ndarray, np.ndarray],
    target_velocity_kmh: np.ndarray,
) -> tuple[ShiftLimits, dict[str, float], float]:
    """Fit both candidate models, each with every minimum time in gear (``MIN_TIMES_IN_GEAR_S``), the seconds
    weighted towards the operating classes of the cycle to predict (``target_velocity_kmh``, 1 Hz;
    ``operating_weights``); keep the one whose predicted gears best reproduce the engine speed, its limits then
    moved together by the offset that reproduces the engine speed best.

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
    weights = operating_weights(velocity_kmh, target_velocity_kmh)

    def speed_error_rpm(limits: ShiftLimits) -> float:
        predicted = predict_gears(limits, velocity_kmh, wheel_power_kw, feasible)
        return float(np.mean(np.abs(velocity_kmh[moving] * (svr[predicted[moving]] - svr[gears[moving]]))))

    best, best_error = None, np.inf
    for kind in ("CMV", "GSPV"):
        for min_time_s in MIN_TIMES_IN_GEAR_S:
            limits = fit_limits(gears, velocity_kmh, wheel_power_kw, n_gears, kind, feasible, min_time_s, weights)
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
