"""Calibration of every submodel on one measured WLTP test, in dependency order.

kinematics (radius, ratios, gears) → idle and thermostat → driveline power and slip → shifting (automatic)
→ electrics → CO2 parameters → coolant balance → start-stop, then a re-simulation of the measured test
with the complete model, which gives each submodel's fit quality against its stated limit. An automatic's shift
model is fitted on every test of the family at once (``prepare_family``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from simcore.calibrate.co2 import (
    LOAD_SIGNAL_FIT,
    CO2Fit,
    OperatingSeries,
    bags_only_shape_evidence,
    co2_fits,
    fit_of_shape_family,
    left_out_load_signal_note,
)
from simcore.calibrate.electrics import calibrate_electrics
from simcore.calibrate.engine_speed import (
    ENGINE_RUNNING_MIN_RPM,
    identify_idle,
    identify_slip,
    identify_thermostat_c,
)
from simcore.calibrate.gears import (
    coupled_samples,
    gear_ratios_from_svr,
    gears_consistency,
    identify_gears,
    identify_radius_factor,
    identify_speed_velocity_ratios,
)
from simcore.calibrate.shifting import ShiftingObservation, calibrate_shifting, observe_shifting
from simcore.calibrate.start_stop import calibrate_start_stop
from simcore.calibrate.thermal import calibrate_thermal
from simcore.clutch_tc import SlipModel, coupling_power_in_kw
from simcore.co2 import SHAPE_FAMILIES, EngineMapContext, fuel_rate_g_s, initial_co2_parameters
from simcore.cycles import WLTC_PHASE_BOUNDS_S, nedc, phase_distances_km
from simcore.electrics import WLTP_INITIAL_SOC_PCT, ElectricsModel, alternator_power_kw
from simcore.engine import (
    IdleModel,
    auxiliary_power_kw,
    brake_mean_effective_pressure_bar,
    engine_inertia_power_kw,
    full_load_curve,
    full_load_power_kw,
    mean_piston_speed_ms,
)
from simcore.final_drive import final_drive_efficiency, final_drive_power_in_kw
from simcore.gearbox import (
    gearbox_power_in_kw,
    gearbox_speed_in_rpm,
    gearbox_temperature_c,
    speed_velocity_ratios_rpm_per_kmh,
)
from simcore.gearshift.automatic import ShiftLimits
from simcore.gearshift.cvt import CVTModel, fit_cvt
from simcore.simulate import MIN_DRIVING_SPEED_IDLE_RATIO, VehicleModel, simulate
from simcore.types import (
    WLTP_PHASES,
    CalibrationReport,
    CycleConditions,
    CycleResult,
    FitQuality,
    VehicleSpec,
    WltpMeasurement,
)
from simcore.uncertainty import MAE_TO_SIGMA, CalibrationUncertainty
from simcore.vehicle import acceleration_ms2, motive_power_kw
from simcore.wheels import dynamic_rolling_radius_m

# Quality limits (the official tool's selector limits where it has one, notes §2.6).
# The bags themselves carry about 1 % measurement uncertainty: a calibration that misses one by more
# than 2 % is compensating for something the model does not have.
CO2_PHASE_ERROR_LIMIT_PCT = 2.0
ENGINE_SPEED_MAE_LIMIT_RPM = 100.0
COOLANT_RMS_LIMIT_K = 4.0
START_STOP_ACCURACY_LIMIT = 0.7
GEAR_CONSISTENCY_LIMIT = 0.8
CVT_MAE_LIMIT_RPM = 150.0
ALTERNATOR_MAE_LIMIT_A = 60.0
RESIMULATION_CO2_LIMIT_PCT = 3.0
# The highest brake mean effective pressure a production engine reaches at full load [bar]: about 13-14 bar
# naturally aspirated and 25-30 bar turbocharged (Heywood, Internal Combustion Engine Fundamentals, 2nd ed.,
# 2018, §1.8 and ch. 6). A full-load curve beyond it over the declared capacity means the capacity or the curve
# is wrong, and the fuel map, which works in mean effective pressures, is fitted on a wrong engine.
MAX_FULL_LOAD_BMEP_BAR = {False: 15.0, True: 32.0}  # by is_turbo
# Without measured currents the alternator's current is known to about half the default load.
UNMEASURED_CURRENT_SHARE = 0.5
# A test whose coolant starts this far below the thermostat has a cold start to fit the cold exponent on.
HOT_START_MARGIN_K = 10.0


def idle_load_power_kw(idle_rpm: float, capacity_cc: float, electrics: ElectricsModel) -> float:
    """What the engine drives while it idles with the battery balanced, as its idle consumption is declared [kW]:
    the auxiliaries and the alternator supplying the electric load."""
    speed = np.array([idle_rpm])
    return float((auxiliary_power_kw(speed, capacity_cc)
                  + alternator_power_kw(np.array([electrics.load_current_a]), electrics))[0])


def _engine_map_context(
    spec: VehicleSpec, idle_rpm: float, full_load: tuple[np.ndarray, np.ndarray], electrics: ElectricsModel
) -> EngineMapContext:
    """The engine as the fuel map sees it; a declared hot idle consumption is the fuel while idling."""
    engine = spec.engine
    speeds, powers = full_load
    return EngineMapContext(
        capacity_cc=engine.capacity_cc,
        stroke_mm=engine.stroke_mm,
        lower_heating_value_kj_kg=spec.fuel.lower_heating_value_kj_kg,
        co2_per_fuel_g_per_g=spec.fuel.co2_per_fuel_g_per_g,
        max_bmep_bar=float(np.max(brake_mean_effective_pressure_bar(powers, speeds, engine.capacity_cc))),
        max_piston_speed_ms=float(mean_piston_speed_ms(np.max(speeds), engine.stroke_mm)),
        ignition_type=engine.ignition_type,
        technologies=spec.technologies,
        idle_speed_rpm=idle_rpm,
        idle_fuel_g_s=engine.idle_fuel_g_s,
        idle_load_power_kw=idle_load_power_kw(idle_rpm, engine.capacity_cc, electrics),
    )


def _kinematics(spec: VehicleSpec, velocity, engine_speed, acceleration, idle_rpm, warnings: list[str]):
    """Dynamic radius, gear ratios and speed/velocity ratios."""
    drivetrain = spec.drivetrain
    radius = dynamic_rolling_radius_m(drivetrain.tyre_code)
    coupled = coupled_samples(velocity, engine_speed, idle_rpm, acceleration)
    if coupled.sum() < 30:
        raise ValueError("too few samples with the driveline coupled to identify the gears")
    measured_ratio = engine_speed[coupled] / velocity[coupled]
    if drivetrain.gear_ratios:
        svr = speed_velocity_ratios_rpm_per_kmh(drivetrain.gear_ratios, drivetrain.final_drive_ratio, radius)
        factor = identify_radius_factor(measured_ratio, svr)
        radius /= factor
        svr = speed_velocity_ratios_rpm_per_kmh(drivetrain.gear_ratios, drivetrain.final_drive_ratio, radius)
        return radius, tuple(drivetrain.gear_ratios), svr, coupled
    svr = identify_speed_velocity_ratios(measured_ratio)
    warnings.append(f"gear ratios not declared: {svr.size - 1} gears identified from engine speed / velocity")
    return radius, gear_ratios_from_svr(svr, drivetrain.final_drive_ratio, radius), svr, coupled


def _gears(spec: VehicleSpec, test: WltpMeasurement, velocity, engine_speed, acceleration, idle_rpm, warnings):
    """Radius, ratios and the gear of every second: the measured gears where they match the engine
    speed, identified from the speed ratio otherwise. Returns also the share of coupled samples they match."""
    radius, gear_ratios, svr, coupled = _kinematics(spec, velocity, engine_speed, acceleration, idle_rpm, warnings)
    automatic = spec.drivetrain.gearbox_type != "manual"
    standstill_gear = 1 if automatic else 0
    gears = None
    if test.gears is not None:
        given = np.clip(np.asarray(test.gears, dtype=int), 0, len(gear_ratios))
        consistency = gears_consistency(given, velocity, engine_speed, svr, coupled)
        if consistency >= GEAR_CONSISTENCY_LIMIT:
            gears = np.where(velocity > 0.0, given, standstill_gear) if automatic else given
        else:
            warnings.append(f"measured gears match the engine speed in only {consistency:.0%} of samples: re-identified")
    if gears is None:
        gears = identify_gears(velocity, engine_speed, svr, standstill_gear)
    return radius, gear_ratios, svr, gears, gears_consistency(gears, velocity, engine_speed, svr, coupled)


@dataclass(frozen=True)
class PreparedCalibration:
    """One test calibrated up to its fuel map: every submodel the map does not shape, what the engine drives
    second by second, and the map's candidate fits (``simcore.calibrate.co2.co2_fits``), whose shape family a
    family of tests settles together before the map's dependants are calibrated (``finish_calibration``)."""

    spec: VehicleSpec
    test: WltpMeasurement
    name: str
    warnings: tuple[str, ...]
    thermostat_c: float
    idle: IdleModel
    full_load: tuple[np.ndarray, np.ndarray]
    dynamic_radius_m: float
    gear_ratios: tuple[float, ...]
    speed_velocity_ratios: np.ndarray
    gears: np.ndarray
    kinematics_quality: FitQuality
    slip: SlipModel
    shifting_observation: ShiftingObservation | None
    cvt: CVTModel | None
    electrics: ElectricsModel
    engine_power_kw: np.ndarray
    running_speed_rpm: np.ndarray
    idling: np.ndarray
    engine_map: EngineMapContext
    co2_fits: dict[str, CO2Fit]
    # An automatic's shift model, calibrated on every test of the family at once (``prepare_family``).
    shifting: ShiftLimits | None = None
    shifting_scores: dict[str, float] = field(default_factory=dict)
    shift_offset_kmh: float | None = None

    @property
    def shape_evidence(self) -> float | None:
        """How much better the official map shape fits this test's bags (``simcore.calibrate.co2.shape_evidence``)."""
        return bags_only_shape_evidence(self.co2_fits)

    @property
    def load_signal_form(self) -> str | None:
        """The reading of the engine-load column that agrees with the bags and the engine and shaped a map
        (``simcore.calibrate.co2.LOAD_SIGNAL_FORMS``); None where none does."""
        fit = self.co2_fits.get(LOAD_SIGNAL_FIT)
        return None if fit is None else fit.load_signal_form


