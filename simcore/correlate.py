"""The type-approval correlation: calibrate on WLTP-H/L, predict NEDC-H/L (a family of one vehicle: H or L).

Regulatory rule (Impl. Reg. 2017/1153 Annex I, as the official tool implements it): NEDC-H is predicted
with the models calibrated on WLTP-H and NEDC-L with those of WLTP-L. NEDC boundary conditions: 25 °C
start, battery state of charge 99 %, one dyno axis, the NEDC profile for the gearbox type (the R83
schedule for manual boxes), the declared start-stop activation time. Every result also carries the
self-prediction of each WLTP test on the theoretical WLTC, the calibration's own quality signal.

An engine-load column that agrees with its WLTP test (``simcore.calibrate.co2``) shapes the fuel map within the
phases, where the bags cannot see; the agreement tests cannot always tell its form: a calculated load over the
full-load charge at each speed, read per revolution, explains the block-to-block CO2 as well as read right (R²
0.996 against 0.996 on textbook columns of the dev vehicles) with its idle within the limit, and takes the NEDC
4-6 % off. So the NEDC is predicted with the column and on the bags alone, and the column is left out, saying why,
where its NEDC lies outside the 95 % interval of the bags' own prediction: the bags are the measurement, and a
right column moves the NEDC within it (by at most 1.8 % on every shared and JRC vehicle, none of them left out).

Calibrated on its bags alone, a test's fuel map has two shapes the bags weigh (``simcore.calibrate.co2``), one
posterior for the family's engine from the evidence of all its tests calibrated so: each test is finished under
both, and its NEDC and WLTP self-check are their weighted means; its report is the heavier shape's.

An automatic's shift model is the family's: the tests of an interpolation family share their powertrain, so one
box's limits are fitted on the gears of all its tests at once (``simcore.calibrate.shifting.calibrate_shifting``),
where each test alone would extrapolate its own load to the NEDC's cruises. Every other submodel but the map's
shape is the test's own.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from simcore import MODEL_VERSION
from simcore.calibrate.co2 import shape_family_weights
from simcore.calibrate.vehicle import (
    PreparedCalibration,
    finish_calibration,
    measured_combined_g_km,
    prepare_family,
)
from simcore.cycles import (
    WLTC_CLASS3B_MIN_VELOCITY_KMH,
    Cycle,
    downscaled,
    downscaling_factor,
    nedc,
    power_to_mass_ratio_w_per_kg,
    wltc,
    wltc_class,
)
from simcore.electrics import WLTP_INITIAL_SOC_PCT
from simcore.simulate import VehicleModel, simulate
from simcore.types import (
    CalibrationReport,
    CorrelationCase,
    CorrelationResult,
    CycleConditions,
    CycleResult,
    CycleUncertainty,
    FitQuality,
    RoadLoad,
    WltpMeasurement,
)
from simcore.uncertainty import (
    SELF_CHECK_STRUCTURAL_ERROR,
    StructuralError,
    calibration_state,
    cycle_uncertainty,
    shape_mixture,
    structural_error,
)

NEDC_INITIAL_TEMPERATURE_C = 25.0
NEDC_INITIAL_SOC_PCT = 99.0
NEDC_DYNO_AXES = 1
# Beyond this deviation of the WLTP self-prediction from the measured WLTP the calibration is not trusted.
WLTP_SELF_CHECK_TOLERANCE_PCT = 4.0


def conditions_on_cycle(
    cycle: Cycle,
    name: str,
    road_load: RoadLoad,
    initial_temperature_c: float,
    initial_soc_pct: float,
    gears: np.ndarray | None,
    declared_g_km: float | None,
) -> CycleConditions:
    """Boundary conditions that drive ``cycle``'s speed trace and integrate over its phases."""
    return CycleConditions(
        name=name,
        road_load=road_load,
        times_s=cycle.times_s,
        velocity_kmh=cycle.velocity_kmh,
        phase_names=cycle.phase_names,
        phase_bounds_s=cycle.phase_bounds_s,
        initial_temperature_c=initial_temperature_c,
        initial_state_of_charge_pct=initial_soc_pct,
        gears=gears,
        declared_co2_g_km=declared_g_km,
    )


