"""Clutch and torque converter: the speed difference between engine and gearbox input.

Both are described by the slip speed ``engine − gearbox input`` [rpm] and the power they dissipate.

* Torque converter: below the lock-up velocity (48 km/h, or while accelerating harder than
  0.3 m/s²) the converter slips, except in the gears from which the box locks it whatever the velocity
  (``locked_from_gear``: many boxes lock it from second or third gear on; read off the WLTP). The slip is
  modelled as a linear function of the transmitted power and the acceleration, calibrated on WLTP; where
  locked it is zero. Its efficiency follows the
  k-factor curve: the speed ratio ``gearbox / engine`` rises from the stall ratio to the lock-up ratio.
* Clutch (manual): engaged, no slip, except while launching in first gear, when the engine is held
  at the launch speed until the gearbox speed catches up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LOCKUP_VELOCITY_KMH = 48.0
LOCKUP_MAX_ACCELERATION_MS2 = 0.3
STALL_TORQUE_RATIO = 1.9
LOCKUP_SPEED_RATIO = 0.87


@dataclass(frozen=True)
class SlipModel:
    """Slip speed [rpm] = c0 + c_power · P_gearbox⁺ [kW] + c_accel · a⁺ [m/s²] where the coupling slips.

    ``lockup_velocity_kmh`` is where a torque converter locks, and ``locked_from_gear`` the lowest gear in which
    it is locked at any velocity (0: none); a clutch uses ``launch_speed_rpm`` as the minimum engine speed while
    launching instead.
    """

    kind: str  # "torque_converter" | "clutch" | "none"
    c0_rpm: float = 0.0
    c_power_rpm_per_kw: float = 0.0
    c_accel_rpm_per_ms2: float = 0.0
    lockup_velocity_kmh: float = LOCKUP_VELOCITY_KMH
    launch_speed_rpm: float = 0.0
    locked_from_gear: int = 0


def slipping(model: SlipModel, velocity_kmh: np.ndarray, acceleration_ms2: np.ndarray, gears: np.ndarray) -> np.ndarray:
    """Where the coupling slips (bool)."""
    v = np.asarray(velocity_kmh, dtype=float)
    if model.kind == "torque_converter":
        slips = (v > 0.0) & (
            (v < model.lockup_velocity_kmh) | (np.asarray(acceleration_ms2) > LOCKUP_MAX_ACCELERATION_MS2)
        )
        if model.locked_from_gear > 0:
            slips &= np.asarray(gears) < model.locked_from_gear
        return slips
    return np.zeros(v.shape, dtype=bool)


def slip_speed_rpm(
    model: SlipModel,
    velocity_kmh: np.ndarray,
    acceleration_ms2: np.ndarray,
    gearbox_power_kw: np.ndarray,
    gears: np.ndarray,
) -> np.ndarray:
    """Slip speed engine − gearbox [rpm] (≥ 0)."""
    slips = slipping(model, velocity_kmh, acceleration_ms2, gears)
    slip = (
        model.c0_rpm
        + model.c_power_rpm_per_kw * np.maximum(np.asarray(gearbox_power_kw, dtype=float), 0.0)
        + model.c_accel_rpm_per_ms2 * np.maximum(np.asarray(acceleration_ms2, dtype=float), 0.0)
    )
    return np.where(slips, np.maximum(slip, 0.0), 0.0)


def torque_converter_efficiency(speed_ratio: np.ndarray) -> np.ndarray:
    """Efficiency of the converter [-] from its speed ratio gearbox/engine (k-factor curve).

    The torque ratio falls linearly from the stall ratio at speed ratio 0 to 1 at the lock-up ratio
    (the coupling point); efficiency = torque ratio · speed ratio. Above the coupling point the converter
    transmits the torque unchanged, so its efficiency is the speed ratio itself (the slip power heats the
    oil); it reaches 1 only when locked.
    """
    ratio = np.clip(np.asarray(speed_ratio, dtype=float), 0.0, 1.0)
    torque_ratio = np.where(
        ratio < LOCKUP_SPEED_RATIO,
        STALL_TORQUE_RATIO + (1.0 - STALL_TORQUE_RATIO) * ratio / LOCKUP_SPEED_RATIO,
        1.0,
    )
    return np.clip(torque_ratio * ratio, 0.05, 1.0)


def coupling_power_in_kw(
    model: SlipModel, gearbox_power_kw: np.ndarray, gearbox_speed_rpm: np.ndarray, engine_speed_rpm: np.ndarray
) -> np.ndarray:
    """Power at the engine side of the clutch / converter [kW].

    For the converter the transmitted power is divided by the k-factor efficiency while it slips;
    a clutch transmits the power unchanged (its launch-slip losses are small and absorbed by calibration).
    """
    power = np.asarray(gearbox_power_kw, dtype=float)
    if model.kind != "torque_converter":
        return power
    engine = np.asarray(engine_speed_rpm, dtype=float)
    ratio = np.divide(gearbox_speed_rpm, engine, out=np.ones_like(engine), where=engine > 1.0)
    efficiency = torque_converter_efficiency(ratio)
    return np.where(power > 0.0, power / efficiency, power)