def calibrate_vehicle(
    spec: VehicleSpec, test: WltpMeasurement, name: str, shape_family: str | None = None
) -> tuple[VehicleModel, CalibrationReport]:
    """All submodels calibrated on one WLTP test, and the report of their fit quality; the fuel map's shape
    family ``shape_family``, or this test's own choice where None."""
    return finish_calibration(prepare_family(spec, {name: test})[name], shape_family)


def prepare_family(spec: VehicleSpec, tests: dict[str, WltpMeasurement]) -> dict[str, PreparedCalibration]:
    """Each WLTP test of a family calibrated up to its fuel map (``PreparedCalibration``), an automatic's shift
    model on all of them at once (``simcore.calibrate.shifting.calibrate_shifting``: one box, one controller)."""
    prepared = {name: _prepare_test(spec, test, name) for name, test in tests.items()}
    # Tests whose gears were identified differently (a gear missing from one) cannot share limits.
    by_gear_count: dict[int, list[str]] = {}
    for name, p in prepared.items():
        if p.shifting_observation is not None:
            by_gear_count.setdefault(p.shifting_observation.n_gears, []).append(name)
    for names in by_gear_count.values():
        shifting, scores, offset = calibrate_shifting([prepared[name].shifting_observation for name in names])
        for name in names:
            prepared[name] = replace(prepared[name], shifting=shifting, shifting_scores=scores, shift_offset_kmh=offset)
    return prepared