def nedc_conditions(model: VehicleModel, road_load: RoadLoad, name: str, declared: float | None) -> tuple[CycleConditions, Cycle]:
    """NEDC boundary conditions for one vehicle."""
    gearbox = model.spec.drivetrain.gearbox_type
    cycle = nedc(gearbox, len(model.gear_ratios) if gearbox == "manual" else None)
    road_load = replace(road_load, n_dyno_axes=NEDC_DYNO_AXES)
    conditions = conditions_on_cycle(
        cycle, name, road_load, NEDC_INITIAL_TEMPERATURE_C, NEDC_INITIAL_SOC_PCT, cycle.gears, declared
    )
    return conditions, cycle


def theoretical_wltc_conditions(model: VehicleModel, test: WltpMeasurement, name: str) -> tuple[CycleConditions, list[str]]:
    """The theoretical WLTC of the vehicle's class for the WLTP self-prediction.

    The class follows the power-to-mass ratio and the declared maximum speed (3b when unknown); a
    vehicle whose rated power barely covers the class's decisive acceleration drives it downscaled
    (GTR 15 Annex 1 §8, on this test's mass and road loads). Manual boxes keep the gears identified on
    the measured test (the theoretical trace and the driven one agree within the trace tolerance); that
    is flagged, as the official tool does, because those gears are not the legally computed ones.
    """
    warnings = []
    road_load = test.road_load
    rated_kw = model.spec.engine.max_power_kw
    power_to_mass = power_to_mass_ratio_w_per_kg(rated_kw, road_load.mass_running_order_kg or road_load.test_mass_kg)
    key = wltc_class(power_to_mass, test.maximum_velocity_kmh or WLTC_CLASS3B_MIN_VELOCITY_KMH)
    factor = downscaling_factor(
        key, rated_kw, road_load.test_mass_kg, road_load.f0_n, road_load.f1_n_per_kmh, road_load.f2_n_per_kmh2
    )
    cycle = downscaled(wltc(key), key, factor)
    gears = None
    if model.spec.drivetrain.gearbox_type == "manual":
        measured_gears = np.asarray(test.gears if test.gears is not None else [], dtype=int)
        if measured_gears.size == cycle.times_s.size:
            gears = measured_gears
        else:
            gears = _gears_from_velocity_bands(model, cycle.velocity_kmh)
        warnings.append(f"{name}: manual gears on the theoretical WLTC are taken from the measured test, not from the legal gear-shift calculation")
    conditions = conditions_on_cycle(
        cycle, name, test.road_load, test.initial_temperature_c, WLTP_INITIAL_SOC_PCT, gears, test.declared_co2_g_km
    )
    return conditions, warnings


def _gears_from_velocity_bands(model: VehicleModel, velocity_kmh: np.ndarray) -> np.ndarray:
    """The highest gear keeping the engine above 1.3 × idle (a fallback when no gears were measured)."""
    svr = model.speed_velocity_ratios
    speeds = np.asarray(velocity_kmh)[:, None] * svr[None, 1:]
    usable = speeds >= 1.3 * model.idle.hot_idle_rpm
    highest = np.where(usable.any(axis=1), usable.shape[1] - np.argmax(usable[:, ::-1], axis=1), 1)
    return np.where(np.asarray(velocity_kmh) > 0.0, highest, 0)


