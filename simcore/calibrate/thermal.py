"""Calibration of the coolant energy balance on the measured WLTP warm-up."""

from __future__ import annotations

import numpy as np

from simcore.calibrate.solvers import bounded_least_squares
from simcore.thermal import ThermalModel, coolant_temperature_open_loop_c, heat_input_kw


def calibrate_thermal(
    fuel_power_kw: np.ndarray,
    brake_power_kw: np.ndarray,
    indicated_efficiency: float,
    coolant_temperature_c: np.ndarray,
    initial_temperature_c: float,
    thermostat_c: float,
) -> ThermalModel:
    """Fit k_heat, k_loss and the brake-power weight r so the open-loop warm-up matches the measured one.

    The fit uses the warm-up, up to the first time the coolant comes within 2 K of the thermostat: after
    that the thermostat, not the balance, sets the temperature. r is bounded by its physical range
    [1, 1/a] (``simcore.thermal``); the WLTP's warm-up, through light and heavy loads, tells where in it the
    engine lies. Robust (soft-L1) loss against sensor spikes.
    """
    measured = np.asarray(coolant_temperature_c, dtype=float)
    reached = np.flatnonzero(measured >= thermostat_c - 2.0)
    end = int(reached[0]) if reached.size else measured.size
    end = max(end, 30)
    cell = initial_temperature_c
    max_weight = max(1.0 / indicated_efficiency, 1.0 + 1e-6)

    def model_of(x) -> ThermalModel:
        return ThermalModel(x[0] * 1e-3, x[1] * 1e-3, thermostat_c, x[2])

    def residuals(x):
        heat = heat_input_kw(fuel_power_kw, brake_power_kw, x[2])
        return coolant_temperature_open_loop_c(heat, measured[0], cell, model_of(x))[:end] - measured[:end]

    fit = bounded_least_squares(
        residuals, np.array([2.0, 1.0, 1.0]), np.array([1e-3, 0.0, 1.0]), np.array([100.0, 50.0, max_weight]),
        scale=np.array([1.0, 1.0, 1.0]), soft_l1=True,
    )
    return model_of([float(v) for v in fit.x])
