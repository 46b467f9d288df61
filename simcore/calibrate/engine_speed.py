"""Identification of the engine-speed submodels: idle (hot and cold), thermostat, clutch / converter slip."""

from __future__ import annotations

import numpy as np

from simcore.calibrate.solvers import non_negative_least_squares
from simcore.clutch_tc import LOCKUP_VELOCITY_KMH, SlipModel, slipping
from simcore.engine import IdleModel

ENGINE_RUNNING_MIN_RPM = 100.0
# Within this of the idle speed the engine is taken to sit on its idle floor (a few times the speed noise).
IDLE_FLOOR_MARGIN_RPM = 50.0
# A converter slip this large while driving is a gear identified wrongly, not slip.
GEAR_STEP_OUTLIER_RPM = 1000.0
# A gear whose median slip below the lock-up velocity is under this share of the gearbox speed has its converter
# locked: a locked converter shows only the speed noise (±10 rpm, 0.5 % at 2000 rpm, ≈ 0 in a median), a slipping
# one 1-2 % at a steady cruise and several percent while accelerating.
LOCKED_SLIP_SHARE = 0.005
# Seconds a gear needs below the lock-up velocity for its converter to be judged.
MIN_LOCKUP_SECONDS = 10


def identify_thermostat_c(coolant_temperature_c: np.ndarray) -> float:
    """Warm coolant temperature [°C]: the median of the plateau within 6 K of the maximum."""
    temperature = np.asarray(coolant_temperature_c, dtype=float)
    peak = float(np.max(temperature))
    return float(np.median(temperature[temperature >= peak - 6.0]))


def identify_idle(
    velocity_kmh: np.ndarray,
    engine_speed_rpm: np.ndarray,
    coolant_temperature_c: np.ndarray,
    thermostat_c: float,
    declared_idle_rpm: float | None,
) -> IdleModel:
    """Hot idle speed from warm standstill, and the cold raise as a linear function of the coolant deficit.

    The cold limit is searched on a grid; for each candidate the raise per kelvin follows by least
    squares. Without warm standstill data the declared idle is used.
    """
    speed = np.asarray(engine_speed_rpm, dtype=float)
    temperature = np.asarray(coolant_temperature_c, dtype=float)
    idling = (np.asarray(velocity_kmh) <= 0.0) & (speed > ENGINE_RUNNING_MIN_RPM)
    warm = idling & (temperature >= thermostat_c - 10.0)
    if warm.sum() >= 5:
        hot_idle = float(np.median(speed[warm]))
    elif declared_idle_rpm:
        hot_idle = float(declared_idle_rpm)
    elif idling.any():
        hot_idle = float(np.percentile(speed[idling], 10))
    else:
        raise ValueError("the idle speed cannot be identified: no standstill with the engine running")
    cold = idling & ~warm
    if cold.sum() < 5:
        return IdleModel(hot_idle)
    excess = speed[cold] - hot_idle
    best = IdleModel(hot_idle)
    best_error = float(np.mean(excess**2))
    for limit in np.arange(30.0, thermostat_c + 0.1, 2.0):
        deficit = np.maximum(limit - temperature[cold], 0.0)
        denominator = float(deficit @ deficit)
        if denominator <= 0.0:
            continue
        slope = max(float(deficit @ excess) / denominator, 0.0)
        error = float(np.mean((excess - slope * deficit) ** 2))
        if error < best_error:
            best, best_error = IdleModel(hot_idle, float(limit), slope), error
    return best


def identify_slip(
    kind: str,
    velocity_kmh: np.ndarray,
    acceleration_ms2: np.ndarray,
    engine_speed_rpm: np.ndarray,
    gearbox_speed_rpm: np.ndarray,
    gearbox_power_kw: np.ndarray,
    gears: np.ndarray,
    idle_speed_rpm: np.ndarray,
) -> SlipModel:
    """Slip model from the measured speed difference engine − gearbox.

    Torque converter: non-negative least squares of the slip on [1, P⁺, a⁺] where it slips, on the
    seconds the engine runs above its idle speed: at the idle floor the engine speed is set by the idle
    governor, not by the converter (the model reproduces that floor itself). Where it slips: below the lock-up
    velocity, in the gears below the lowest one from which every gear holds it locked (``locked_from_gear``).
    Clutch: the median engine speed while launching in first gear below 12 km/h.
    """
    velocity = np.asarray(velocity_kmh, dtype=float)
    running = engine_speed_rpm > ENGINE_RUNNING_MIN_RPM
    if kind == "torque_converter":
        probe = SlipModel("torque_converter", lockup_velocity_kmh=LOCKUP_VELOCITY_KMH)
        above_idle = engine_speed_rpm > np.asarray(idle_speed_rpm, dtype=float) + IDLE_FLOOR_MARGIN_RPM
        mask = slipping(probe, velocity, acceleration_ms2, gears) & running & above_idle & (gears > 0) & (velocity > 2.0)
        locked_from = _locked_from_gear(engine_speed_rpm, gearbox_speed_rpm, gears, mask)
        if locked_from > 0:
            mask &= gears < locked_from
        if mask.sum() < 20:
            return SlipModel("torque_converter", lockup_velocity_kmh=LOCKUP_VELOCITY_KMH, locked_from_gear=locked_from)
        slip = engine_speed_rpm[mask] - gearbox_speed_rpm[mask]
        design = np.column_stack(
            [np.ones(mask.sum()), np.maximum(gearbox_power_kw[mask], 0.0), np.maximum(acceleration_ms2[mask], 0.0)]
        )
        # The slip is heavy-tailed by nature (hundreds of rpm while launching, nearly none once coupled):
        # only a full gear step, a mis-identified gear, is an outlier.
        keep = np.abs(slip) < GEAR_STEP_OUTLIER_RPM
        coefficients = non_negative_least_squares(design[keep], np.maximum(slip[keep], 0.0))
        return SlipModel("torque_converter", *map(float, coefficients), lockup_velocity_kmh=LOCKUP_VELOCITY_KMH,
                         locked_from_gear=locked_from)
    launching = running & (gears == 1) & (velocity > 0.0) & (velocity < 12.0) & (acceleration_ms2 > 0.0)
    launch = float(np.median(engine_speed_rpm[launching])) if launching.sum() >= 5 else 0.0
    return SlipModel("clutch", launch_speed_rpm=launch)


def _locked_from_gear(engine_speed_rpm, gearbox_speed_rpm, gears, below_lockup) -> int:
    """The lowest gear from which every gear judged (``MIN_LOCKUP_SECONDS``) keeps its converter locked below the
    lock-up velocity (``LOCKED_SLIP_SHARE``); 0 where the highest gear judged slips."""
    locked_from = 0
    for gear in sorted(np.unique(gears[below_lockup & (gears > 0)]), reverse=True):
        seconds = below_lockup & (gears == gear)
        if seconds.sum() < MIN_LOCKUP_SECONDS:
            continue
        share = np.median((engine_speed_rpm[seconds] - gearbox_speed_rpm[seconds]) / gearbox_speed_rpm[seconds])
        if share >= LOCKED_SLIP_SHARE:
            break
        locked_from = int(gear)
    return locked_from
