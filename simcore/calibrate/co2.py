"""Calibration of the extended Willans parameters on the WLTP bag values.

Only per-phase bag totals are measured, so the instantaneous CO2 is first rebuilt from them:

1. Rescaling: the current model's instantaneous CO2 is scaled per phase so that each phase integral
   equals its bag (the identified CO2).
2. Hot fit: where the engine is warm (θ = 1), eq. 22–24 is linear in the parameters once fmep is known:
   the efficiency a and friction l are a linear least-squares fit of bmep on the identified fmep.
3. Cold fit: the friction exponent t on the warm-up samples (a bounded scalar search).
4. Repeat 1–3 until the rescaling factors move by less than 1e-4 (at most 100 iterations).
5. Final fit on the phase integrals themselves: a, l and t adjusted so the simulated bags match the
   measured ones within their measurement uncertainty, with a weak prior pulling towards the iterated
   values (it keeps the problem well posed with four bags) and, where declared, the hot idle fuel
   consumption as one more observation.

The shape terms (b, c, a2, l1, l2) keep their engine-type values throughout. Along the WLTP the piston
speed and the load rise together from phase to phase, so four bags cannot tell a speed effect from a
load effect; the NEDC's R83 schedule breaks that link (fast and lightly loaded), and a speed term fitted
on the WLTP then extrapolates a load effect as if it were a speed effect.

The cold-start penalty is a property of the engine (friction as a function of coolant temperature),
so it carries over to the NEDC through the predicted NEDC warm-up, not as a per-cycle constant.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares, minimize_scalar

from simcore.co2 import CO2Parameters, EngineMapContext, co2_rate_g_s, fuel_rate_g_s, temperature_factor
from simcore.cycles import phase_distances_km, phase_integrals
from simcore.engine import brake_mean_effective_pressure_bar, mean_piston_speed_ms

MAX_RESCALING_ITERATIONS = 100
RESCALING_TOLERANCE = 1e-4
HOT_MARGIN_K = 3.0

# Physical bounds of the parameters: beyond them the fit is compensating for bad data.
BOUNDS: dict[str, tuple[float, float]] = {
    "a": (0.2, 0.65),
    "b": (-0.05, 0.1),
    "c": (-0.012, 0.012),
    "a2": (-0.02, 0.0),
    "l": (-6.0, 0.0),
    "l2": (-0.05, 0.0),
    "t": (0.0, 8.0),
}
FINAL_FIT_PARAMETERS = ("a", "l", "t")
# Prior widths of the final fit: how far from the iterated values each parameter may move cheaply.
PRIOR_SIGMA = {"a": 0.05, "l": 0.6, "t": 2.0}
# The bags' measurement uncertainty (1 σ, relative): a spread of ±0.5 % is a standard deviation of about
# 0.3 %. Fitting the bags more tightly than that fits their noise, which the shape terms then extrapolate.
BAG_SIGMA_RELATIVE = 0.003
# The declared idle consumption is a firm observation (2 %): it pins the friction at low speed,
# which dominates the NEDC's long idle and low-load stretches.
IDLE_FUEL_SIGMA_RELATIVE = 0.02


@dataclass(frozen=True)
class OperatingSeries:
    """The measured WLTP operation the fuel map is fitted on (1 Hz)."""

    times_s: np.ndarray
    velocity_kmh: np.ndarray
    engine_speed_rpm: np.ndarray  # 0 while the engine is off
    engine_power_kw: np.ndarray
    coolant_temperature_c: np.ndarray


@dataclass(frozen=True)
class IdlePoint:
    """Declared hot idle: speed [rpm], the power the engine then delivers [kW], fuel [g/s]."""

    speed_rpm: float
    power_kw: float
    fuel_g_s: float


@dataclass(frozen=True)
class CO2Fit:
    parameters: CO2Parameters
    phase_errors_pct: tuple[float, ...]
    iterations: int
    rescaling_mean: float
    rescaling_std: float
    at_bounds: tuple[str, ...]
    idle_fuel_error_pct: float | None


def _phase_index(times_s: np.ndarray, bounds: tuple[float, ...]) -> np.ndarray:
    return np.clip(np.searchsorted(np.asarray(bounds[1:-1]), times_s, side="right"), 0, len(bounds) - 2)


def _simulated_bags_g(series: OperatingSeries, params: CO2Parameters, ctx: EngineMapContext, bounds) -> np.ndarray:
    fuel = fuel_rate_g_s(series.engine_power_kw, series.engine_speed_rpm, series.coolant_temperature_c, params, ctx)
    return phase_integrals(series.times_s, co2_rate_g_s(fuel, ctx), bounds)


def _hot_fit(series, identified_fuel, params: CO2Parameters, ctx: EngineMapContext, hot: np.ndarray) -> CO2Parameters:
    """Linear least squares at θ = 1 of bmep on the identified fmep (eq. 22–24 solved for bmep).

    Only the level terms a (efficiency) and l (friction) are fitted; the shape terms b, c, a2, l1, l2 keep
    their engine-type values: four bag values cannot tell them apart, and free shape terms extrapolate
    badly to the NEDC's low loads.
    """
    speed = series.engine_speed_rpm[hot]
    fmep = identified_fuel[hot] * 1200.0 * ctx.lower_heating_value_kj_kg / (speed * ctx.capacity_cc)
    bmep = brake_mean_effective_pressure_bar(series.engine_power_kw[hot], speed, ctx.capacity_cc)
    n = mean_piston_speed_ms(speed, ctx.stroke_mm)
    shape = (
        (params.b * n + params.c * n * n) * fmep
        + (params.a2 + params.b2 * n) * fmep * fmep
        + (params.l1 + params.l2 * n) * n
    )
    design = np.column_stack([fmep, np.ones_like(n)])
    (a, l_friction), *_ = np.linalg.lstsq(design, bmep - shape, rcond=None)
    return replace(params, a=float(np.clip(a, *BOUNDS["a"])), l=float(np.clip(l_friction, *BOUNDS["l"])))


def _cold_fit(series, identified_co2, params, ctx, cold: np.ndarray) -> CO2Parameters:
    """The friction exponent t minimising the absolute error on the warm-up samples."""

    def error(t):
        trial = replace(params, t=t)
        fuel = fuel_rate_g_s(
            series.engine_power_kw[cold], series.engine_speed_rpm[cold], series.coolant_temperature_c[cold], trial, ctx
        )
        return float(np.mean(np.abs(co2_rate_g_s(fuel, ctx) - identified_co2[cold])))

    result = minimize_scalar(error, bounds=BOUNDS["t"], method="bounded", options={"xatol": 1e-3})
    return replace(params, t=float(result.x))


def calibrate_co2(
    series: OperatingSeries,
    bag_co2_g_km: np.ndarray,
    phase_bounds_s: tuple[float, ...],
    ctx: EngineMapContext,
    initial: CO2Parameters,
    idle: IdlePoint | None = None,
) -> CO2Fit:
    """Willans parameters reproducing the measured bags (see the module docstring for the procedure)."""
    distances = phase_distances_km(series.times_s, series.velocity_kmh, phase_bounds_s)
    bag_g = np.asarray(bag_co2_g_km, dtype=float) * distances
    phase = _phase_index(series.times_s, phase_bounds_s)
    running = (series.engine_speed_rpm > 0.0) & (series.engine_power_kw > 0.0)
    theta = temperature_factor(series.coolant_temperature_c, initial)
    hot = running & (series.coolant_temperature_c >= initial.trg_c - HOT_MARGIN_K)
    cold = running & ~hot
    params = initial
    factors = np.ones(len(bag_g))
    iterations = 0
    scale = np.ones_like(series.times_s)
    for iteration in range(1, MAX_RESCALING_ITERATIONS + 1):
        iterations = iteration
        fuel = fuel_rate_g_s(series.engine_power_kw, series.engine_speed_rpm, series.coolant_temperature_c, params, ctx)
        modelled_g = phase_integrals(series.times_s, co2_rate_g_s(fuel, ctx), phase_bounds_s)
        new_factors = bag_g / np.maximum(modelled_g, 1e-9)
        scale = new_factors[phase]
        identified_fuel = fuel * scale
        if hot.sum() >= 30:
            params = _hot_fit(series, identified_fuel, params, ctx, hot & (identified_fuel > 0.0))
        if cold.sum() >= 30 and theta[cold].min() < 0.99:
            params = _cold_fit(series, co2_rate_g_s(identified_fuel, ctx), params, ctx, cold)
        converged = np.max(np.abs(new_factors - factors)) <= RESCALING_TOLERANCE
        factors = new_factors
        if converged:
            break
    params = _final_fit(series, bag_g, phase_bounds_s, ctx, params, idle)
    simulated = _simulated_bags_g(series, params, ctx, phase_bounds_s)
    at_bounds = tuple(
        name
        for name in FINAL_FIT_PARAMETERS
        if np.isclose(getattr(params, name), BOUNDS[name][0]) or np.isclose(getattr(params, name), BOUNDS[name][1])
    )
    idle_error = None
    if idle is not None:
        idle_fuel = _idle_fuel_g_s(params, ctx, idle)
        idle_error = float((idle_fuel / idle.fuel_g_s - 1.0) * 100.0)
    return CO2Fit(
        parameters=params,
        phase_errors_pct=tuple(float(v) for v in (simulated / bag_g - 1.0) * 100.0),
        iterations=iterations,
        rescaling_mean=float(np.mean(scale[running])) if running.any() else 1.0,
        rescaling_std=float(np.std(scale[running])) if running.any() else 0.0,
        at_bounds=at_bounds,
        idle_fuel_error_pct=idle_error,
    )


def _idle_fuel_g_s(params: CO2Parameters, ctx: EngineMapContext, idle: IdlePoint) -> float:
    hot = replace(params, t=0.0)
    return float(fuel_rate_g_s(np.array([idle.power_kw]), np.array([idle.speed_rpm]), np.array([hot.trg_c]), hot, ctx)[0])


def _final_fit(series, bag_g, bounds, ctx, start: CO2Parameters, idle: IdlePoint | None) -> CO2Parameters:
    names = FINAL_FIT_PARAMETERS
    x0 = np.array([getattr(start, k) for k in names])
    sigma = np.array([PRIOR_SIGMA[k] for k in names])
    lower = np.array([BOUNDS[k][0] for k in names])
    upper = np.array([BOUNDS[k][1] for k in names])
    x0 = np.clip(x0, lower + 1e-9, upper - 1e-9)

    def residuals(x):
        trial = replace(start, **dict(zip(names, map(float, x), strict=True)))
        simulated = _simulated_bags_g(series, trial, ctx, bounds)
        parts = [(simulated / bag_g - 1.0) / BAG_SIGMA_RELATIVE, (x - x0) / sigma]
        if idle is not None:
            parts.append([(_idle_fuel_g_s(trial, ctx, idle) / idle.fuel_g_s - 1.0) / IDLE_FUEL_SIGMA_RELATIVE])
        return np.concatenate([np.atleast_1d(np.asarray(p, dtype=float)) for p in parts])

    fit = least_squares(residuals, x0, bounds=(lower, upper), x_scale=sigma, max_nfev=200)
    return replace(start, **dict(zip(names, map(float, fit.x), strict=True)))
