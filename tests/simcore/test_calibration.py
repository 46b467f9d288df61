"""Calibration recovers a known vehicle.

A hand-built vehicle (the ``diesel_model`` fixture, with CO2 parameters of our own model structure
but values away from the initial guesses) is driven forward on the WLTC; its simulated engine speed,
coolant temperature, currents, gears and bag values are fed back as the "measured" WLTP test. The
calibration must find the vehicle again: its NEDC CO2 within 0.5 % and its parameters within the
tolerances below. Noise and missing optional series must degrade gracefully, with a warning.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from simcore import cycles
from simcore.calibrate.co2 import (
    MIN_FUEL_CUT_SAMPLES,
    load_signal_lag_s,
    load_signal_zero_pct,
    shifted_earlier,
)
from simcore.calibrate.engine_speed import identify_slip
from simcore.calibrate.vehicle import calibrate_vehicle
from simcore.clutch_tc import SlipModel, slip_speed_rpm
from simcore.co2 import initial_co2_parameters
from simcore.correlate import correlate, failure_message, nedc_conditions, theoretical_wltc_conditions
from simcore.gearshift.cvt import CVTModel
from simcore.simulate import VehicleModel, simulate
from simcore.types import WLTP_PHASES, CorrelationCase, CycleConditions, FitQuality, RoadLoad, WltpMeasurement

NEDC_TOLERANCE_PCT = 0.5


@pytest.fixture(scope="module")
def road_loads(wltc_conditions, nedc_conditions):
    """(WLTP, NEDC) road loads of the conftest vehicle."""
    return wltc_conditions.road_load, nedc_conditions.road_load


@pytest.fixture(scope="module")
def known_vehicle(diesel_model):
    """Factory: the conftest diesel with CO2 parameters of our structure, away from the initial guesses."""

    def build(gearbox_type: str = "manual") -> VehicleModel:
        return _known_vehicle(diesel_model, gearbox_type)

    return build


def _known_vehicle(base: VehicleModel, gearbox_type: str) -> VehicleModel:
    engine = base.spec.engine
    initial = initial_co2_parameters(engine.ignition_type, engine.is_turbo, engine.stroke_mm, base.co2.trg_c)
    model = replace(base, co2=replace(initial, a=0.42, l=-1.1, t=3.2))
    if gearbox_type == "automatic":
        drivetrain = replace(model.spec.drivetrain, gearbox_type="automatic", has_torque_converter=True)
        model = replace(
            model,
            spec=replace(model.spec, drivetrain=drivetrain),
            slip=SlipModel("torque_converter", c0_rpm=40.0, c_power_rpm_per_kw=6.0, c_accel_rpm_per_ms2=80.0),
        )
    return model


def _wltc_conditions(road_load: RoadLoad) -> CycleConditions:
    cycle = cycles.wltc("3b")
    return CycleConditions(
        name="wltp", road_load=road_load, times_s=cycle.times_s, velocity_kmh=cycle.velocity_kmh,
        phase_names=cycle.phase_names, phase_bounds_s=cycle.phase_bounds_s,
        initial_temperature_c=23.0, initial_state_of_charge_pct=90.0,
    )


def measured_wltp(
    model: VehicleModel,
    road_load: RoadLoad,
    rng: np.random.Generator | None = None,
    with_currents: bool = True,
    gears: np.ndarray | None = None,
) -> WltpMeasurement:
    """The model's WLTC 3b run, as a measurement (optionally with sensor-like noise, or driven in the
    given gears instead of the model's own shifting)."""
    cycle = cycles.wltc("3b")
    result = simulate(model, replace(_wltc_conditions(road_load), gears=gears))
    series = result.series
    speed = series["engine_speed_rpm"].copy()
    coolant = series["coolant_temperature_c"].copy()
    if rng is not None:
        running = speed > 0.0
        speed[running] += rng.normal(0.0, 10.0, running.sum())
        coolant += rng.normal(0.0, 0.3, coolant.size)
    return WltpMeasurement(
        road_load=road_load,
        times_s=np.asarray(cycle.times_s, dtype=float),
        velocity_kmh=np.asarray(cycle.velocity_kmh, dtype=float),
        engine_speed_rpm=speed,
        coolant_temperature_c=coolant,
        bag_co2_g_km=dict(result.phases_g_km),
        initial_temperature_c=23.0,
        gears=series["gear"],
        alternator_current_a=series["alternator_current_a"] if with_currents else None,
        battery_current_a=series["battery_current_a"] if with_currents else None,
    )


