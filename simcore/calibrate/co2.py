"""Calibration of the extended Willans parameters on the WLTP bag values (and the OBD engine load).

The fit is a maximum a posteriori estimate: one weighted least-squares problem over the parameters with

* the measured bags: each phase's simulated CO2 against its bag, within the bags' measurement uncertainty;
* the OBD engine load, where given: within each phase the bag is apportioned second by second in proportion
  to the load (the official tool's ``co2_normalization_references``), which rebuilds the instantaneous CO2;
  the simulated CO2 is fitted to it over blocks of a few seconds, with an uncertainty that leaves the bags
  in charge of the totals;
* without the load, the declared hot idle consumption continued by the warm map at idle speed;
* a prior per parameter (``co2_priors``): its engine-type value and a width saying how far the data may
  move it cheaply.

With four bags the levels (efficiency ``a``, friction ``l``, cold exponent ``t``) are fitted and the shape
terms held at their priors; with the engine load the speed and load shape of the map is seen within the
phases and is fitted too. How far the data moved a
term is its posterior width against its prior width (``CO2Fit.identification``), from the covariance of
the final fit (the inverse of JᵀJ of the weighted residuals).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from simcore.calibrate.solvers import bounded_least_squares
from simcore.co2 import CO2Parameters, EngineMapContext, co2_rate_g_s, fuel_rate_g_s
from simcore.cycles import phase_distances_km, phase_integrals

# Bounds of the parameters. A bound of 0 is the physical sign of a term (friction is a loss, the efficiency
# does not rise with load, a cold engine does not burn less): a fit may rest there. At any other bound the
# fit is compensating for bad data or a structure it lacks, and the calibration fails its check.
BOUNDS: dict[str, tuple[float, float]] = {
    "a": (0.2, 0.65),
    "b": (-0.05, 0.1),
    "c": (-0.012, 0.012),
    "a2": (-0.02, 0.0),
    "l": (-6.0, 0.0),
    "l1": (-1.0, 1.0),
    "l2": (-0.05, 0.0),
    "t": (0.0, 8.0),
}
# The bags' measurement uncertainty (1 σ, relative): a spread of ±0.5 % is a standard deviation of about
# 0.3 %. Fitting the bags more tightly than that fits their noise.
BAG_SIGMA_RELATIVE = 0.003
# The rebuilt CO2 is compared with the model over blocks of this many seconds: the load signal and the
# dyno velocity (from which the model's power follows) each carry a second or two of lag and jitter, which
# would otherwise be fitted; the map's speed and load shape varies over tens of seconds.
LOAD_BLOCK_S = 5.0
# The rebuilt CO2 of one block against the model (1 σ, relative to the phase's mean per block): the load
# signal is a proxy of the fuel flow, not a measurement of it.
BLOCK_SIGMA_RELATIVE = 0.15
# The load signal is only used where it follows the engine: at least this share of the rebuilt CO2's
# block-to-block variance must be explained by the fitted model.
MIN_LOAD_SIGNAL_R2 = 0.8
# Without the engine load, the warm map at zero load and idle speed continues the declared hot idle
# consumption (1 σ, relative): a fuel map is continuous, so the idle pins the friction at low speed, where the
# NEDC idles and cruises. With the load the data show the map there and the constraint is dropped: the
# official tool's own engines idle on a separate branch, up to 40 % below their map.
IDLE_CONTINUITY_SIGMA_RELATIVE = 0.05
# Shape terms: the spread of real engines around the engine-type values (1 σ). It covers both the official
# tool's default maps (efficiency rising with piston speed, b ≈ 0.01-0.03) and an indicated-efficiency map
# whose friction alone rises with speed (b = 0, l1 and l2 from the classic friction correlation).
SHAPE_PRIOR_SIGMA = {"b": 0.02, "c": 0.002, "a2": 0.001, "l1": 0.05, "l2": 0.004}


@dataclass(frozen=True)
class Prior:
    """A parameter's prior: its mean and standard deviation (0: held at the mean)."""

    mean: float
    sigma: float


@dataclass(frozen=True)
class OperatingSeries:
    """The measured WLTP operation the fuel map is fitted on (1 Hz)."""

    times_s: np.ndarray
    velocity_kmh: np.ndarray
    engine_speed_rpm: np.ndarray  # 0 while the engine is off
    engine_power_kw: np.ndarray
    coolant_temperature_c: np.ndarray
    idling: np.ndarray  # running and disengaged from the wheels


