"""Engine: idle speed, full-load curve, engine speed and the power the engine must deliver.

Engine power = power into the clutch / converter + alternator power + mechanical auxiliaries
(Fontaras et al. 2018, §2.4). The auxiliaries are a torque proportional to the displacement,
0.175 N·m per litre + 0.2021 N·m, plus 0.0213 kW, while the engine runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AUXILIARY_TORQUE_NM_PER_LITRE = 0.175
AUXILIARY_TORQUE_NM = 0.2021
AUXILIARY_POWER_KW = 0.0213

# Normalised full-load curves (power / rated power against speed / rated speed), used when the
# manufacturer gives no T1 map. Shapes typical of each engine type, monotonic up to the rated point.
_NORMALISED_SPEED = np.array([0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2])
_NORMALISED_POWER = {
    "positive": np.array([0.10, 0.20, 0.32, 0.45, 0.58, 0.70, 0.81, 0.92, 1.0, 0.97, 0.88]),
    "compression": np.array([0.12, 0.27, 0.44, 0.60, 0.73, 0.84, 0.92, 0.97, 1.0, 0.93, 0.80]),
}


@dataclass(frozen=True)
class IdleModel:
    """Idle speed [rpm] hot, and its cold-start raise.

    While the coolant is below ``cold_limit_c`` the idle speed is raised linearly with the coolant
    temperature deficit, by ``cold_raise_rpm_per_k`` per kelvin below the limit.
    """

    hot_idle_rpm: float
    cold_limit_c: float = 0.0
    cold_raise_rpm_per_k: float = 0.0

    def idle_speed_rpm(self, coolant_temperature_c: np.ndarray) -> np.ndarray:
        deficit = np.maximum(self.cold_limit_c - np.asarray(coolant_temperature_c, dtype=float), 0.0)
        return self.hot_idle_rpm + self.cold_raise_rpm_per_k * deficit


def full_load_curve(
    ignition_type: str,
    max_power_kw: float,
    speed_at_max_power_rpm: float,
    speeds_rpm: tuple[float, ...] = (),
    powers_kw: tuple[float, ...] = (),
) -> tuple[np.ndarray, np.ndarray]:
    """The full-load curve (speeds [rpm], powers [kW]): the declared T1 map, or a normalised default."""
    if len(speeds_rpm) >= 2 and len(speeds_rpm) == len(powers_kw):
        return np.asarray(speeds_rpm, dtype=float), np.asarray(powers_kw, dtype=float)
    shape = _NORMALISED_POWER["compression" if ignition_type == "compression" else "positive"]
    return _NORMALISED_SPEED * speed_at_max_power_rpm, shape * max_power_kw


def full_load_extended_to_idle(
    speeds_rpm: tuple[float, ...] | list[float], powers_kw: tuple[float, ...] | list[float], idle_speed_rpm: float
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """A T1 map whose first speed lies above the idle speed, extended down to idle by one point at the
    torque of its first point (power proportional to speed): below its lowest measured speed an engine's
    full-load torque does not rise, and holding the power instead would give it more torque the slower
    it turns. A map that already reaches idle is returned as it is."""
    if not speeds_rpm or idle_speed_rpm >= speeds_rpm[0]:
        return tuple(speeds_rpm), tuple(powers_kw)
    idle_power_kw = powers_kw[0] * idle_speed_rpm / speeds_rpm[0]
    return (float(idle_speed_rpm), *speeds_rpm), (float(idle_power_kw), *powers_kw)


def full_load_power_kw(engine_speed_rpm: np.ndarray, curve: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Maximum engine power [kW] at each engine speed (linear interpolation, clamped at the ends)."""
    speeds, powers = curve
    return np.interp(np.asarray(engine_speed_rpm, dtype=float), speeds, powers)


def coupled_engine_speed_rpm(
    gearbox_speed_rpm: np.ndarray,
    slip_rpm: np.ndarray,
    launching: np.ndarray | None = None,
    launch_speed_rpm: float = 0.0,
) -> np.ndarray:
    """Engine speed [rpm] while coupled to the gearbox: gearbox speed + slip; while a manual car is
    launching, at least the launch speed (the driver slips the clutch above idle)."""
    coupled = np.asarray(gearbox_speed_rpm, dtype=float) + slip_rpm
    if launching is not None and launch_speed_rpm > 0.0:
        coupled = np.where(launching, np.maximum(coupled, launch_speed_rpm), coupled)
    return coupled


def engine_speed_rpm(
    coupled_speed_rpm: np.ndarray, idle_rpm: np.ndarray, clutch_disengaged: np.ndarray
) -> np.ndarray:
    """Engine speed [rpm] with the engine running: the coupled speed, never below idle; idle when
    disengaged (neutral, clutch open, standstill)."""
    return np.where(clutch_disengaged, idle_rpm, np.maximum(coupled_speed_rpm, idle_rpm))


def auxiliary_power_kw(engine_speed_rpm: np.ndarray, capacity_cc: float) -> np.ndarray:
    """Mechanical auxiliaries [kW] while the engine runs (0 when it is off, i.e. at 0 rpm)."""
    speed = np.asarray(engine_speed_rpm, dtype=float)
    torque = AUXILIARY_TORQUE_NM_PER_LITRE * capacity_cc / 1000.0 + AUXILIARY_TORQUE_NM
    return np.where(speed > 0.0, torque * speed * (2.0 * np.pi / 60.0) / 1000.0 + AUXILIARY_POWER_KW, 0.0)


def engine_inertia_power_kw(
    engine_speed_rpm: np.ndarray, times_s: np.ndarray, capacity_cc: float
) -> np.ndarray:
    """Power to accelerate the engine's rotating parts [kW].

    Inertia ≈ 0.05 kg·m² per litre of displacement (flywheel, crank train), a typical figure.
    """
    omega = np.asarray(engine_speed_rpm, dtype=float) * (2.0 * np.pi / 60.0)
    inertia = 0.05 * capacity_cc / 1000.0
    return inertia * omega * np.gradient(omega, times_s) / 1000.0


def mean_piston_speed_ms(engine_speed_rpm: np.ndarray, stroke_mm: float) -> np.ndarray:
    """Mean piston speed [m/s] = 2 · stroke · n / 60 = stroke[mm] · n / 30000."""
    return np.asarray(engine_speed_rpm, dtype=float) * stroke_mm / 30000.0


def brake_mean_effective_pressure_bar(
    engine_power_kw: np.ndarray, engine_speed_rpm: np.ndarray, capacity_cc: float
) -> np.ndarray:
    """BMEP [bar] of a four-stroke engine: 1.2e6 · P[kW] / (n[rpm] · V[cm³]); 0 where the engine is off."""
    speed = np.asarray(engine_speed_rpm, dtype=float)
    safe = np.where(speed > 0.0, speed, 1.0)
    return np.where(speed > 0.0, 1.2e6 * np.asarray(engine_power_kw, dtype=float) / (safe * capacity_cc), 0.0)
