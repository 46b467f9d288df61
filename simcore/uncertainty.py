"""How sure a predicted cycle's CO2 is: a 95 % interval of its combined value and of each NEDC phase, and
the share of its variance from each source.

The sources are taken as independent and combined in variance (first-order propagation), for the combined
value and for each phase alike:

* ``co2_parameters``: the calibrated Willans parameters' posterior covariance (``simcore.calibrate.co2``: the
  bags' measurement uncertainty, the engine load where given, the priors), widened by the bags' reduced χ²
  where the bags scatter more than their stated uncertainty, through the cycle's sensitivity to each
  parameter;
* ``engine_speed``, ``coolant_temperature``, ``alternator``: the residual of each identified submodel on its
  re-simulated WLTP test (1 σ), applied to the predicted cycle as an offset of that signal;
* ``structural``: the model's own error out of sample, the part of the error that none of the above
  explains (``STRUCTURAL_ERROR_PCT``): a term per gearbox type and one per calibration state
  (``simcore.types.CalibrationState``), added in variance.

The sensitivities are evaluated on the simulated cycle's own operating series (power, speed, coolant): the
fuel map is re-evaluated with the perturbed parameter or signal, with the engine's operation held.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from simcore.calibrate.co2 import SHAPE_PRIOR_SIGMA
from simcore.co2 import CO2Parameters, EngineMapContext, co2_rate_g_s, fuel_rate_g_s
from simcore.cycles import phase_distances_km, phase_integrals
from simcore.types import CalibrationReport, CalibrationState, CycleResult, CycleUncertainty, GearboxType

Z_95 = 1.959964
# A mean absolute error is 0.8 σ for a normal error.
MAE_TO_SIGMA = 1.2533
COMBINED = "combined"
GEARBOX_TYPES: tuple[GearboxType, ...] = ("manual", "automatic", "cvt")
GEARBOX_WITHOUT_TRUTH = "gearbox_without_truth"

# The model's structural error [% of the predicted value, 1 σ] of the NEDC's combined value and of each phase:
# per gearbox type, and per calibration state (``CalibrationState.flags``) on top of it, in variance. They are
# the joint maximum-likelihood terms over every shared set (``dev-cases``: 24 synthetic vehicles H and L;
# ``co2mpas-physics-cases``: 3 of the official tool's demo vehicles with a truth; ``load-signal-cases/
# per-revolution``, ``/torque``, ``/none``: the same 3 with other engine-load columns) beside the variance the
# other sources give each value, as ``co2ta validate ../shared/data`` prints them
# (``app.validation.structural_estimate``; ``tests/app/test_structural_constants.py`` fails when they drift
# from it). A term a phase lacks had too few values to be estimated: its values were pooled into the others'.
# No CVT has a known NEDC: a gearbox type without a term takes the largest gearbox term of the phase.
# Re-estimated with simcore-0.4.16, which calibrates an automatic's shift model on all the family's tests at once
# (``simcore.calibrate.shifting.calibrate_shifting``): UDC automatic 1.66 → 1.50, EUDC automatic 1.46 → 1.12. The
# history of these terms is in ``docs/benchmarks.md``. Shape terms at their priors has a term of its own (0: the
# values with a shape term informed, by the load signal or the idle, err as much); 3 values have a load signal left
# out (the torque set), too few for a term.
# No shared value comes from a calibration that failed a check: that term (``quality_check_failed``) is estimated
# on the shared cases broken one way at a time (``co2ta checks ../shared/data``: the 127 NEDC values whose
# calibration failed a check, of one bag 5 % high, the low and medium bags swapped, the capacity halved), beside
# the other sources and the rest of each value's state; ``tests/app/evidence/test_check_corpus.py`` holds it.
STRUCTURAL_ERROR_PCT: dict[str, dict[str, float]] = {
    COMBINED: {"manual": 1.10, "automatic": 0.00, "shape_terms_at_priors": 0.00, "quality_check_failed": 3.15},
    "udc": {"manual": 1.82, "automatic": 1.50, "shape_terms_at_priors": 0.00, "quality_check_failed": 4.27},
    "eudc": {"manual": 0.76, "automatic": 1.12, "shape_terms_at_priors": 0.00, "quality_check_failed": 2.59},
}
# On the WLTP self-check the other sources explain the whole error (it is judged against the bags the model
# was fitted on).
SELF_CHECK_STRUCTURAL_ERROR_PCT = 0.0
SOURCES = ("co2_parameters", "engine_speed", "coolant_temperature", "alternator", "structural")
SHAPE_TERMS = tuple(SHAPE_PRIOR_SIGMA)
# A shape term counts as informed by the data once its posterior σ is below half its prior's
# (``CO2Fit.identification``); a term held at its prior is not fitted at all.
SHAPE_TERM_INFORMED_BELOW = 0.5


@dataclass(frozen=True)
class CalibrationUncertainty:
    """What the calibration on one WLTP test knows about its own errors (1 σ each)."""

    co2_fitted: tuple[str, ...]
    co2_covariance: np.ndarray
    engine_speed_rpm: float
    coolant_temperature_k: float
    alternator_current_a: float


@dataclass(frozen=True)
class StructuralError:
    """The structural σ [% of the predicted value, 1 σ] of a cycle's combined value (``COMBINED``) and of each
    phase that gets an interval of its own, and what widened it beyond the gearbox type's term."""

    pct: dict[str, float]
    calibration_state: CalibrationState | None = None
    widened_by: tuple[str, ...] = ()