def _declared_equivalent(result: CycleResult, case: CorrelationCase) -> CycleResult:
    """Ki applied: the value comparable with the declared (Ki-corrected) NEDC figure."""
    def corrected(value: float) -> float:
        return value * case.ki_multiplicative + case.ki_additive_g_km

    def corrected_uncertainty(uncertainty: CycleUncertainty) -> CycleUncertainty:
        low, high = uncertainty.interval_g_km
        return replace(
            uncertainty,
            interval_g_km=(corrected(low), corrected(high)),
            sigma_g_km=uncertainty.sigma_g_km * case.ki_multiplicative,
            structural_sigma_g_km=uncertainty.structural_sigma_g_km * case.ki_multiplicative,
            phases={phase: corrected_uncertainty(value) for phase, value in uncertainty.phases.items()},
        )

    return replace(
        result,
        co2_g_km=corrected(result.co2_g_km),
        phases_g_km={k: corrected(v) for k, v in result.phases_g_km.items()},
        uncertainty=None if result.uncertainty is None else corrected_uncertainty(result.uncertainty),
    )


def with_uncertainty(model: VehicleModel, result: CycleResult, conditions: CycleConditions,
                     structural: StructuralError) -> CycleResult:
    """``result`` with its 95 % intervals (``simcore.uncertainty``)."""
    electrics = model.electrics
    uncertainty = cycle_uncertainty(
        result.co2_g_km, result.phases_g_km, result.series, conditions.phase_bounds_s, model.co2, model.engine_map,
        electrics.alternator_voltage_v / (1000.0 * electrics.alternator_efficiency), model.uncertainty, structural,
    )
    return replace(result, uncertainty=uncertainty)


def deviation_pct(predicted: float, declared: float | None) -> float | None:
    """(predicted / declared − 1) · 100, or None without a declared value."""
    if declared is None or declared <= 0.0:
        return None
    return (predicted / declared - 1.0) * 100.0


def _failures(report: CalibrationReport) -> list[str]:
    return [failure_message(report.cycle, quality) for quality in report.quality if not quality.passed]


def failure_message(cycle: str, quality: FitQuality) -> str:
    """Why a submodel failed its check: its metric against the limit, or first the reason a check with a
    ``detail`` failed for (the CO2 fit's parameters at their bounds, whatever its phase error)."""
    measured = f"{quality.metric} = {quality.value:.3g}, limit {quality.limit:g}"
    if quality.detail:
        return f"{cycle}: {quality.submodel} failed its quality check: {quality.detail} ({measured})"
    return f"{cycle}: {quality.submodel} failed its quality limit ({measured})"


def _family_shape_weights(bags_only: list[PreparedCalibration]) -> dict[str | None, float]:
    """The posterior weight of each fuel-map shape family from the bags of every test calibrated without a load
    signal (``bags_only``): one engine in each (``simcore.calibrate.co2.shape_family_weights``). Each test's own
    choice ({None: 1}) where no test was."""
    evidence = [test.shape_evidence for test in bags_only if test.shape_evidence is not None]
    return shape_family_weights(evidence) if evidence else {None: 1.0}


# One test's calibrations: (weight, model, report) per fuel-map shape it was finished under, the heavier first; one,
# of weight 1, where the load signal shaped the map or a single shape was weighed.
Calibrations = list[tuple[float, VehicleModel, CalibrationReport]]


def _bags_only_calibrations(prepared: PreparedCalibration, weights: dict[str | None, float]) -> Calibrations:
    """``prepared`` finished on its bags alone under each shape family of ``weights``, the heavier first, each
    report carrying the official shape's weight."""
    official = weights.get("official", 0.0)
    calibrations = []
    for family, weight in sorted(weights.items(), key=lambda item: -item[1]):
        model, report = finish_calibration(prepared, family, use_load_signal=False)
        if family is not None:
            report = replace(report, parameters={**report.parameters, "co2_official_shape_weight": official})
        calibrations.append((weight, model, report))
    return calibrations


def _predicted_nedc(model: VehicleModel, report: CalibrationReport, road_load: RoadLoad, name: str,
                    declared: float | None) -> CycleResult:
    """The NEDC ``name`` of ``model``, with its 95 % intervals for the calibration ``report`` tells of."""
    conditions, cycle = nedc_conditions(model, road_load, name, declared)
    predicted = simulate(model, conditions, cycle.clutch_disengaged)
    structural = structural_error(calibration_state(report, model.spec.drivetrain.gearbox_type))
    return with_uncertainty(model, predicted, conditions, structural)