def _prepare_test(spec: VehicleSpec, test: WltpMeasurement, name: str) -> PreparedCalibration:
    """One test calibrated up to its fuel map, the shift model's observation made but not yet fitted."""
    warnings: list[str] = []
    times = np.asarray(test.times_s, dtype=float)
    velocity = np.asarray(test.velocity_kmh, dtype=float)
    engine_speed = np.asarray(test.engine_speed_rpm, dtype=float)
    coolant = np.asarray(test.coolant_temperature_c, dtype=float)
    acceleration = acceleration_ms2(times, velocity)
    engine_on = engine_speed > ENGINE_RUNNING_MIN_RPM
    thermostat = identify_thermostat_c(coolant)
    idle = identify_idle(velocity, engine_speed, coolant, thermostat, spec.engine.idle_speed_rpm)
    wheel_power = motive_power_kw(velocity, acceleration, test.road_load)
    gearbox_out = final_drive_power_in_kw(wheel_power, final_drive_efficiency(test.road_load.n_wheel_drive))
    full_load = full_load_curve(
        spec.engine.ignition_type,
        spec.engine.max_power_kw,
        spec.engine.speed_at_max_power_rpm,
        spec.engine.full_load_speeds_rpm,
        spec.engine.full_load_powers_kw,
    )
    cvt = None
    shifting_observation = None
    if spec.drivetrain.gearbox_type == "cvt":
        # No gears: the variator's input turns with the engine; its model is the calibrated regressor.
        radius, gear_ratios, svr = dynamic_rolling_radius_m(spec.drivetrain.tyre_code), (), np.zeros(2)
        gears = (velocity > 0.0).astype(int)
        cvt, cvt_mae = fit_cvt(
            velocity, acceleration, wheel_power, np.where(engine_on, engine_speed, 0.0), idle.hot_idle_rpm
        )
        gearbox_speed = np.where((velocity > 0.0) & engine_on, engine_speed, 0.0)
        kinematics_quality = FitQuality(
            "cvt_model", "engine speed MAE while driving [rpm]", cvt_mae, CVT_MAE_LIMIT_RPM, cvt_mae <= CVT_MAE_LIMIT_RPM
        )
        slip_kind = "none"
    else:
        radius, gear_ratios, svr, gears, consistency = _gears(spec, test, velocity, engine_speed, acceleration,
                                                              idle.hot_idle_rpm, warnings)
        gearbox_speed = gearbox_speed_in_rpm(velocity, gears, svr)
        kinematics_quality = FitQuality("gears", "share of samples matching the engine speed", consistency,
                                        GEAR_CONSISTENCY_LIMIT, consistency >= GEAR_CONSISTENCY_LIMIT)
        slip_kind = "torque_converter" if spec.drivetrain.has_torque_converter else "clutch"
    disengaged = (gears == 0) | (velocity <= 0.0)
    probe_temperature = gearbox_temperature_c(
        np.maximum(gearbox_power_in_kw(gearbox_out, gearbox_speed, np.full(times.size, 90.0)) - gearbox_out, 0.0),
        test.initial_temperature_c,
        test.initial_temperature_c,
    )
    gearbox_in = np.where(disengaged, 0.0, gearbox_power_in_kw(gearbox_out, gearbox_speed, probe_temperature))
    slip = identify_slip(
        slip_kind, velocity, acceleration, engine_speed, gearbox_speed, gearbox_in, gears, idle.idle_speed_rpm(coolant)
    )
    if spec.drivetrain.gearbox_type == "automatic":
        # The limits are fitted for the cycle the correlation predicts (``simcore.calibrate.shifting``).
        shifting_observation = observe_shifting(
            gears, velocity, wheel_power, gearbox_out, engine_speed, svr,
            MIN_DRIVING_SPEED_IDLE_RATIO * idle.hot_idle_rpm, full_load, nedc("automatic").velocity_kmh,
        )
    braking = (wheel_power < 0.0) & (velocity > 0.0)
    electrics, electric_warnings = calibrate_electrics(
        spec.electrics, test.alternator_current_a, test.battery_current_a, engine_on, braking
    )
    warnings += electric_warnings
    if test.alternator_current_a is not None:
        delivered = np.maximum(-np.asarray(test.alternator_current_a, dtype=float), 0.0)
    else:
        delivered = np.where(engine_on, electrics.running_current_a, 0.0)
    running_speed = np.where(engine_on, engine_speed, 0.0)
    engine_power = np.where(
        engine_on,
        coupling_power_in_kw(slip, gearbox_in, gearbox_speed, running_speed)
        + auxiliary_power_kw(running_speed, spec.engine.capacity_cc)
        + alternator_power_kw(delivered, electrics)
        + engine_inertia_power_kw(running_speed, times, spec.engine.capacity_cc),
        0.0,
    )
    ctx = _engine_map_context(spec, idle.hot_idle_rpm, full_load, electrics)
    initial_by_shape = {
        family: initial_co2_parameters(spec.engine.ignition_type, spec.engine.is_turbo, spec.engine.stroke_mm,
                                       thermostat, family)
        for family in SHAPE_FAMILIES
    }
    idling = disengaged & engine_on
    series = OperatingSeries(times, velocity, running_speed, engine_power, coolant, idling,
                             full_load_power_kw(running_speed, full_load))
    bags = np.array([test.bag_co2_g_km[p] for p in WLTP_PHASES])
    has_cold_start = bool(np.any(coolant[engine_on] < thermostat - HOT_START_MARGIN_K))
    fits = co2_fits(series, bags, WLTC_PHASE_BOUNDS_S, ctx, initial_by_shape, has_cold_start, test.engine_load_pct)
    return PreparedCalibration(
        spec=spec, test=test, name=name, warnings=tuple(warnings), thermostat_c=thermostat, idle=idle,
        full_load=full_load, dynamic_radius_m=radius, gear_ratios=gear_ratios, speed_velocity_ratios=svr, gears=gears,
        kinematics_quality=kinematics_quality, slip=slip, shifting_observation=shifting_observation, cvt=cvt,
        electrics=electrics, engine_power_kw=engine_power,
        running_speed_rpm=running_speed, idling=idling, engine_map=ctx, co2_fits=fits,
    )