SELF_CHECK_STRUCTURAL_ERROR = StructuralError({COMBINED: SELF_CHECK_STRUCTURAL_ERROR_PCT})


def calibration_state(report: CalibrationReport, gearbox_type: GearboxType) -> CalibrationState:
    """The state of the calibration ``report`` tells of, for a vehicle with ``gearbox_type``."""
    return CalibrationState(
        gearbox_type=gearbox_type,
        shape_terms_at_priors=all(
            report.parameters.get(f"co2_{name}_identification", 1.0) >= SHAPE_TERM_INFORMED_BELOW for name in SHAPE_TERMS
        ),
        quality_check_failed=any(not quality.passed for quality in report.quality),
        # a file without the column has none to leave out: its shape terms stay at their priors
        load_signal_left_out=not report.load_signal_used and bool(report.load_signal_note),
    )


def structural_error(
    state: CalibrationState, table: dict[str, dict[str, float]] = STRUCTURAL_ERROR_PCT
) -> StructuralError:
    """The structural σ per phase of ``table`` (``STRUCTURAL_ERROR_PCT``, or one re-estimated) for a
    calibration in ``state``: the gearbox type's term (the largest gearbox term where the type has none) and
    the term of each flag set, added in variance."""
    pct, widened_by = {}, {}
    for phase, terms in table.items():
        gearbox_terms = [terms[gearbox] for gearbox in GEARBOX_TYPES if gearbox in terms]
        if state.gearbox_type in terms:
            variance = terms[state.gearbox_type] ** 2
        else:
            variance = max(gearbox_terms, default=0.0) ** 2
            widened_by[GEARBOX_WITHOUT_TRUTH] = None
        for flag in state.flags:
            if terms.get(flag, 0.0) > 0.0:
                variance += terms[flag] ** 2
                widened_by[flag] = None
        pct[phase] = float(np.sqrt(variance))
    return StructuralError(pct, state, tuple(widened_by))


def cycle_uncertainty(
    co2_g_km: float,
    phases_g_km: dict[str, float],
    series: dict[str, np.ndarray],
    phase_bounds_s: tuple[float, ...],
    params: CO2Parameters,
    ctx: EngineMapContext,
    alternator_kw_per_a: float,
    calibration: CalibrationUncertainty,
    structural: StructuralError,
) -> CycleUncertainty:
    """The intervals of a simulated cycle (``co2_g_km``, ``phases_g_km`` in the order of ``phase_bounds_s``,
    its 1 Hz ``series``) predicted with ``params``: of the combined value, and of each phase ``structural``
    has a σ for."""
    times = series["times_s"]
    power, speed, coolant = series["engine_power_kw"], series["engine_speed_rpm"], series["coolant_temperature_c"]
    idling = series["idling"]
    phase_km = phase_distances_km(times, series["velocity_kmh"], phase_bounds_s)

    def g_km(trial: CO2Parameters = params, p=power, n=speed, t=coolant) -> np.ndarray:
        """The combined value and each phase's [g/km]."""
        phase_g = phase_integrals(times, co2_rate_g_s(fuel_rate_g_s(p, n, t, trial, ctx, idling), ctx), phase_bounds_s)
        return np.concatenate(([phase_g.sum() / phase_km.sum()], phase_g / phase_km))

    base = g_km()
    running = speed > 0.0
    if calibration.co2_fitted:
        gradient = np.array([_parameter_slope(g_km, params, name, calibration.co2_covariance[i, i])
                             for i, name in enumerate(calibration.co2_fitted)])
        parameter_variance = np.einsum("iv,ij,jv->v", gradient, calibration.co2_covariance, gradient)
    else:
        parameter_variance = np.zeros_like(base)
    variances = {
        "co2_parameters": parameter_variance,
        "engine_speed": (g_km(n=np.where(running & ~idling, speed + calibration.engine_speed_rpm, speed)) - base) ** 2,
        "coolant_temperature": (g_km(t=np.minimum(coolant + calibration.coolant_temperature_k,
                                                  max(params.trg_c, float(coolant.max())))) - base) ** 2,
        "alternator": (g_km(p=np.where(running, power + alternator_kw_per_a * calibration.alternator_current_a,
                                       power)) - base) ** 2,
    }
    values = {COMBINED: co2_g_km, **phases_g_km}
    intervals = {}
    for index, (name, value) in enumerate(values.items()):
        if name not in structural.pct:
            continue
        shares = {source: float(variance[index]) for source, variance in variances.items()}
        structural_sigma = structural.pct[name] / 100.0 * value
        shares["structural"] = structural_sigma**2
        total = sum(shares.values())
        sigma = float(np.sqrt(total))
        intervals[name] = CycleUncertainty(
            interval_g_km=(value - Z_95 * sigma, value + Z_95 * sigma),
            sigma_g_km=sigma,
            variance_shares={source: (v / total if total > 0.0 else 0.0) for source, v in shares.items()},
            structural_sigma_g_km=structural_sigma,
            calibration_state=structural.calibration_state,
            widened_by=structural.widened_by,
        )
    combined = intervals.pop(COMBINED)
    return replace(combined, phases=intervals)