def _mixed_nedc(calibrations: Calibrations, road_load: RoadLoad, name: str, declared: float | None) -> CycleResult:
    """The NEDC ``name`` under each calibration, weighed (``simcore.uncertainty.shape_mixture``)."""
    return shape_mixture([(weight, _predicted_nedc(model, report, road_load, name, declared))
                          for weight, model, report in calibrations])


def load_signal_contradiction(nedc_name: str, form: str, with_signal: CycleResult, bags_only: CycleResult) -> str:
    """Why a load column that agrees with the WLTP test is left out: the NEDC it predicts lies outside the 95 %
    interval of the bags' own prediction (the module docstring); '' where it lies inside."""
    low, high = bags_only.uncertainty.interval_g_km
    if low <= with_signal.co2_g_km <= high:
        return ""
    move = (with_signal.co2_g_km / bags_only.co2_g_km - 1.0) * 100.0
    return (
        f"the engine-load column was left out: read as {form.replace('_', ' ')} it agrees with the test, but it "
        f"takes the {nedc_name.upper().replace('_', '-')} to {with_signal.co2_g_km:.1f} g/km, {move:+.2f} % from the "
        f"bags' own prediction of {bags_only.co2_g_km:.1f} g/km and outside its 95 % interval "
        f"({low:.1f}-{high:.1f} g/km): the column's shape of the map contradicts the bags"
    )


def _weigh_load_signals(pairs, prepared: dict[str, PreparedCalibration], with_signal: set[str]):
    """Each test of ``with_signal`` (a load-column reading agrees with it) that predicts an NEDC, calibrated with the
    column and on its bags alone, and the column weighed by the NEDC each predicts (``load_signal_contradiction``):
    (the calibrations kept, by test, with the shape families' weights they were finished under, {None: 1} for the
    column's; the NEDC prediction of each column kept, by test; why a column was left out, by test)."""
    finished: dict[str, tuple[dict[str | None, float], Calibrations]] = {}
    signal_predictions: dict[str, CycleResult] = {}
    contradictions: dict[str, str] = {}
    for wltp_name, _, nedc_name, nedc_road_load, declared in pairs:
        if wltp_name not in with_signal or nedc_road_load is None:
            continue
        model, report = finish_calibration(prepared[wltp_name])
        finished[wltp_name] = ({None: 1.0}, [(1.0, model, report)])
        signal_predictions[wltp_name] = _predicted_nedc(model, report, nedc_road_load, nedc_name, declared)
        # the family's shape as it would be with this test's column left out
        weights = _family_shape_weights([prepared[name] for name in prepared if name not in with_signal - {wltp_name}])
        bags_only = _bags_only_calibrations(prepared[wltp_name], weights)
        note = load_signal_contradiction(nedc_name, prepared[wltp_name].load_signal_form,
                                         signal_predictions[wltp_name],
                                         _mixed_nedc(bags_only, nedc_road_load, nedc_name, declared))
        if note:
            contradictions[wltp_name] = note
            finished[wltp_name] = (weights, bags_only)
            del signal_predictions[wltp_name]
    return finished, signal_predictions, contradictions


