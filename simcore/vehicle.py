"""Vehicle longitudinal dynamics: acceleration, road load, motive force and power.

Motive force (Fontaras et al. 2018 §2.4; CO2MPAS ``vehicle.py``), v in km/h, a in m/s², φ the slope:

    F = f0·cos φ + f1·v + f2·v² + m·g·sin φ + m·(1 + i)·a,    P [kW] = F · (v / 3.6) / 1000

with m the test mass (the dyno inertia) and i = 1.5 % per rotating dyno axle the allowance for the
inertia of the wheels the dyno does not turn. f0 (rolling resistance) acts only while the car moves.
"""

from __future__ import annotations

import numpy as np

from simcore.types import RoadLoad

G_MS2 = 9.81
INERTIAL_FACTOR_PER_DYNO_AXIS = 0.015


def acceleration_ms2(times_s: np.ndarray, velocity_kmh: np.ndarray) -> np.ndarray:
    """Acceleration [m/s²]: central differences of v/3.6 over time (one-sided at the ends).

    Second-order central differences combine only a sample and its two neighbours, so the result is
    exactly 0 wherever the car stands at a sample and both neighbours.
    """
    times = np.asarray(times_s, dtype=float)
    velocity_ms = np.asarray(velocity_kmh, dtype=float) / 3.6
    if times.ndim != 1 or velocity_ms.shape != times.shape or times.size < 2:
        raise ValueError(
            f"velocity_kmh has shape {velocity_ms.shape} and times_s {times.shape}: "
            "they must be equal 1-D with at least 2 samples"
        )
    if np.any(np.diff(times) <= 0):
        raise ValueError("times_s must be strictly increasing")
    return np.gradient(velocity_ms, times)


def inertial_factor(n_dyno_axes: int) -> float:
    """Rotational-inertia allowance as a fraction of the mass: 0.015 per rotating dyno axle."""
    if isinstance(n_dyno_axes, bool) or not isinstance(n_dyno_axes, int | np.integer) or n_dyno_axes < 0:
        raise ValueError(f"n_dyno_axes={n_dyno_axes!r} must be a whole number >= 0")
    return INERTIAL_FACTOR_PER_DYNO_AXIS * int(n_dyno_axes)


def road_load_force_n(velocity_kmh: np.ndarray, road_load: RoadLoad, slope_rad=0.0) -> np.ndarray:
    """Resistance force [N] = f0·cos φ (only while v > 0) + f1·v + f2·v² + m·g·sin φ; v in km/h."""
    velocity = np.asarray(velocity_kmh, dtype=float)
    slope = np.asarray(slope_rad, dtype=float)
    rolling_n = np.where(velocity > 0, road_load.f0_n * np.cos(slope), 0.0)
    return (
        rolling_n
        + road_load.f1_n_per_kmh * velocity
        + road_load.f2_n_per_kmh2 * velocity**2
        + road_load.test_mass_kg * G_MS2 * np.sin(slope)
    )


def motive_force_n(
    velocity_kmh: np.ndarray, acceleration_ms2: np.ndarray, road_load: RoadLoad, slope_rad=0.0
) -> np.ndarray:
    """Force at the wheels [N]: road load plus m·(1 + inertial factor)·a (a in m/s²)."""
    inertia_n = (
        road_load.test_mass_kg
        * (1.0 + inertial_factor(road_load.n_dyno_axes))
        * np.asarray(acceleration_ms2, dtype=float)
    )
    return road_load_force_n(velocity_kmh, road_load, slope_rad) + inertia_n


def motive_power_kw(
    velocity_kmh: np.ndarray, acceleration_ms2: np.ndarray, road_load: RoadLoad, slope_rad=0.0
) -> np.ndarray:
    """Power at the wheels [kW] = F [N] · v [km/h] / 3.6 / 1000; exactly 0 at standstill."""
    velocity = np.asarray(velocity_kmh, dtype=float)
    force_n = motive_force_n(velocity, acceleration_ms2, road_load, slope_rad)
    return np.where(velocity != 0, force_n * velocity / 3600.0, 0.0)
