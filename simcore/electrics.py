"""Low-voltage electrics: alternator current, battery current and state of charge.

Currents follow the CO2MPAS convention: the alternator current is negative while the alternator
delivers, the battery current positive while the battery charges. The electric load of the vehicle is
the current the alternator delivers minus what goes into the battery.

While the engine runs the alternator delivers its calibrated running current (the battery takes or gives
the difference to the load), but no more than the load once the battery is full; on braking with energy
recuperation it delivers its recuperation current. With the engine off (start-stop) the battery alone
carries the load.

An alternator with a state-of-charge strategy (the official tool's charging statuses: off, on for the SOC,
on for braking recuperation) lets the battery carry the load while its charge is high: it starts charging
when the state of charge falls below one level and charges until it rises above a higher one (hysteresis).
Then the running current is what it delivers while not charging, and its charging current while charging.
Without such a strategy the running current holds at every state of charge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The state of charge a WLTP test starts from as the official tool assumes it (notes: WLTP 90 %, NEDC 99 %).
WLTP_INITIAL_SOC_PCT = 90.0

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
    # The state-of-charge strategy [A, %]: None where the running current holds at every state of charge.
    charging_current_a: float | None = None
    charge_from_soc_pct: float = 0.0
    charge_to_soc_pct: float = 100.0


def charging(model: ElectricsModel, soc_pct: float, was_charging: bool) -> bool:
    """Whether the state-of-charge strategy charges this second, given whether it charged the one before."""
    if model.charging_current_a is None:
        return False
    return soc_pct < (model.charge_to_soc_pct if was_charging else model.charge_from_soc_pct)


def alternator_delivered_current_a(
    model: ElectricsModel, engine_on: bool, braking: bool, battery_full: bool, is_charging: bool = False
) -> float:
    """Current the alternator delivers [A, ≥ 0] in one state (called once per second by the state loop of ``simulate``)."""
    if not engine_on:
        return 0.0
    if braking and model.has_energy_recuperation:
        return model.recuperation_current_a
    current = model.charging_current_a if is_charging else model.running_current_a
    if battery_full:
        return min(current, model.load_current_a)
    return current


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
