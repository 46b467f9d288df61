"""Low-voltage electrics: alternator current, battery current and state of charge.

Currents follow the CO2MPAS convention: the alternator current is negative while the alternator
delivers, the battery current positive while the battery charges. The electric load of the vehicle is
the current the alternator delivers minus what goes into the battery.

While the engine runs the alternator delivers its calibrated running current (the battery takes or gives
the difference to the load), but no more than the load once the battery is full; on braking with energy
recuperation it delivers its recuperation current. With the engine off (start-stop) the battery alone
carries the load.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ElectricsModel:
    """Currents [A]: the vehicle's electric load and what the alternator delivers, and battery data."""

    load_current_a: float
    running_current_a: float
    recuperation_current_a: float
    alternator_voltage_v: float
    alternator_efficiency: float
    battery_capacity_ah: float
    has_energy_recuperation: bool = False


def alternator_delivered_current_a(
    model: ElectricsModel, engine_on: bool, braking: bool, battery_full: bool
) -> float:
    """Current the alternator delivers [A, ≥ 0] in one state (called once per second by the state loop of ``simulate``)."""
    if not engine_on:
        return 0.0
    if braking and model.has_energy_recuperation:
        return model.recuperation_current_a
    if battery_full:
        return min(model.running_current_a, model.load_current_a)
    return model.running_current_a


def alternator_power_kw(delivered_current_a: np.ndarray, model: ElectricsModel) -> np.ndarray:
    """Mechanical power the alternator draws from the engine [kW] = I · V / (1000 · η)."""
    return (
        np.asarray(delivered_current_a, dtype=float)
        * model.alternator_voltage_v
        / (1000.0 * model.alternator_efficiency)
    )


def state_of_charge_step_pct(soc_pct: float, battery_current_a: float, capacity_ah: float, dt_s: float = 1.0) -> float:
    """SOC after one step [%]: SOC + I·dt / (Ah · 36), bounded to 0..100."""
    value = soc_pct + battery_current_a * dt_s / (capacity_ah * 36.0)
    # Conditional expressions, not min/max: this runs once per simulated second.
    return 100.0 if value > 100.0 else (0.0 if value < 0.0 else value)