def finish_calibration(
    prepared: PreparedCalibration, shape_family: str | None = None, use_load_signal: bool = True
) -> tuple[VehicleModel, CalibrationReport]:
    """The fuel map under ``shape_family`` (``simcore.calibrate.co2.fit_of_shape_family``; the load signal's where
    it agrees and ``use_load_signal``), the submodels it shapes, the re-simulation of the measured test and the
    report of every submodel's fit quality."""
    spec, test, name = prepared.spec, prepared.test, prepared.name
    warnings = list(prepared.warnings)
    times = np.asarray(test.times_s, dtype=float)
    velocity = np.asarray(test.velocity_kmh, dtype=float)
    engine_speed = np.asarray(test.engine_speed_rpm, dtype=float)
    coolant = np.asarray(test.coolant_temperature_c, dtype=float)
    engine_on = engine_speed > ENGINE_RUNNING_MIN_RPM
    thermostat, idle, full_load, ctx = prepared.thermostat_c, prepared.idle, prepared.full_load, prepared.engine_map
    radius, gear_ratios, svr, gears = (prepared.dynamic_radius_m, prepared.gear_ratios,
                                       prepared.speed_velocity_ratios, prepared.gears)
    slip, shifting, electrics, cvt = prepared.slip, prepared.shifting, prepared.electrics, prepared.cvt
    engine_power, running_speed = prepared.engine_power_kw, prepared.running_speed_rpm
    co2_fit = fit_of_shape_family(prepared.co2_fits, shape_family, use_load_signal)
    load_signal_note = ""
    if co2_fit.load_signal_readings and not co2_fit.load_signal_used and prepared.load_signal_form is None:
        load_signal_note = left_out_load_signal_note(co2_fit.load_signal_readings)
        warnings.append(f"{name}: {load_signal_note}")
    fuel = fuel_rate_g_s(engine_power, running_speed, coolant, co2_fit.parameters, ctx, prepared.idling)
    thermal = calibrate_thermal(
        fuel * spec.fuel.lower_heating_value_kj_kg / 1000.0, engine_power, co2_fit.parameters.a,
        coolant, test.initial_temperature_c, thermostat,
    )
    start_stop, start_stop_accuracy = calibrate_start_stop(
        spec.technologies.has_start_stop, spec.technologies.start_stop_activation_time_s,
        times, velocity, engine_on, coolant,
    )
    model = VehicleModel(
        spec=spec,
        dynamic_radius_m=radius,
        gear_ratios=gear_ratios,
        speed_velocity_ratios=svr,
        idle=idle,
        slip=slip,
        shifting=shifting,
        thermal=thermal,
        electrics=electrics,
        start_stop=start_stop,
        co2=co2_fit.parameters,
        engine_map=ctx,
        full_load_speeds_rpm=full_load[0],
        full_load_powers_kw=full_load[1],
        cvt=cvt,
    )
    # Re-simulate the measured test with the complete model: the end-to-end check of the calibration.
    measured_test = CycleConditions(
        name=name, road_load=test.road_load, times_s=times, velocity_kmh=velocity,
        phase_names=WLTP_PHASES, phase_bounds_s=WLTC_PHASE_BOUNDS_S,
        initial_temperature_c=test.initial_temperature_c, initial_state_of_charge_pct=WLTP_INITIAL_SOC_PCT,
        gears=gears if spec.drivetrain.gearbox_type == "manual" else None,
    )
    resimulated = simulate(model, measured_test)
    speed_mae = _engine_speed_mae_rpm(resimulated, velocity, engine_speed, engine_on)
    # The engine-speed model (ratios, radius, slip, idle) is judged on the gears identified from the test,
    # as the official tool's engine_speed_model is; an automatic's shift model is judged by what its
    # predicted gears do to the CO2 (the re-simulation check above) and its engine speed is reported.
    shifting_speed_mae = None
    if shifting is not None:
        shifting_speed_mae = speed_mae
        on_identified_gears = simulate(model, replace(measured_test, gears=gears))
        speed_mae = _engine_speed_mae_rpm(on_identified_gears, velocity, engine_speed, engine_on)
    coolant_rms = float(np.sqrt(np.mean((resimulated.series["coolant_temperature_c"] - coolant) ** 2)))
    if test.alternator_current_a is not None:
        alternator_mae = float(np.mean(np.abs(resimulated.series["alternator_current_a"] - test.alternator_current_a)))
        quality_electrics = [FitQuality("alternator_model", "alternator current MAE of the re-simulated test [A]",
                                        alternator_mae, ALTERNATOR_MAE_LIMIT_A, alternator_mae <= ALTERNATOR_MAE_LIMIT_A)]
    else:
        quality_electrics = []
    model = replace(model, uncertainty=CalibrationUncertainty(
        co2_fitted=co2_fit.fitted,
        co2_covariance=co2_fit.covariance,
        engine_speed_rpm=MAE_TO_SIGMA * speed_mae,
        coolant_temperature_k=coolant_rms,
        alternator_current_a=(
            MAE_TO_SIGMA * alternator_mae if test.alternator_current_a is not None
            else UNMEASURED_CURRENT_SHARE * electrics.load_current_a
        ),
    ))
    resimulation_error = (resimulated.co2_g_km / measured_combined_g_km(test) - 1.0) * 100.0
    co2_phase_error_pct = max(abs(e) for e in co2_fit.phase_errors_pct)
    max_bmep_limit = MAX_FULL_LOAD_BMEP_BAR[spec.engine.is_turbo]
    quality = [
        FitQuality("engine_capacity", "full-load bmep over the declared capacity [bar]", ctx.max_bmep_bar,
                   max_bmep_limit, ctx.max_bmep_bar <= max_bmep_limit,
                   f"the full-load curve over {spec.engine.capacity_cc:.0f} cm³ needs {ctx.max_bmep_bar:.1f} bar, beyond "
                   f"what a {'turbocharged' if spec.engine.is_turbo else 'naturally aspirated'} engine reaches"
                   if ctx.max_bmep_bar > max_bmep_limit else ""),
        prepared.kinematics_quality,
        FitQuality("co2_params", "max |phase error| [%]", co2_phase_error_pct, CO2_PHASE_ERROR_LIMIT_PCT,
                   co2_phase_error_pct <= CO2_PHASE_ERROR_LIMIT_PCT and not co2_fit.at_bounds,
                   f"parameters at their fitting bounds: {', '.join(co2_fit.at_bounds)}" if co2_fit.at_bounds else ""),
        FitQuality("engine_speed_model", "MAE on the measured trace, identified gears [rpm]", speed_mae,
                   ENGINE_SPEED_MAE_LIMIT_RPM, speed_mae <= ENGINE_SPEED_MAE_LIMIT_RPM),
        FitQuality("engine_coolant_temperature_model", "RMS error of the re-simulated test [K]", coolant_rms, COOLANT_RMS_LIMIT_K,
                   coolant_rms <= COOLANT_RMS_LIMIT_K),
        *quality_electrics,
        FitQuality("start_stop_model", "accuracy at standstill", start_stop_accuracy, START_STOP_ACCURACY_LIMIT,
                   start_stop_accuracy >= START_STOP_ACCURACY_LIMIT),
        FitQuality("resimulation", "CO2 of the re-simulated measured test vs bags [%]", resimulation_error,
                   RESIMULATION_CO2_LIMIT_PCT, abs(resimulation_error) <= RESIMULATION_CO2_LIMIT_PCT),
    ]
    parameters = {
        **{f"co2_{k}": float(getattr(co2_fit.parameters, k)) for k in ("a", "b", "c", "a2", "l", "l1", "l2", "t", "trg_c")},
        "co2_load_signal_used": float(co2_fit.load_signal_used),
        **({} if co2_fit.load_signal_r2 is None else {"co2_load_signal_r2": co2_fit.load_signal_r2}),
        **{f"co2_load_signal_r2_{r.form}": r.explained_share for r in co2_fit.load_signal_readings},
        **{f"co2_load_signal_idle_ratio_{r.form}": r.idle_ratio for r in co2_fit.load_signal_readings
           if r.idle_ratio is not None},
        **{f"co2_load_signal_lag_s_{r.form}": float(r.lag_s) for r in co2_fit.load_signal_readings},
        **({"co2_load_signal_zero_pct": co2_fit.load_signal_readings[0].zero_pct} if co2_fit.load_signal_readings else {}),
        "co2_idle_continuity_used": float(co2_fit.idle_continuity_used),
        "co2_official_shape": float(co2_fit.shape_family == "official"),
        **({} if co2_fit.shape_evidence is None else {"co2_shape_evidence": co2_fit.shape_evidence}),
        **{f"co2_{k}_identification": v for k, v in co2_fit.identification.items()},
        "dynamic_radius_m": radius,
        "idle_speed_rpm": idle.hot_idle_rpm,
        "cold_idle_limit_c": idle.cold_limit_c,
        "cold_idle_raise_rpm_per_k": idle.cold_raise_rpm_per_k,
        "thermostat_c": thermostat,
        "thermal_k_heat_k_per_kj": thermal.k_heat_k_per_kj,
        "thermal_k_loss_per_s": thermal.k_loss_per_s,
        "thermal_brake_power_weight": thermal.brake_power_weight,
        "electric_load_a": electrics.load_current_a,
        "alternator_running_current_a": electrics.running_current_a,
        "recuperation_current_a": electrics.recuperation_current_a,
        "start_stop_delay_s": start_stop.stop_delay_s,
        "start_stop_min_coolant_c": start_stop.min_coolant_c,
        **{f"gear_ratio_{i + 1}": r for i, r in enumerate(gear_ratios)},
        **{f"shifting_mae_{k}_rpm": v for k, v in prepared.shifting_scores.items()},
        **({} if prepared.shift_offset_kmh is None else {"shifting_limit_offset_kmh": prepared.shift_offset_kmh}),
        **({} if shifting is None else {"shifting_min_time_in_gear_s": float(shifting.min_time_in_gear_s)}),
        **({} if slip.kind != "torque_converter" else {
            "torque_converter_slip_rpm": slip.c0_rpm,
            "torque_converter_slip_rpm_per_kw": slip.c_power_rpm_per_kw,
            "torque_converter_slip_rpm_per_ms2": slip.c_accel_rpm_per_ms2,
            "torque_converter_locked_from_gear": float(slip.locked_from_gear),
        }),
        **({} if shifting_speed_mae is None else {"engine_speed_mae_predicted_gears_rpm": shifting_speed_mae}),
    }
    report = CalibrationReport(
        cycle=name,
        parameters=parameters,
        quality=tuple(quality),
        series={
            "times_s": times,
            "engine_speed_measured_rpm": engine_speed,
            "engine_speed_simulated_rpm": resimulated.series["engine_speed_rpm"],
            "coolant_measured_c": coolant,
            "coolant_simulated_c": resimulated.series["coolant_temperature_c"],
            "co2_identified_g_s": co2_fit.identified_co2_g_s,
            "co2_simulated_g_s": resimulated.series["co2_g_s"],
        },
        warnings=tuple(warnings),
        load_signal_used=co2_fit.load_signal_used,
        load_signal_note=load_signal_note,
    )
    return model, report


def measured_combined_g_km(test: WltpMeasurement) -> float:
    """Distance-weighted combination of a test's bag values on its own (driven) trace [g/km]."""
    distances = phase_distances_km(test.times_s, test.velocity_kmh, WLTC_PHASE_BOUNDS_S)
    bags = np.array([test.bag_co2_g_km[p] for p in WLTP_PHASES])
    return float(np.sum(bags * distances) / np.sum(distances))


def _engine_speed_mae_rpm(
    simulated: CycleResult, velocity_kmh: np.ndarray, engine_speed_rpm: np.ndarray, engine_on: np.ndarray
) -> float:
    """Mean absolute engine-speed error while driving with the engine running, on the measured trace."""
    simulated_speed = simulated.series["engine_speed_rpm"]
    moving = (velocity_kmh > 0.0) & engine_on & (simulated_speed > 0.0)
    return float(np.mean(np.abs(simulated_speed[moving] - engine_speed_rpm[moving])))