def nedc_g_km(model: VehicleModel, road_load: RoadLoad) -> float:
    conditions, cycle = nedc_conditions(model, road_load, "nedc_h", None)
    return simulate(model, conditions, cycle.clutch_disengaged).co2_g_km


@pytest.mark.parametrize("gearbox_type", ["manual", "automatic"])
def test_calibration_recovers_the_nedc_co2_of_a_known_vehicle(gearbox_type, known_vehicle, road_loads):
    wltp, nedc = road_loads
    known = known_vehicle(gearbox_type)
    recovered, report = calibrate_vehicle(known.spec, measured_wltp(known, wltp), "wltp_h")
    error_pct = (nedc_g_km(recovered, nedc) / nedc_g_km(known, nedc) - 1.0) * 100.0
    assert abs(error_pct) <= NEDC_TOLERANCE_PCT
    assert recovered.co2.a == pytest.approx(known.co2.a, rel=0.03)
    assert recovered.co2.l == pytest.approx(known.co2.l, rel=0.10)
    assert recovered.co2.t == pytest.approx(known.co2.t, abs=0.5)
    assert recovered.idle.hot_idle_rpm == pytest.approx(known.idle.hot_idle_rpm, abs=5.0)
    assert recovered.dynamic_radius_m == pytest.approx(known.dynamic_radius_m, rel=0.005)
    assert recovered.thermal.thermostat_c == pytest.approx(known.thermal.thermostat_c, abs=1.0)
    assert recovered.electrics.load_current_a == pytest.approx(known.electrics.load_current_a, abs=0.5)
    assert recovered.start_stop.enabled and recovered.start_stop.stop_delay_s == known.start_stop.stop_delay_s
    co2_quality = next(q for q in report.quality if q.submodel == "co2_params")
    assert co2_quality.passed


@pytest.mark.parametrize("brake_power_weight", [1.0, 1.6])
def test_the_coolant_heat_share_of_a_known_vehicle_is_recovered_and_carried_to_the_nedc(
    brake_power_weight, known_vehicle, road_loads
):
    """An engine whose coolant gets more of the fuel power at light load (r > 1: the friction heat reaches
    it, much of the gas heat leaves with the exhaust) warms faster on the light NEDC than a single-share
    balance fitted on the same WLTP says; the calibration must find r from the WLTP warm-up, and so the
    NEDC warm-up and CO2."""
    wltp, nedc = road_loads
    base = known_vehicle()
    known = replace(base, thermal=replace(base.thermal, brake_power_weight=brake_power_weight))
    recovered, report = calibrate_vehicle(known.spec, measured_wltp(known, wltp), "wltp_h")
    assert recovered.thermal.brake_power_weight == pytest.approx(brake_power_weight, abs=0.1)
    assert report.parameters["thermal_brake_power_weight"] == recovered.thermal.brake_power_weight

    def nedc_run(model):
        conditions, cycle = nedc_conditions(model, nedc, "nedc_h", None)
        return simulate(model, conditions, cycle.clutch_disengaged)

    truth, predicted = nedc_run(known), nedc_run(recovered)
    coolant_error = predicted.series["coolant_temperature_c"] - truth.series["coolant_temperature_c"]
    assert np.max(np.abs(coolant_error)) <= 1.0
    tolerance = NEDC_TOLERANCE_PCT / 100.0
    assert predicted.phases_g_km["udc"] == pytest.approx(truth.phases_g_km["udc"], rel=tolerance)
    assert predicted.co2_g_km == pytest.approx(truth.co2_g_km, rel=tolerance)


