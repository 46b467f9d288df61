"""Gearbox: speeds per gear, torque losses and temperature.

Torque-loss model (after Fontaras et al. 2018, eq. 10–11): the torque needed at the gearbox input is
the output torque referred to the input through the gear ratio, plus a drag torque that grows with the
input speed and a load-proportional loss,

    T_in = T_out / r + sign · (k0 + k1 · n_in / 1000 + k2 · |T_out / r|),

with separate cold and hot coefficient sets blended linearly by the gearbox temperature between
``COLD_TEMPERATURE_C`` and ``HOT_TEMPERATURE_C``. The gearbox temperature follows the loss power
(eq. 12–13): it rises with the heat dissipated and is capped at the thermostat-like equilibrium.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

COLD_TEMPERATURE_C = 40.0
HOT_TEMPERATURE_C = 80.0


@dataclass(frozen=True)
class GearboxLossParameters:
    """Torque-loss coefficients: k0 [N·m], k1 [N·m per 1000 rpm], k2 [-] (cold and hot)."""

    cold_k0_nm: float = 1.2
    cold_k1_nm_per_krpm: float = 0.6
    cold_k2: float = 0.035
    hot_k0_nm: float = 0.6
    hot_k1_nm_per_krpm: float = 0.3
    hot_k2: float = 0.02
    # Heat capacity [kJ/K] and the share of the loss that heats the oil.
    heat_capacity_kj_k: float = 10.0
    thermal_management_factor: float = 1.0


def speed_velocity_ratios_rpm_per_kmh(
    gear_ratios: tuple[float, ...] | np.ndarray, final_drive_ratio: float, dynamic_radius_m: float
) -> np.ndarray:
    """Engine-side gearbox speed per unit of vehicle velocity [rpm/(km/h)] for gears 0..n.

    Index 0 (neutral) is 0 so that ``svr[gear]`` works on integer gear arrays.
    """
    ratios = np.asarray(gear_ratios, dtype=float)
    per_gear = ratios * final_drive_ratio * 60.0 / (3.6 * 2.0 * np.pi * dynamic_radius_m)
    return np.concatenate(([0.0], per_gear))


def gearbox_speed_in_rpm(velocity_kmh: np.ndarray, gears: np.ndarray, svr: np.ndarray) -> np.ndarray:
    """Gearbox input (engine-side) speed [rpm]; 0 in neutral."""
    return np.asarray(velocity_kmh, dtype=float) * svr[np.asarray(gears, dtype=int)]


def temperature_weight_hot(gearbox_temperature_c: np.ndarray) -> np.ndarray:
    """0 at and below the cold reference temperature, 1 at and above the hot one, linear between."""
    span = HOT_TEMPERATURE_C - COLD_TEMPERATURE_C
    return np.clip((np.asarray(gearbox_temperature_c, dtype=float) - COLD_TEMPERATURE_C) / span, 0.0, 1.0)


def gearbox_power_in_kw(
    power_out_kw: np.ndarray,
    speed_in_rpm: np.ndarray,
    gearbox_temperature_c: np.ndarray,
    params: GearboxLossParameters = GearboxLossParameters(),
) -> np.ndarray:
    """Power at the gearbox input [kW] from the power at its output [kW].

    In neutral (``speed_in_rpm`` = 0) nothing is transmitted and the input power is 0.
    """
    power_out = np.asarray(power_out_kw, dtype=float)
    speed = np.asarray(speed_in_rpm, dtype=float)
    hot = temperature_weight_hot(gearbox_temperature_c)
    k0 = params.cold_k0_nm + (params.hot_k0_nm - params.cold_k0_nm) * hot
    k1 = params.cold_k1_nm_per_krpm + (params.hot_k1_nm_per_krpm - params.cold_k1_nm_per_krpm) * hot
    k2 = params.cold_k2 + (params.hot_k2 - params.cold_k2) * hot
    moving = speed > 1.0
    omega = np.where(moving, speed * (2.0 * np.pi / 60.0), 1.0)
    torque_out = power_out * 1000.0 / omega
    loss_torque = k0 + k1 * speed / 1000.0 + k2 * np.abs(torque_out)
    # Losses always cost power: they add to driving torque and reduce the torque fed back on overrun.
    torque_in = torque_out + loss_torque
    return np.where(moving, torque_in * omega / 1000.0, 0.0)


def gearbox_loss_kw(power_in_kw: np.ndarray, power_out_kw: np.ndarray) -> np.ndarray:
    """Power dissipated in the gearbox [kW]."""
    return np.maximum(np.asarray(power_in_kw) - np.asarray(power_out_kw), 0.0)


def gearbox_temperature_c(
    loss_kw: np.ndarray,
    initial_temperature_c: float,
    ambient_temperature_c: float,
    params: GearboxLossParameters = GearboxLossParameters(),
    max_temperature_c: float = 90.0,
    dt_s: float = 1.0,
) -> np.ndarray:
    """Gearbox oil temperature [°C] integrated from the dissipated power (eq. 12–13).

    dT/dt = f · P_loss / C − h · (T − T_amb); the heat-transfer coefficient h is chosen so that
    a typical 1 kW loss settles at ``max_temperature_c``. A cell at or above ``max_temperature_c`` (a
    hot start) holds the oil at the maximum.
    """
    heat = params.thermal_management_factor * np.asarray(loss_kw, dtype=float) / params.heat_capacity_kj_k
    if ambient_temperature_c >= max_temperature_c:
        return np.full(heat.size, float(max_temperature_c))
    h = 1.0 / (params.heat_capacity_kj_k * (max_temperature_c - ambient_temperature_c))
    decay = 1.0 - h * dt_s
    # excess_0 = T0 − T_amb, excess_k = decay · excess_(k−1) + heat_(k−1) · dt. A loop over floats
    # rounds each step as the first-order linear filter it replaced (scipy.signal.lfilter) did, so the
    # results are the same to the bit (tested); importing scipy.signal took 0.4 s, the loop takes 0.1 ms.
    excess = initial_temperature_c - ambient_temperature_c
    excesses = [excess]
    for heat_step in (heat[:-1] * dt_s).tolist():
        excess = decay * excess + heat_step
        excesses.append(excess)
    return np.minimum(ambient_temperature_c + np.array(excesses), max_temperature_c)
