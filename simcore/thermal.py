"""Engine coolant temperature: a lumped energy balance with a thermostat.

The coolant and engine block form one heat capacity. It is heated by the share of the fuel power that
reaches it, loses heat in proportion to its excess over the cell temperature, and the thermostat opens at
``thermostat_c`` and holds the temperature there:

    dT/dt = k_heat · (P_fuel − r · P_brake)⁺ − k_loss · (T − T_cell),   T ≤ T_thermostat.

The fuel power not delivered at the crank is friction heat and the heat leaving the indicated cycle with
the gas. For an indicated efficiency a, the gas carries (1 − a) · P_fuel and friction a · P_fuel − P_brake.
Friction heat (rubbing, oil shear, pumps) ends up almost entirely in the oil and coolant, while of the gas
heat only the in-cylinder wall heat does: the exhaust carries the rest away. With shares c_f and c_g of
the two, the coolant receives c_f · (a · P_fuel − P_brake) + c_g · (1 − a) · P_fuel = k_heat · (P_fuel −
r · P_brake) with r = c_f / (c_g · (1 − a) + c_f · a), between 1 (both heats reach the coolant alike: the
plain waste heat) and 1/a (none of the gas heat does). So at low load, where friction is most of the
waste heat, the coolant gets a larger share of the fuel power than at high load. For such an engine a
single share (r = 1) fitted on the WLTP's warm-up gives the NEDC's light loads too little heat, and so too
slow a warm-up and too much cold friction in its urban part; r is fitted with k_heat and k_loss on the
WLTP warm-up (``simcore.calibrate.thermal``).

The paper fits dT/dt with a regressor and names an energy balance as the next step. We use the energy
balance because it has to extrapolate from the WLTP (23 °C, high load, fast warm-up) to the NEDC
(25 °C, low load, slow warm-up): a regressor trained on WLTP operating points has never seen the
NEDC's long low-load stretches, while the balance carries the physics there with three coefficients.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ThermalModel:
    """k_heat [K/kJ] per kJ of heat input, k_loss [1/s], thermostat temperature [°C], and the weight r of
    the brake power in the heat input (see the module docstring; 1 = the plain waste heat)."""

    k_heat_k_per_kj: float
    k_loss_per_s: float
    thermostat_c: float
    brake_power_weight: float = 1.0


def heat_input_kw(
    fuel_power_kw: np.ndarray, brake_power_kw: np.ndarray, brake_power_weight: float = 1.0
) -> np.ndarray:
    """The coolant's heat input before k_heat, P_fuel − r · P_brake [kW] (≥ 0; motoring delivers no brake power)."""
    brake = np.maximum(np.asarray(brake_power_kw, dtype=float), 0.0)
    return np.maximum(np.asarray(fuel_power_kw, dtype=float) - brake_power_weight * brake, 0.0)


def coolant_temperature_open_loop_c(
    heat_kw: np.ndarray, initial_temperature_c: float, cell_temperature_c: float, model: ThermalModel
) -> np.ndarray:
    """Coolant temperature [°C] at 1 Hz for a known heat-input series (``heat_input_kw``), vectorised.

    Below the thermostat the balance is linear, T_{k+1} − T_cell = d·(T_k − T_cell) + k_heat·Q_k with
    d = 1 − k_loss, solved by discounted cumulative sums; the thermostat then caps the result. Used by
    calibration, where the heat series is known from the measured engine operation.
    """
    heat = model.k_heat_k_per_kj * np.asarray(heat_kw, dtype=float)
    decay = 1.0 - model.k_loss_per_s
    k = np.arange(heat.size, dtype=float)
    # Work in log space for the discount so long series do not under/overflow.
    log_decay = np.log(decay)
    inputs = np.concatenate(([0.0], heat[:-1])) * np.exp(-log_decay * k)
    excess = np.exp(log_decay * k) * ((initial_temperature_c - cell_temperature_c) + np.cumsum(inputs))
    return np.minimum(cell_temperature_c + excess, model.thermostat_c)


def coolant_step_c(
    temperature_c: float, heat_kw: float, cell_temperature_c: float, model: ThermalModel
) -> float:
    """One 1-s step of the balance (called once per second by the state loop of ``simulate``)."""
    value = (
        temperature_c
        + model.k_heat_k_per_kj * heat_kw
        - model.k_loss_per_s * (temperature_c - cell_temperature_c)
    )
    return model.thermostat_c if value > model.thermostat_c else value