@dataclass(frozen=True)
class CO2Fit:
    """The calibrated parameters and what the fit knows about them.

    ``covariance`` is over ``fitted`` (in that order); ``identification`` maps each fitted name to its
    posterior standard deviation over its prior one (near 1: the data did not inform it). ``identified_co2_g_s``
    is the instantaneous CO2 the fit believes in: the load-rebuilt series, or the fitted model scaled per
    phase to its bag.
    """

    parameters: CO2Parameters
    phase_errors_pct: tuple[float, ...]
    fitted: tuple[str, ...]
    covariance: np.ndarray
    identification: dict[str, float]
    at_bounds: tuple[str, ...]
    load_signal_used: bool
    load_signal_r2: float | None
    identified_co2_g_s: np.ndarray


def co2_priors(initial: CO2Parameters, has_cold_start: bool, has_load_signal: bool) -> dict[str, Prior]:
    """Priors around the engine-type values of ``initial`` (``simcore.co2.initial_co2_parameters``).

    The levels are weakly held: the bags always inform them. The shape terms are fitted only on the engine
    load: four bags cannot tell a speed effect from a load effect (along the WLTP both rise from phase to
    phase), so without it a free shape term fits the bags' noise and extrapolates it to the NEDC (on the
    development set without load signals, free shape terms doubled the spread of the NEDC error). Without a
    cold part in the test the cold exponent has nothing to be fitted on and keeps its value.
    """
    shape_sigma = SHAPE_PRIOR_SIGMA if has_load_signal else dict.fromkeys(SHAPE_PRIOR_SIGMA, 0.0)
    return {
        "a": Prior(initial.a, 0.1),
        "l": Prior(initial.l, 1.0),
        "t": Prior(initial.t, 1.5 if has_cold_start else 0.0),
        **{name: Prior(getattr(initial, name), sigma) for name, sigma in shape_sigma.items()},
    }


def rebuilt_instantaneous_co2_g_s(
    times_s: np.ndarray, engine_load_pct: np.ndarray, phase_bounds_s: tuple[float, ...], bag_g: np.ndarray
) -> np.ndarray:
    """Each phase's bag [g] apportioned second by second in proportion to the engine load [g/s]."""
    load = np.maximum(np.asarray(engine_load_pct, dtype=float), 0.0)
    per_phase = phase_integrals(times_s, load, phase_bounds_s)
    scale = np.divide(bag_g, per_phase, out=np.zeros_like(bag_g), where=per_phase > 0.0)
    return load * scale[_phase_index(times_s, phase_bounds_s)]


def _phase_index(times_s: np.ndarray, bounds: tuple[float, ...]) -> np.ndarray:
    return np.clip(np.searchsorted(np.asarray(bounds[1:-1]), times_s, side="right"), 0, len(bounds) - 2)


def _co2_g_s(series: OperatingSeries, params: CO2Parameters, ctx: EngineMapContext) -> np.ndarray:
    fuel = fuel_rate_g_s(
        series.engine_power_kw, series.engine_speed_rpm, series.coolant_temperature_c, params, ctx, series.idling
    )
    return co2_rate_g_s(fuel, ctx)


def calibrate_co2(
    series: OperatingSeries,
    bag_co2_g_km: np.ndarray,
    phase_bounds_s: tuple[float, ...],
    ctx: EngineMapContext,
    initial: CO2Parameters,
    has_cold_start: bool,
    engine_load_pct: np.ndarray | None = None,
) -> CO2Fit:
    """Willans parameters reproducing the measured bags (see the module docstring for the estimate)."""
    distances = phase_distances_km(series.times_s, series.velocity_kmh, phase_bounds_s)
    bag_g = np.asarray(bag_co2_g_km, dtype=float) * distances
    rebuilt, r2 = None, None
    if engine_load_pct is not None:
        rebuilt = rebuilt_instantaneous_co2_g_s(series.times_s, engine_load_pct, phase_bounds_s, bag_g)
        priors = co2_priors(initial, has_cold_start, has_load_signal=True)
        fit = _map_fit(series, bag_g, phase_bounds_s, ctx, priors, initial, rebuilt)
        blocks = _blocks(series.times_s, phase_bounds_s)
        r2 = _explained_share(_block_sums(_co2_g_s(series, fit[0], ctx), blocks), _block_sums(rebuilt, blocks))
    load_used = r2 is not None and r2 >= MIN_LOAD_SIGNAL_R2
    if not load_used:  # no signal, or one that does not follow the engine: the bags alone decide
        priors = co2_priors(initial, has_cold_start, has_load_signal=False)
        fit = _map_fit(series, bag_g, phase_bounds_s, ctx, priors, initial, None)
    params, names, covariance, data_chi2, data_count = fit
    # The bags (and load blocks) scattering more than their stated uncertainty widen the covariance.
    covariance = covariance * max(1.0, data_chi2 / max(data_count - len(names), 1))
    co2 = _co2_g_s(series, params, ctx)
    simulated = phase_integrals(series.times_s, co2, phase_bounds_s)
    if load_used:
        identified = rebuilt
    else:
        scale = np.divide(bag_g, simulated, out=np.ones_like(bag_g), where=simulated > 0.0)
        identified = co2 * scale[_phase_index(series.times_s, phase_bounds_s)]
    sigma = np.sqrt(np.diag(covariance))
    return CO2Fit(
        parameters=params,
        phase_errors_pct=tuple(float(v) for v in (simulated / bag_g - 1.0) * 100.0),
        fitted=names,
        covariance=covariance,
        identification={name: float(s / priors[name].sigma) for name, s in zip(names, sigma, strict=True)},
        at_bounds=tuple(
            name for name in names
            if any(bound != 0.0 and np.isclose(getattr(params, name), bound) for bound in BOUNDS[name])
        ),
        load_signal_used=load_used,
        load_signal_r2=r2,
        identified_co2_g_s=identified,
    )


