"""How sure a predicted cycle's CO2 is: a 95 % interval and the share of its variance from each source.

The sources are taken as independent and combined in variance (first-order propagation):

* ``co2_parameters``: the calibrated Willans parameters' posterior covariance (``simcore.calibrate.co2``: the
  bags' measurement uncertainty, the engine load where given, the priors), widened by the bags' reduced χ²
  where the bags scatter more than their stated uncertainty, through the cycle's sensitivity to each
  parameter;
* ``engine_speed``, ``coolant_temperature``, ``alternator``: the residual of each identified submodel on its
  re-simulated WLTP test (1 σ), applied to the predicted cycle as an offset of that signal;
* ``structural``: the model's own error out of sample, estimated on both development sets per gearbox type
  (``STRUCTURAL_ERROR_PCT``): the part of the error that none of the above explains.

The sensitivities are evaluated on the simulated cycle's own operating series (power, speed, coolant): the
fuel map is re-evaluated with the perturbed parameter or signal, with the engine's operation held.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from simcore.co2 import CO2Parameters, EngineMapContext, co2_rate_g_s, fuel_rate_g_s
from simcore.cycles import phase_integrals
from simcore.types import CycleUncertainty

Z_95 = 1.959964
# A mean absolute error is 0.8 σ for a normal error.
MAE_TO_SIGMA = 1.2533

# The model's structural error [% of the cycle's CO2, 1 σ] by gearbox type, and on the WLTP self-check: the
# maximum-likelihood σ of the errors on both development sets (8 synthetic vehicles H and L, 3 of the official
# tool's demo vehicles with a truth) beside the variance the other sources give each, as ``co2ta validate``
# prints it (``app.validation.structural_table``). Automatic and CVT boxes are pooled. Their 1.16 % is the
# estimate of simcore-0.3.0 before the 4WD driveline loss; with it their own estimate falls to 0.00 on five
# values, too few to bound it from below (one automatic more or less moves it by a percent): the larger value
# is kept until more automatics with a known NEDC say otherwise.
# On the WLTP self-check the other sources explain the whole error.
STRUCTURAL_ERROR_PCT = {"manual": 0.40, "automatic": 1.16, "cvt": 1.16, "wltp": 0.0}
SOURCES = ("co2_parameters", "engine_speed", "coolant_temperature", "alternator", "structural")


@dataclass(frozen=True)
class CalibrationUncertainty:
    """What the calibration on one WLTP test knows about its own errors (1 σ each)."""

    co2_fitted: tuple[str, ...]
    co2_covariance: np.ndarray
    engine_speed_rpm: float
    coolant_temperature_k: float
    alternator_current_a: float


def cycle_uncertainty(
    co2_g_km: float,
    series: dict[str, np.ndarray],
    phase_bounds_s: tuple[float, ...],
    distance_km: float,
    params: CO2Parameters,
    ctx: EngineMapContext,
    alternator_kw_per_a: float,
    calibration: CalibrationUncertainty,
    structural_key: str,
) -> CycleUncertainty:
    """The interval of a simulated cycle (``co2_g_km``, its 1 Hz ``series``) predicted with ``params``."""
    times = series["times_s"]
    power, speed, coolant = series["engine_power_kw"], series["engine_speed_rpm"], series["coolant_temperature_c"]
    idling = series["idling"]

    def g_km(trial: CO2Parameters = params, p=power, n=speed, t=coolant) -> float:
        co2 = co2_rate_g_s(fuel_rate_g_s(p, n, t, trial, ctx, idling), ctx)
        return float(phase_integrals(times, co2, phase_bounds_s).sum() / distance_km)

    base = g_km()
    gradient = np.array([_parameter_slope(g_km, params, name, calibration.co2_covariance[i, i])
                         for i, name in enumerate(calibration.co2_fitted)])
    running = speed > 0.0
    variances = {
        "co2_parameters": float(gradient @ calibration.co2_covariance @ gradient) if gradient.size else 0.0,
        "engine_speed": (g_km(n=np.where(running & ~idling, speed + calibration.engine_speed_rpm, speed)) - base) ** 2,
        "coolant_temperature": (g_km(t=np.minimum(coolant + calibration.coolant_temperature_k,
                                                  max(params.trg_c, float(coolant.max())))) - base) ** 2,
        "alternator": (g_km(p=np.where(running, power + alternator_kw_per_a * calibration.alternator_current_a,
                                       power)) - base) ** 2,
    }
    structural = STRUCTURAL_ERROR_PCT[structural_key] / 100.0 * co2_g_km
    variances["structural"] = structural**2
    total = sum(variances.values())
    sigma = float(np.sqrt(total))
    return CycleUncertainty(
        interval_g_km=(co2_g_km - Z_95 * sigma, co2_g_km + Z_95 * sigma),
        sigma_g_km=sigma,
        variance_shares={name: (value / total if total > 0.0 else 0.0) for name, value in variances.items()},
        structural_sigma_g_km=structural,
    )


def _parameter_slope(g_km, params: CO2Parameters, name: str, variance: float) -> float:
    """d(g/km)/d(parameter) by a central difference over a tenth of the parameter's posterior σ."""
    step = 0.1 * float(np.sqrt(max(variance, 0.0))) or 1e-6 * max(abs(getattr(params, name)), 1.0)
    value = getattr(params, name)
    return (g_km(replace(params, **{name: value + step})) - g_km(replace(params, **{name: value - step}))) / (2 * step)