def correlate(case: CorrelationCase) -> CorrelationResult:
    """Calibrate on each WLTP test and predict the NEDC of the same vehicle (see the module docstring):
    of vehicle H, of vehicle L, or of both."""
    if (case.wltp_h is None or case.nedc_h is None) and (case.wltp_l is None or case.nedc_l is None):
        raise ValueError("a family needs the WLTP test and the NEDC of vehicle H, of vehicle L, or of both")
    failures: list[str] = []
    warnings: list[str] = []
    calibrations: dict[str, CalibrationReport] = {}
    predictions: dict[str, CycleResult] = {}
    self_checks: dict[str, CycleResult] = {}
    pairs = (
        ("wltp_h", case.wltp_h, "nedc_h", case.nedc_h, case.nedc_h_declared_g_km),
        ("wltp_l", case.wltp_l, "nedc_l", case.nedc_l, case.nedc_l_declared_g_km),
        ("wltp_m", case.wltp_m, None, None, None),
    )
    models: dict[str, VehicleModel] = {}
    prepared = prepare_family(case.vehicle, {wltp_name: test for wltp_name, test, *_ in pairs if test is not None})
    with_signal = {name for name, test in prepared.items() if test.load_signal_form is not None}
    finished, signal_predictions, contradictions = _weigh_load_signals(pairs, prepared, with_signal)
    family_weights = _family_shape_weights([prepared[name] for name in prepared
                                            if name not in with_signal or name in contradictions])
    for wltp_name, test, nedc_name, nedc_road_load, declared in pairs:
        if test is None:
            continue
        if wltp_name in contradictions:
            weights, test_calibrations = finished[wltp_name]
            if weights != family_weights:
                test_calibrations = _bags_only_calibrations(prepared[wltp_name], family_weights)
            test_calibrations = [
                (weight, model, replace(report, load_signal_note=contradictions[wltp_name],
                                        warnings=(*report.warnings, f"{wltp_name}: {contradictions[wltp_name]}")))
                for weight, model, report in test_calibrations
            ]
        elif wltp_name in finished:
            test_calibrations = finished[wltp_name][1]
        elif wltp_name in with_signal:
            test_calibrations = [(1.0, *finish_calibration(prepared[wltp_name]))]
        else:
            test_calibrations = _bags_only_calibrations(prepared[wltp_name], family_weights)
        _, model, report = test_calibrations[0]
        models[wltp_name], calibrations[wltp_name] = model, report
        failures += _failures(report)
        warnings += list(report.warnings)
        conditions, wltc_warnings = theoretical_wltc_conditions(model, test, wltp_name)
        warnings += wltc_warnings
        self_check = shape_mixture([
            (weight, with_uncertainty(each, simulate(each, conditions), conditions, SELF_CHECK_STRUCTURAL_ERROR))
            for weight, each, _ in test_calibrations
        ])
        self_checks[wltp_name] = self_check
        measured = measured_combined_g_km(test)
        check = deviation_pct(self_check.co2_g_km, measured)
        if check is not None and abs(check) > WLTP_SELF_CHECK_TOLERANCE_PCT:
            failures.append(
                f"{wltp_name}: the WLTP self-prediction deviates {check:+.2f} % from the measured "
                f"{measured:.2f} g/km (tolerance ±{WLTP_SELF_CHECK_TOLERANCE_PCT:g} %)"
            )
        if nedc_name is not None and nedc_road_load is not None:
            predicted = (signal_predictions[wltp_name] if wltp_name in signal_predictions
                         else _mixed_nedc(test_calibrations, nedc_road_load, nedc_name, declared))
            predictions[nedc_name] = _declared_equivalent(predicted, case)
    # an engineering cycle runs on the models of vehicle H, or of L in a family of L alone
    reference = "wltp_h" if "wltp_h" in models else "wltp_l"
    for extra in case.extra_cycles:
        warnings.append(f"{extra.name}: engineering cycle predicted with the {reference.upper().replace('_', '-')} models")
    extras = tuple(_declared_equivalent(simulate(models[reference], extra), case) for extra in case.extra_cycles)
    deviations = {
        name: deviation_pct(predictions[name].co2_g_km, predictions[name].declared_co2_g_km) if name in predictions else None
        for name in ("nedc_h", "nedc_l")
    }
    return CorrelationResult(
        model_version=MODEL_VERSION,
        nedc_h=predictions.get("nedc_h"),
        wltp_h=self_checks.get("wltp_h"),
        calibrations=calibrations,
        deviation_pct=deviations,
        nedc_l=predictions.get("nedc_l"),
        wltp_l=self_checks.get("wltp_l"),
        wltp_m=self_checks.get("wltp_m"),
        extra_cycles=extras,
        failures=tuple(failures),
        warnings=tuple(warnings),
    )