def test_the_converter_slip_of_a_known_automatic_is_recovered(known_vehicle, road_loads):
    """Strong launch slip: at low speed the engine sits on its idle floor, which the fit must leave out."""
    wltp, _ = road_loads
    known = replace(known_vehicle("automatic"), slip=SlipModel("torque_converter", 20.0, 3.0, 250.0))
    recovered, _ = calibrate_vehicle(known.spec, measured_wltp(known, wltp), "wltp_h")
    assert recovered.slip.c0_rpm == pytest.approx(20.0, rel=0.02)
    assert recovered.slip.c_power_rpm_per_kw == pytest.approx(3.0, rel=0.02)
    assert recovered.slip.c_accel_rpm_per_ms2 == pytest.approx(250.0, rel=0.02)


def test_an_automatic_is_judged_on_its_engine_speed_model_apart_from_its_shift_model(known_vehicle, road_loads):
    """A gearbox that shifts in a way no velocity/power limits reproduce (every other minute it holds one
    gear lower) makes the predicted gears miss; the engine-speed model (ratios, radius, slip, idle) is
    still right and is judged on the identified gears, while the predicted gears' error is reported."""
    wltp, _ = road_loads
    known = known_vehicle("automatic")
    regular = simulate(known, _wltc_conditions(wltp)).series["gear"]
    odd_minute = (np.arange(regular.size) // 60) % 2 == 1
    erratic = np.where(odd_minute & (regular > 1), regular - 1, regular)
    _, report = calibrate_vehicle(known.spec, measured_wltp(known, wltp, gears=erratic), "wltp_h")
    engine_speed = next(q for q in report.quality if q.submodel == "engine_speed_model")
    assert engine_speed.passed and engine_speed.value < 50.0
    assert report.parameters["engine_speed_mae_predicted_gears_rpm"] > 2.0 * engine_speed.value


def test_launch_slip_is_data_not_outliers():
    """Most slipping seconds barely slip (a converter not locked in third, cruising below the lock-up speed at
    2 %); the launches slip by hundreds of rpm. They are what the slip model is for, not outliers to filter
    away."""
    cruise, launch = 300, 100
    acceleration = np.concatenate([np.zeros(cruise), np.linspace(0.5, 1.5, launch)])
    velocity = np.concatenate([np.full(cruise, 35.0), np.linspace(5.0, 20.0, launch)])
    gears = np.concatenate([np.full(cruise, 3), np.ones(launch, dtype=int)])
    gearbox_speed = velocity * np.where(gears == 1, 100.0, 40.0)
    power = np.where(gears == 1, 20.0, 5.0)
    engine_speed = gearbox_speed + 28.0 + 300.0 * acceleration
    slip = identify_slip(
        "torque_converter", velocity, acceleration, engine_speed, gearbox_speed, power, gears, np.full(velocity.size, 700.0)
    )
    assert slip.locked_from_gear == 0
    assert slip.c0_rpm == pytest.approx(28.0, abs=0.01)
    assert slip.c_power_rpm_per_kw == pytest.approx(0.0, abs=1e-3)
    assert slip.c_accel_rpm_per_ms2 == pytest.approx(300.0, rel=1e-3)


def test_a_converter_locked_from_third_gear_slips_in_first_and_second_only():
    """Many boxes lock the converter from second or third gear at any speed: there the engine turns with the
    gearbox (speed noise only), below it slips. The slip is fitted on the gears that slip, and the model
    keeps the others locked below the lock-up velocity too."""
    rng = np.random.default_rng(3)
    per_gear = 120
    gears = np.repeat([1, 2, 3, 4], per_gear)
    velocity = np.tile(np.linspace(8.0, 40.0, per_gear), 4)
    acceleration = np.tile(np.r_[np.zeros(per_gear // 2), np.full(per_gear // 2, 0.8)], 4)
    svr = np.array([0.0, 120.0, 75.0, 50.0, 38.0])
    gearbox_speed = velocity * svr[gears]
    power = np.full(velocity.size, 8.0)
    true_slip = np.where(gears < 3, 30.0 + 250.0 * acceleration, 0.0)
    engine_speed = gearbox_speed + true_slip + rng.normal(0.0, 10.0, velocity.size)
    slip = identify_slip(
        "torque_converter", velocity, acceleration, engine_speed, gearbox_speed, power, gears, np.full(velocity.size, 600.0)
    )
    assert slip.locked_from_gear == 3
    assert slip.c0_rpm + 8.0 * slip.c_power_rpm_per_kw == pytest.approx(30.0, abs=5.0)
    assert slip.c_accel_rpm_per_ms2 == pytest.approx(250.0, rel=0.05)
    predicted = slip_speed_rpm(slip, velocity, acceleration, power, gears)
    assert np.all(predicted[gears >= 3] == 0.0) and np.all(predicted[gears < 3] > 20.0)


def test_noise_and_missing_currents_degrade_gracefully_with_a_warning(known_vehicle, road_loads):
    wltp, nedc = road_loads
    known = known_vehicle()
    measurement = measured_wltp(known, wltp, rng=np.random.default_rng(7), with_currents=False)
    recovered, report = calibrate_vehicle(known.spec, measurement, "wltp_h")
    assert any("currents missing" in w for w in report.warnings)
    error_pct = (nedc_g_km(recovered, nedc) / nedc_g_km(known, nedc) - 1.0) * 100.0
    assert abs(error_pct) <= 3.0


def test_bag_measurement_noise_is_not_amplified_into_the_nedc(known_vehicle, road_loads):
    """Bags measured within ±0.5 % (uniform, as a CO2 analyser's spread): the NEDC stays within 0.5 %.

    A calibration that reproduces the noisy bags exactly moves its parameters to fit the noise and
    extrapolates it to the NEDC at two to three times its size.
    """
    wltp, nedc = road_loads
    known = known_vehicle()
    truth = nedc_g_km(known, nedc)
    clean = measured_wltp(known, wltp)
    rng = np.random.default_rng(5)
    errors = []
    for _ in range(6):
        noise = rng.uniform(-0.005, 0.005, len(WLTP_PHASES))
        bags = {phase: clean.bag_co2_g_km[phase] * (1.0 + e) for phase, e in zip(WLTP_PHASES, noise, strict=True)}
        recovered, _ = calibrate_vehicle(known.spec, replace(clean, bag_co2_g_km=bags), "wltp_h")
        errors.append((nedc_g_km(recovered, nedc) / truth - 1.0) * 100.0)
    assert max(abs(e) for e in errors) <= NEDC_TOLERANCE_PCT, errors


def test_the_self_check_drives_the_class_and_downscaling_of_the_vehicle(known_vehicle, road_loads):
    """3b by default, 3a for a declared maximum speed below 120 km/h, the class-2 cycle downscaled for a weak
    engine (35 kW over 1375 kg: PMR 25.5 W/kg; r_max = 0.955 at 1574 s, f_dsc = 0.054)."""
    wltp, _ = road_loads
    known = known_vehicle()
    measured = measured_wltp(known, wltp)
    default, _ = theoretical_wltc_conditions(known, measured, "wltp_h")
    np.testing.assert_array_equal(default.velocity_kmh, cycles.wltc("3b").velocity_kmh)
    slow, _ = theoretical_wltc_conditions(known, replace(measured, maximum_velocity_kmh=115.0), "wltp_h")
    np.testing.assert_array_equal(slow.velocity_kmh, cycles.wltc("3a").velocity_kmh)
    weak_engine = replace(known.spec.engine, max_power_kw=35.0)
    weak = replace(known, spec=replace(known.spec, engine=weak_engine))
    scaled, _ = theoretical_wltc_conditions(weak, measured, "wltp_h")
    assert cycles.downscaling_factor("2", 35.0, wltp.test_mass_kg, wltp.f0_n, wltp.f1_n_per_kmh, wltp.f2_n_per_kmh2) == 0.054
    np.testing.assert_array_equal(scaled.velocity_kmh, cycles.downscaled(cycles.wltc("2"), "2", 0.054).velocity_kmh)
    assert scaled.velocity_kmh.max() < cycles.wltc("2").velocity_kmh.max()


def test_correlate_predicts_nedc_h_and_l_with_their_own_models_and_reports_the_deviation(known_vehicle, road_loads):
    wltp, nedc = road_loads
    known_h = known_vehicle()
    # Vehicle L: the same car, 150 kg lighter and with lower road loads.
    wltp_l = measured_wltp(known_h, replace(wltp, test_mass_kg=wltp.test_mass_kg - 150.0, f0_n=0.8 * wltp.f0_n))
    nedc_l = replace(nedc, test_mass_kg=nedc.test_mass_kg - 110.0, f0_n=0.8 * nedc.f0_n)
    declared_h = 1.02 * nedc_g_km(known_h, nedc)
    case = CorrelationCase(
        vehicle=known_h.spec,
        wltp_h=measured_wltp(known_h, wltp),
        nedc_h=nedc,
        wltp_l=wltp_l,
        nedc_l=nedc_l,
        nedc_h_declared_g_km=declared_h,
    )
    result = correlate(case)
    assert result.nedc_h.co2_g_km > result.nedc_l.co2_g_km
    assert result.deviation_pct["nedc_h"] == pytest.approx(
        (result.nedc_h.co2_g_km / declared_h - 1.0) * 100.0
    )
    assert result.deviation_pct["nedc_h"] == pytest.approx(-100.0 * 0.02 / 1.02, abs=NEDC_TOLERANCE_PCT)
    assert result.deviation_pct["nedc_l"] is None
    assert set(result.nedc_h.phases_g_km) == {"udc", "eudc"}
    assert set(result.wltp_h.phases_g_km) == set(WLTP_PHASES)
    assert set(result.calibrations) == {"wltp_h", "wltp_l"}


def test_ki_factors_apply_to_the_predicted_nedc(known_vehicle, road_loads):
    wltp, nedc = road_loads
    known = known_vehicle()
    base = CorrelationCase(vehicle=known.spec, wltp_h=measured_wltp(known, wltp), nedc_h=nedc)
    plain = correlate(base).nedc_h
    corrected = correlate(replace(base, ki_multiplicative=1.05, ki_additive_g_km=0.0)).nedc_h
    assert corrected.co2_g_km == pytest.approx(plain.co2_g_km * 1.05)
    assert corrected.phases_g_km["udc"] == pytest.approx(plain.phases_g_km["udc"] * 1.05)


def test_correlation_is_deterministic_bit_for_bit(known_vehicle, road_loads):
    wltp, nedc = road_loads
    known = known_vehicle("automatic")
    case = CorrelationCase(vehicle=known.spec, wltp_h=measured_wltp(known, wltp), nedc_h=nedc)
    first, second = correlate(case), correlate(case)
    assert first.nedc_h.co2_g_km == second.nedc_h.co2_g_km
    assert np.array_equal(first.nedc_h.series["co2_g_s"], second.nedc_h.series["co2_g_s"])
    assert first.model_version == second.model_version


class _VariatorLaw:
    """A known CVT control law: engine speed [rpm] rising with velocity and load (features v, a, P⁺)."""

    def predict(self, features: np.ndarray) -> np.ndarray:
        velocity, _, power = features.T
        return np.clip(1150.0 + 9.0 * velocity + 45.0 * power, 1150.0, 4200.0)


def test_calibration_recovers_a_cvt_vehicle(diesel_model, road_loads):
    wltp, nedc = road_loads
    drivetrain = replace(diesel_model.spec.drivetrain, gearbox_type="cvt", gear_ratios=())
    known = replace(
        _known_vehicle(diesel_model, "manual"),
        spec=replace(diesel_model.spec, drivetrain=drivetrain),
        gear_ratios=(),
        shifting=None,
        slip=SlipModel("none"),
        cvt=CVTModel(_VariatorLaw(), min_speed_rpm=1150.0),
    )
    recovered, report = calibrate_vehicle(known.spec, replace(measured_wltp(known, wltp), gears=None), "wltp_h")
    assert recovered.cvt is not None and recovered.shifting is None
    cvt_quality = next(q for q in report.quality if q.submodel == "cvt_model")
    assert cvt_quality.passed and cvt_quality.value < 60.0
    error_pct = (nedc_g_km(recovered, nedc) / nedc_g_km(known, nedc) - 1.0) * 100.0
    assert abs(error_pct) <= 1.0


def test_a_failed_check_names_its_reason_before_its_metric():
    over_limit = FitQuality("engine_speed_model", "MAE [rpm]", 180.0, 150.0, False)
    at_bounds = FitQuality("co2_params", "max |phase error| [%]", 0.89, 2.0, False, "parameters at their fitting bounds: t")
    assert failure_message("wltp_h", over_limit) == (
        "wltp_h: engine_speed_model failed its quality limit (MAE [rpm] = 180, limit 150)"
    )
    assert failure_message("wltp_h", at_bounds) == (
        "wltp_h: co2_params failed its quality check: parameters at their fitting bounds: t "
        "(max |phase error| [%] = 0.89, limit 2)"
    )


def test_bags_no_engine_can_produce_fail_the_co2_check(known_vehicle, road_loads):
    """The low and extra-high bags swapped: no fuel map makes the city cheapest per km and the motorway dearest
    by that much, so the fit must miss the bags and say so."""
    wltp, _ = road_loads
    measured = measured_wltp(known_vehicle(), wltp)
    bags = measured.bag_co2_g_km
    swapped = replace(measured, bag_co2_g_km={**bags, "low": bags["extra_high"], "extra_high": bags["low"]})
    _, report = calibrate_vehicle(known_vehicle().spec, swapped, "wltp_h")
    co2_quality = next(q for q in report.quality if q.submodel == "co2_params")
    assert not co2_quality.passed and co2_quality.value > 2.0


def test_a_late_load_column_is_found_late_by_its_lag_and_moved_back():
    """A fuel flow two seconds late against its reference is found 2 s late, and moved back onto it."""
    rng = np.random.default_rng(3)
    reference = np.convolve(rng.gamma(2.0, 1.0, 600), np.ones(4) / 4, mode="same")
    late = np.concatenate((reference[:2], reference[:-2]))
    assert load_signal_lag_s(late, reference) == 2
    assert load_signal_lag_s(reference, reference) == 0
    np.testing.assert_array_equal(shifted_earlier(late, 2)[:-2], reference[:-2])
    assert load_signal_lag_s(shifted_earlier(reference, 3), reference) == -3
    assert load_signal_lag_s(np.zeros_like(reference), reference) == 0  # a flat column: no lag, no warning


def test_a_columns_zero_is_its_reading_where_the_engine_cuts_its_fuel():
    """The median over the fuel cut-off seconds: a clean column's 0, an affine one's offset, whatever a few seconds at
    a cut-off's edges read; too few such seconds tell nothing, and the column is read as it is."""
    rng = np.random.default_rng(5)
    fuel = rng.gamma(2.0, 5.0, 900)
    fuel_cut = np.zeros(fuel.size, dtype=bool)
    fuel_cut[100:160] = fuel_cut[400:430] = True
    fuel[fuel_cut] = 0.0
    edges = fuel.copy()
    edges[[100, 101, 159, 400, 429]] = 30.0  # the engine still fired there, the prior map did not
    assert load_signal_zero_pct(fuel, fuel_cut) == 0.0
    assert load_signal_zero_pct(edges, fuel_cut) == 0.0
    assert load_signal_zero_pct(0.5 * fuel + 7.5, fuel_cut) == pytest.approx(7.5)
    few = np.zeros(fuel.size, dtype=bool)
    few[:MIN_FUEL_CUT_SAMPLES - 1] = True
    assert load_signal_zero_pct(fuel + 7.5, few) == 0.0