def _parameter_slope(g_km, params: CO2Parameters, name: str, variance: float) -> np.ndarray:
    """d(g/km)/d(parameter) of each value ``g_km`` gives, by a central difference over a tenth of the
    parameter's posterior σ."""
    step = 0.1 * float(np.sqrt(max(variance, 0.0))) or 1e-6 * max(abs(getattr(params, name)), 1.0)
    value = getattr(params, name)
    return (g_km(replace(params, **{name: value + step})) - g_km(replace(params, **{name: value - step}))) / (2 * step)


def shape_mixture(weighted: list[tuple[float, CycleResult]]) -> CycleResult:
    """One cycle predicted under each fuel-map shape family with its posterior weight (``weighted``, the heavier
    first; ``simcore.calibrate.co2.shape_family_weights``): the weighted mean of every value and of each source's
    variance. The spread of the families' values about their mean is not added: on the shared sets it does not
    follow the errors (its correlation with the mean's |error| is −0.31 over the 54 NEDC values calibrated on their
    bags alone, −0.24 on the UDC), which the structural term, estimated beside the other sources, holds. The series
    are the heavier family's, its CO2 rate the weighted one."""
    if len(weighted) == 1:
        return weighted[0][1]
    weights = np.array([weight for weight, _ in weighted])
    results = [result for _, result in weighted]
    heavier = results[0]

    def mean(values) -> float:
        return float(np.dot(weights, values))

    def mixed_uncertainty(value: float, uncertainties: list[CycleUncertainty], phases: dict) -> CycleUncertainty:
        variances = np.array([u.sigma_g_km**2 for u in uncertainties])
        total = mean(variances)
        sigma = float(np.sqrt(total))
        shares = {source: mean(variances * [u.variance_shares[source] for u in uncertainties]) / total
                  for source in uncertainties[0].variance_shares}
        return replace(uncertainties[0], interval_g_km=(value - Z_95 * sigma, value + Z_95 * sigma), sigma_g_km=sigma,
                       variance_shares=shares,
                       structural_sigma_g_km=float(np.sqrt(mean([u.structural_sigma_g_km**2 for u in uncertainties]))),
                       phases=phases)

    co2_g_km = mean([r.co2_g_km for r in results])
    phases_g_km = {phase: mean([r.phases_g_km[phase] for r in results]) for phase in heavier.phases_g_km}
    uncertainty = None
    if heavier.uncertainty is not None:
        phase_uncertainties = {phase: mixed_uncertainty(phases_g_km[phase], [r.uncertainty.phases[phase] for r in results], {})
                               for phase in heavier.uncertainty.phases}
        uncertainty = mixed_uncertainty(co2_g_km, [r.uncertainty for r in results], phase_uncertainties)
    fuel = None if heavier.fuel_l_100km is None else mean([r.fuel_l_100km for r in results])
    series = {**heavier.series, "co2_g_s": np.tensordot(weights, [r.series["co2_g_s"] for r in results], axes=1)}
    return replace(heavier, co2_g_km=co2_g_km, phases_g_km=phases_g_km, fuel_l_100km=fuel, series=series,
                   uncertainty=uncertainty)
