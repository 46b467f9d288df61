"""Engine coolant temperature: a lumped energy balance with a thermostat.

The coolant and engine block form one heat capacity. The waste heat of combustion, the fuel power not
delivered as brake power, heats it; heat is lost to the surroundings in proportion to the temperature
excess over the cell temperature; the thermostat opens at ``thermostat_c`` and holds the temperature
there:

    dT/dt = k_heat · (P_fuel − P_brake)⁺ − k_loss · (T − T_cell),   T ≤ T_thermostat.

The paper fits dT/dt with a regressor and names an energy balance as the next step. We use the energy
balance because it has to extrapolate from the WLTP (23 °C, high load, fast warm-up) to the NEDC
(25 °C, low load, slow warm-up): a regressor trained on WLTP operating points has never seen the
NEDC's long low-load stretches, while the balance carries the physics there with two coefficients.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ThermalModel:
    """k_heat [K/kJ] per kJ of waste heat, k_loss [1/s], thermostat temperature [°C]."""

    k_heat_k_per_kj: float
    k_loss_per_s: float
    thermostat_c: float


def waste_heat_kw(fuel_power_kw: np.ndarray, brake_power_kw: np.ndarray) -> np.ndarray:
    """Fuel power not turned into brake power [kW] (≥ 0)."""
    return np.maximum(np.asarray(fuel_power_kw, dtype=float) - np.maximum(brake_power_kw, 0.0), 0.0)


def coolant_temperature_open_loop_c(
    waste_heat_kw: np.ndarray, initial_temperature_c: float, cell_temperature_c: float, model: ThermalModel
) -> np.ndarray:
    """Coolant temperature [°C] at 1 Hz for a known waste-heat series, vectorised.

    Below the thermostat the balance is linear, T_{k+1} − T_cell = d·(T_k − T_cell) + k_heat·Q_k with
    d = 1 − k_loss, solved by discounted cumulative sums; the thermostat then caps the result. Used by
    calibration, where the heat series is known from the measured engine operation.
    """
    heat = model.k_heat_k_per_kj * np.asarray(waste_heat_kw, dtype=float)
    decay = 1.0 - model.k_loss_per_s
    k = np.arange(heat.size, dtype=float)
    # Work in log space for the discount so long series do not under/overflow.
    log_decay = np.log(decay)
    inputs = np.concatenate(([0.0], heat[:-1])) * np.exp(-log_decay * k)
    excess = np.exp(log_decay * k) * ((initial_temperature_c - cell_temperature_c) + np.cumsum(inputs))
    return np.minimum(cell_temperature_c + excess, model.thermostat_c)


def coolant_step_c(temperature_c: float, waste_heat_kw: float, cell_temperature_c: float, model: ThermalModel) -> float:
    """One 1-s step of the balance (called once per second by the state loop of ``simulate``)."""
    value = temperature_c + model.k_heat_k_per_kj * waste_heat_kw - model.k_loss_per_s * (
        temperature_c - cell_temperature_c
    )
    return model.thermostat_c if value > model.thermostat_c else value
