"""Calibration of the coolant energy balance on the measured WLTP warm-up."""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from simcore.thermal import ThermalModel, coolant_temperature_open_loop_c


def calibrate_thermal(
    waste_heat_kw: np.ndarray,
    coolant_temperature_c: np.ndarray,
    initial_temperature_c: float,
    thermostat_c: float,
) -> ThermalModel:
    """Fit k_heat and k_loss so the open-loop warm-up matches the measured one.

    The fit uses the warm-up, up to the first time the coolant comes within 2 K of the thermostat: after
    that the thermostat, not the balance, sets the temperature. Robust (soft-L1) loss against sensor
    spikes.
    """
    measured = np.asarray(coolant_temperature_c, dtype=float)
    reached = np.flatnonzero(measured >= thermostat_c - 2.0)
    end = int(reached[0]) if reached.size else measured.size
    end = max(end, 30)
    cell = initial_temperature_c

    def residuals(x):
        model = ThermalModel(x[0] * 1e-3, x[1] * 1e-3, thermostat_c)
        return coolant_temperature_open_loop_c(waste_heat_kw, measured[0], cell, model)[:end] - measured[:end]

    fit = least_squares(
        residuals, x0=[2.0, 1.0], bounds=([1e-3, 0.0], [100.0, 50.0]), loss="soft_l1", f_scale=1.0
    )
    return ThermalModel(float(fit.x[0]) * 1e-3, float(fit.x[1]) * 1e-3, thermostat_c)