def _blocks(times_s: np.ndarray, phase_bounds_s: tuple[float, ...]) -> np.ndarray:
    """Each sample's block of ``LOAD_BLOCK_S`` seconds, counted from its phase's start (no block spans two phases)."""
    phase = _phase_index(times_s, phase_bounds_s)
    offset = (times_s - np.asarray(phase_bounds_s)[phase]) // LOAD_BLOCK_S
    _, block = np.unique(np.column_stack((phase, offset)), axis=0, return_inverse=True)
    return block.ravel()


def _block_sums(values: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    return np.bincount(blocks, weights=values)


def _explained_share(model: np.ndarray, observed: np.ndarray) -> float:
    """1 − SS_res / SS_tot of ``observed`` against ``model``."""
    residual = observed - model
    spread = observed - observed.mean()
    total = float(spread @ spread)
    return 1.0 - float(residual @ residual) / total if total > 0.0 else 0.0


def _map_idle_fuel_g_s(params: CO2Parameters, ctx: EngineMapContext) -> float:
    """The warm map's fuel [g/s] at the idle speed and zero brake power."""
    speed = np.array([ctx.idle_speed_rpm])
    return float(fuel_rate_g_s(np.array([1e-6]), speed, np.array([params.trg_c]), params, ctx)[0])


def _map_fit(series, bag_g, bounds, ctx, priors, start: CO2Parameters, rebuilt):
    """The weighted least squares of the module docstring: (parameters, fitted names, their covariance, the χ²
    of the data residuals and their number)."""
    names = tuple(name for name, prior in priors.items() if prior.sigma > 0.0)
    fixed = {name: prior.mean for name, prior in priors.items() if prior.sigma == 0.0}
    base = replace(start, **fixed)
    mean = np.array([priors[k].mean for k in names])
    sigma = np.array([priors[k].sigma for k in names])
    lower = np.array([BOUNDS[k][0] for k in names])
    upper = np.array([BOUNDS[k][1] for k in names])
    x0 = np.clip(np.array([getattr(start, k) for k in names]), lower + 1e-9, upper - 1e-9)
    if rebuilt is not None:
        blocks = _blocks(series.times_s, bounds)
        observed = _block_sums(rebuilt, blocks)
        block_phase = np.bincount(blocks, weights=_phase_index(series.times_s, bounds)) / np.bincount(blocks)
        blocks_per_phase = np.bincount(block_phase.astype(int), minlength=len(bag_g))
        block_sigma = BLOCK_SIGMA_RELATIVE * (bag_g / blocks_per_phase)[block_phase.astype(int)]

    def parameters_of(x) -> CO2Parameters:
        return replace(base, **dict(zip(names, map(float, x), strict=True)))

    def data_residuals(x):
        co2 = _co2_g_s(series, parameters_of(x), ctx)
        parts = [(phase_integrals(series.times_s, co2, bounds) / bag_g - 1.0) / BAG_SIGMA_RELATIVE]
        if rebuilt is not None:
            parts.append((_block_sums(co2, blocks) - observed) / block_sigma)
        elif ctx.idle_fuel_g_s is not None:
            parts.append([(_map_idle_fuel_g_s(parameters_of(x), ctx) / ctx.idle_fuel_g_s - 1.0) / IDLE_CONTINUITY_SIGMA_RELATIVE])
        return np.concatenate(parts)

    def residuals(x):
        return np.concatenate((data_residuals(x), (x - mean) / sigma))

    fit = bounded_least_squares(residuals, x0, lower, upper, sigma)
    covariance = np.linalg.pinv(fit.jacobian.T @ fit.jacobian)
    data = data_residuals(fit.x)
    return parameters_of(fit.x), names, covariance, float(data @ data), data.size
