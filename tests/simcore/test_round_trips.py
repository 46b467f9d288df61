"""Round trips: a known vehicle driven forward through simcore on the WLTC, its WLTP series and bags fed back
to the calibration, its NEDC predicted and compared with the NEDC the same vehicle drives forward.

Three fuel-map shapes (``SHAPES``), each with a manual, an automatic and a CVT box:

* the official tool's diesel map: indicated efficiency rising with piston speed (b > 0), little friction
  rise (the shape of its JRC demo vehicles);
* the official tool's petrol (turbo) map: a flatter efficiency, more load curvature;
* an indicated-efficiency map: efficiency flat in speed, friction rising with it (the classic friction
  correlation);
* simcore's prior (a blend of the two families, ``simcore.co2.initial_co2_parameters``).

The WLTP test carries the engine load (the fuel flow scaled to 100 %, as the official tool's demo files do),
so that the shape is identified, except for the prior's own shape, which is recovered from the bags alone.
The NEDC must come back within 1 %, its urban part within 1.5 %; so must an 8-speed automatic (a fixed and a
load-dependent shift map), a 4WD car tested 4WD on the WLTP and 2WD on the NEDC, and every vehicle again
through the dev cases' sensor noise and a 0.5 % error on each bag.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import simcore.calibrate.co2 as co2_calibration
from simcore import cycles
from simcore.calibrate.vehicle import calibrate_vehicle, idle_load_power_kw
from simcore.clutch_tc import SlipModel
from simcore.co2 import SHAPE_FAMILIES, CO2Parameters, fuel_rate_g_s, initial_co2_parameters
from simcore.correlate import nedc_conditions as nedc_conditions_for
from simcore.correlate import with_uncertainty
from simcore.engine import full_load_power_kw
from simcore.gearbox import speed_velocity_ratios_rpm_per_kmh
from simcore.gearshift.automatic import ShiftLimits
from simcore.gearshift.cvt import CVTModel
from simcore.simulate import VehicleModel, simulate
from simcore.types import CalibrationState, CycleConditions, RoadLoad, WltpMeasurement
from simcore.uncertainty import calibration_state, structural_error

NEDC_TOLERANCE_PCT = 1.0
UDC_TOLERANCE_PCT = 1.5


def _official_diesel(base: CO2Parameters, stroke_mm: float) -> CO2Parameters:
    return replace(base, a=0.394, b=0.0302, c=-0.0022, a2=-0.00133, l=-1.548, l1=0.0, l2=-0.00944, t=0.9)


def _official_petrol(base: CO2Parameters, stroke_mm: float) -> CO2Parameters:
    return replace(base, a=0.4687, b=0.01186, c=-0.00069, a2=-0.00266, l=-2.1406, l1=0.0, l2=-0.0025, t=1.5)


def _indicated_efficiency(base: CO2Parameters, stroke_mm: float) -> CO2Parameters:
    return replace(base, a=0.42, b=0.0, c=0.0, l=-1.1, l1=-4.5 / stroke_mm, l2=-45.0 / stroke_mm**2, t=2.2)


def _prior(base: CO2Parameters, stroke_mm: float) -> CO2Parameters:
    return replace(base, a=0.42, l=-1.1, t=2.2)


SHAPES = {
    "official_diesel": _official_diesel,
    "official_petrol": _official_petrol,
    "indicated": _indicated_efficiency,
    "prior": _prior,
}
NEEDS_LOAD_SIGNAL = {"official_diesel": True, "official_petrol": True, "indicated": True, "prior": False}


class _VariatorLaw:
    """A CVT control law: engine speed [rpm] rising with velocity and load (features v, a, P⁺)."""

    def predict(self, features: np.ndarray) -> np.ndarray:
        velocity, _, power = features.T
        return np.clip(1150.0 + 9.0 * velocity + 45.0 * power, 1150.0, 4200.0)


def _vehicle(diesel_model: VehicleModel, shape: str, gearbox_type: str) -> VehicleModel:
    """The known vehicle with map ``shape`` and ``gearbox_type``, its hot idle consumption declared (on its map)."""
    engine = diesel_model.spec.engine
    prior = initial_co2_parameters(engine.ignition_type, engine.is_turbo, engine.stroke_mm, diesel_model.co2.trg_c)
    model = _with_declared_idle(replace(diesel_model, co2=SHAPES[shape](prior, engine.stroke_mm)), 1.0)
    if gearbox_type == "automatic":
        drivetrain = replace(model.spec.drivetrain, gearbox_type="automatic", has_torque_converter=True)
        return replace(
            model,
            spec=replace(model.spec, drivetrain=drivetrain),
            slip=SlipModel("torque_converter", c0_rpm=40.0, c_power_rpm_per_kw=6.0, c_accel_rpm_per_ms2=80.0),
        )
    if gearbox_type == "cvt":
        drivetrain = replace(model.spec.drivetrain, gearbox_type="cvt", gear_ratios=())
        return replace(
            model,
            spec=replace(model.spec, drivetrain=drivetrain),
            gear_ratios=(),
            shifting=None,
            slip=SlipModel("none"),
            cvt=CVTModel(_VariatorLaw(), min_speed_rpm=1150.0),
        )
    return model


def _load_column(form: str, series: dict[str, np.ndarray], model: VehicleModel) -> np.ndarray:
    """The engine-load column a car's OBD would report in ``form`` (as ``load-signal-cases`` re-derives them)."""
    fuel, speed, power = series["fuel_g_s"], series["engine_speed_rpm"], series["engine_power_kw"]
    if form == "fuel_rate":
        column = fuel
    elif form == "fuel_per_revolution":
        column = np.divide(fuel, speed, out=np.zeros_like(fuel), where=speed > 300.0)
    elif form == "full_load_fuel_share":  # SAE J1979's calculated load: over the full-load charge at that speed
        full_load_fuel = fuel_rate_g_s(full_load_power_kw(speed, (model.full_load_speeds_rpm, model.full_load_powers_kw)),
                                       speed, np.full(speed.shape, model.co2.trg_c), model.co2, model.engine_map)
        column = np.divide(fuel, full_load_fuel, out=np.zeros_like(fuel), where=speed > 300.0)
    else:  # percent of the full-load torque at that speed: 0 on overrun
        full_load = full_load_power_kw(speed, (model.full_load_speeds_rpm, model.full_load_powers_kw))
        column = np.clip(np.divide(power, full_load, out=np.zeros_like(power), where=full_load > 0.0), 0.0, 1.0)
    return 100.0 * column / column.max()


def _measured_wltp(
    model: VehicleModel, road_load: RoadLoad, with_load_signal: bool, load_form: str = "fuel_rate"
) -> WltpMeasurement:
    """The WLTC 3b test of ``model`` as a laboratory measures it, with an engine-load column in ``load_form``
    (``_load_column``) where ``with_load_signal``."""
    cycle = cycles.wltc("3b")
    conditions = CycleConditions(
        name="wltp", road_load=road_load, times_s=cycle.times_s, velocity_kmh=cycle.velocity_kmh,
        phase_names=cycle.phase_names, phase_bounds_s=cycle.phase_bounds_s,
        initial_temperature_c=23.0, initial_state_of_charge_pct=90.0,
    )
    simulated = simulate(model, conditions)
    series = simulated.series
    return WltpMeasurement(
        road_load=road_load,
        times_s=np.asarray(cycle.times_s, dtype=float),
        velocity_kmh=np.asarray(cycle.velocity_kmh, dtype=float),
        engine_speed_rpm=series["engine_speed_rpm"],
        coolant_temperature_c=series["coolant_temperature_c"],
        bag_co2_g_km=dict(simulated.phases_g_km),
        gears=None if model.cvt is not None else series["gear"],
        alternator_current_a=series["alternator_current_a"],
        battery_current_a=series["battery_current_a"],
        engine_load_pct=_load_column(load_form, series, model) if with_load_signal else None,
    )


def _nedc(model: VehicleModel, road_load: RoadLoad):
    conditions, cycle = nedc_conditions_for(model, road_load, "nedc_h", None)
    return simulate(model, conditions, cycle.clutch_disengaged)


@pytest.mark.parametrize("gearbox_type", ["manual", "automatic", "cvt"])
@pytest.mark.parametrize("shape", list(SHAPES))
def test_a_known_vehicle_comes_back_with_its_nedc(shape, gearbox_type, diesel_model, wltc_conditions, nedc_conditions):
    known = _vehicle(diesel_model, shape, gearbox_type)
    wltp_road_load, nedc_road_load = wltc_conditions.road_load, nedc_conditions.road_load
    measured = _measured_wltp(known, wltp_road_load, NEEDS_LOAD_SIGNAL[shape])
    recovered, report = calibrate_vehicle(known.spec, measured, "wltp_h")
    truth, predicted = _nedc(known, nedc_road_load), _nedc(recovered, nedc_road_load)
    assert (predicted.co2_g_km / truth.co2_g_km - 1.0) * 100.0 == pytest.approx(0.0, abs=NEDC_TOLERANCE_PCT)
    udc_error_pct = (predicted.phases_g_km["udc"] / truth.phases_g_km["udc"] - 1.0) * 100.0
    assert udc_error_pct == pytest.approx(0.0, abs=UDC_TOLERANCE_PCT)
    assert report.parameters["co2_load_signal_used"] == float(NEEDS_LOAD_SIGNAL[shape])
    assert all(quality.passed for quality in report.quality), [q for q in report.quality if not q.passed]


@pytest.mark.parametrize("gearbox_type", ["manual", "automatic", "cvt"])
@pytest.mark.parametrize("shape", ["official_diesel", "official_petrol", "indicated"])
def test_without_the_engine_load_the_prior_shape_holds_on_the_other_maps(
    shape, gearbox_type, diesel_model, wltc_conditions, nedc_conditions
):
    """Bags alone cannot see the map's shape: the prior must still carry a map of either family to the NEDC
    within 1.5 %."""
    known = _vehicle(diesel_model, shape, gearbox_type)
    measured = _measured_wltp(known, wltc_conditions.road_load, with_load_signal=False)
    recovered, report = calibrate_vehicle(known.spec, measured, "wltp_h")
    truth, predicted = _nedc(known, nedc_conditions.road_load), _nedc(recovered, nedc_conditions.road_load)
    assert report.parameters["co2_load_signal_used"] == 0.0
    assert (predicted.co2_g_km / truth.co2_g_km - 1.0) * 100.0 == pytest.approx(0.0, abs=1.5)


@pytest.mark.parametrize("shape", list(SHAPES))
def test_the_known_vehicles_nedc_lies_inside_the_predicted_interval(shape, diesel_model, wltc_conditions, nedc_conditions):
    known = _vehicle(diesel_model, shape, "manual")
    measured = _measured_wltp(known, wltc_conditions.road_load, NEEDS_LOAD_SIGNAL[shape])
    recovered, report = calibrate_vehicle(known.spec, measured, "wltp_h")
    conditions, cycle = nedc_conditions_for(recovered, nedc_conditions.road_load, "nedc_h", None)
    structural = structural_error(calibration_state(report, "manual"))
    predicted = with_uncertainty(recovered, simulate(recovered, conditions, cycle.clutch_disengaged), conditions, structural)
    truth = _nedc(known, nedc_conditions.road_load)
    for uncertainty, value in ((predicted.uncertainty, truth.co2_g_km),
                               *((predicted.uncertainty.phases[phase], truth.phases_g_km[phase]) for phase in ("udc", "eudc"))):
        low, high = uncertainty.interval_g_km
        assert low < value < high
        assert sum(uncertainty.variance_shares.values()) == pytest.approx(1.0)


def test_more_bag_noise_widens_the_interval(diesel_model, wltc_conditions, nedc_conditions):
    known = _vehicle(diesel_model, "indicated", "manual")
    measured = _measured_wltp(known, wltc_conditions.road_load, with_load_signal=False)
    noise = dict(zip(measured.bag_co2_g_km, (1.03, 0.97, 1.025, 0.98), strict=True))
    noisy = replace(measured, bag_co2_g_km={phase: value * noise[phase] for phase, value in measured.bag_co2_g_km.items()})

    def co2_parameter_sigma_g_km(test: WltpMeasurement) -> float:
        model, _ = calibrate_vehicle(known.spec, test, "wltp_h")
        conditions, cycle = nedc_conditions_for(model, nedc_conditions.road_load, "nedc_h", None)
        structural = structural_error(CalibrationState("manual"))
        uncertainty = with_uncertainty(model, simulate(model, conditions, cycle.clutch_disengaged), conditions, structural).uncertainty
        return uncertainty.sigma_g_km * np.sqrt(uncertainty.variance_shares["co2_parameters"])

    assert co2_parameter_sigma_g_km(noisy) > 3.0 * co2_parameter_sigma_g_km(measured)


def test_a_load_signal_that_does_not_follow_the_engine_is_set_aside(diesel_model, wltc_conditions):
    """Noise in the load column (a mis-mapped channel) must not bend the map: the bags alone decide, and say so."""
    known = _vehicle(diesel_model, "prior", "manual")
    measured = _measured_wltp(known, wltc_conditions.road_load, with_load_signal=False)
    noise = np.random.default_rng(7).uniform(0.0, 100.0, measured.times_s.size)
    recovered, report = calibrate_vehicle(known.spec, replace(measured, engine_load_pct=noise), "wltp_h")
    bags_only, _ = calibrate_vehicle(known.spec, measured, "wltp_h")
    assert report.parameters["co2_load_signal_used"] == 0.0 and report.parameters["co2_load_signal_r2"] < 0.8
    assert recovered.co2 == bags_only.co2


def test_a_4wd_car_tested_2wd_on_the_nedc_comes_back_only_with_its_drive_setting(
    diesel_model, wltc_conditions, nedc_conditions
):
    """The transfer case and second axle lose power on the 4WD WLTP test and not on the 2WD NEDC: the
    calibration must take the loss out of the engine, or the NEDC inherits it."""
    known = _vehicle(diesel_model, "official_diesel", "automatic")
    four_wheel = replace(wltc_conditions.road_load, n_wheel_drive=4, n_dyno_axes=2)
    measured = _measured_wltp(known, four_wheel, with_load_signal=True)
    truth = _nedc(known, nedc_conditions.road_load)
    recovered, _ = calibrate_vehicle(known.spec, measured, "wltp_h")
    taken_as_2wd, _ = calibrate_vehicle(known.spec, replace(measured, road_load=replace(four_wheel, n_wheel_drive=2)), "wltp_h")
    error_pct = (_nedc(recovered, nedc_conditions.road_load).co2_g_km / truth.co2_g_km - 1.0) * 100.0
    error_as_2wd_pct = (_nedc(taken_as_2wd, nedc_conditions.road_load).co2_g_km / truth.co2_g_km - 1.0) * 100.0
    assert error_pct == pytest.approx(0.0, abs=NEDC_TOLERANCE_PCT)
    assert error_as_2wd_pct > error_pct + 0.5


@pytest.mark.parametrize("shift_kind", ["CMV", "GSPV"])
def test_an_eight_speed_automatic_comes_back_with_its_nedc(shift_kind, diesel_model, wltc_conditions, nedc_conditions):
    """Close ratios (an 8-speed box steps 1.2–1.5 between gears) must still be told apart on the WLTP test, and
    a shift map that moves with the load (GSPV) recovered from it."""
    ratios = (4.71, 3.14, 2.11, 1.67, 1.29, 1.00, 0.84, 0.67)
    automatic = _vehicle(diesel_model, "official_petrol", "automatic")
    drivetrain = replace(automatic.spec.drivetrain, gear_ratios=ratios, final_drive_ratio=3.2)
    load_slopes = {"up_slope_kmh_per_kw": (0.3,) * 8, "down_slope_kmh_per_kw": (0.2,) * 8} if shift_kind == "GSPV" else {}
    known = replace(
        automatic,
        spec=replace(automatic.spec, drivetrain=drivetrain),
        gear_ratios=ratios,
        speed_velocity_ratios=speed_velocity_ratios_rpm_per_kmh(ratios, 3.2, automatic.dynamic_radius_m),
        shifting=ShiftLimits(
            shift_kind,
            up_kmh=(12.0, 20.0, 30.0, 40.0, 52.0, 64.0, 78.0, np.inf),
            down_kmh=(0.0, 7.0, 14.0, 24.0, 33.0, 44.0, 55.0, 68.0),
            **load_slopes,
        ),
    )
    measured = _measured_wltp(known, wltc_conditions.road_load, with_load_signal=True)
    recovered, report = calibrate_vehicle(known.spec, measured, "wltp_h")
    truth, predicted = _nedc(known, nedc_conditions.road_load), _nedc(recovered, nedc_conditions.road_load)
    assert recovered.gear_ratios == pytest.approx(ratios, rel=1e-3)
    assert recovered.shifting.kind == shift_kind
    assert (predicted.co2_g_km / truth.co2_g_km - 1.0) * 100.0 == pytest.approx(0.0, abs=NEDC_TOLERANCE_PCT)
    udc_error_pct = (predicted.phases_g_km["udc"] / truth.phases_g_km["udc"] - 1.0) * 100.0
    assert udc_error_pct == pytest.approx(0.0, abs=UDC_TOLERANCE_PCT)
    assert all(quality.passed for quality in report.quality), [q for q in report.quality if not q.passed]


@pytest.mark.parametrize("gearbox_type", ["manual", "automatic", "cvt"])
@pytest.mark.parametrize("shape", list(SHAPES))
def test_a_known_vehicle_comes_back_through_sensor_and_bag_noise(shape, gearbox_type, diesel_model, wltc_conditions, nedc_conditions):
    """The measured channels carry sensor noise (±10 rpm, ±0.3 °C, ±0.5 A, as the dev cases' inputs do) and
    each bag its measurement error (0.5 %, 1 σ): the calibration must not amplify them into the NEDC."""
    rng = np.random.default_rng(sorted(SHAPES).index(shape) * 3 + ["manual", "automatic", "cvt"].index(gearbox_type))
    known = _vehicle(diesel_model, shape, gearbox_type)
    measured = _measured_wltp(known, wltc_conditions.road_load, NEEDS_LOAD_SIGNAL[shape])
    samples = measured.times_s.size
    noisy = replace(
        measured,
        engine_speed_rpm=np.where(measured.engine_speed_rpm > 0.0, measured.engine_speed_rpm + 10.0 * rng.standard_normal(samples), 0.0),
        coolant_temperature_c=measured.coolant_temperature_c + 0.3 * rng.standard_normal(samples),
        alternator_current_a=measured.alternator_current_a + 0.5 * rng.standard_normal(samples),
        battery_current_a=measured.battery_current_a + 0.5 * rng.standard_normal(samples),
        bag_co2_g_km={phase: value * (1.0 + 0.005 * rng.standard_normal()) for phase, value in measured.bag_co2_g_km.items()},
    )
    recovered, report = calibrate_vehicle(known.spec, noisy, "wltp_h")
    truth, predicted = _nedc(known, nedc_conditions.road_load), _nedc(recovered, nedc_conditions.road_load)
    assert (predicted.co2_g_km / truth.co2_g_km - 1.0) * 100.0 == pytest.approx(0.0, abs=NEDC_TOLERANCE_PCT)
    udc_error_pct = (predicted.phases_g_km["udc"] / truth.phases_g_km["udc"] - 1.0) * 100.0
    assert udc_error_pct == pytest.approx(0.0, abs=UDC_TOLERANCE_PCT)
    assert all(quality.passed for quality in report.quality), [q for q in report.quality if not q.passed]


@pytest.mark.parametrize("form", ["fuel_rate", "fuel_per_revolution", "full_load_fuel_share"])
@pytest.mark.parametrize("shape", ["official_diesel", "indicated"])
def test_a_load_column_of_each_fuel_form_is_read_as_the_fuel_flow(form, shape, diesel_model, wltc_conditions, nedc_conditions):
    """A column proportional to the fuel rate (the demo files) and an OBD calculated load (fuel per stroke over a
    fixed maximum, or over the full-load charge at that speed, normalised on the car's own map, which the reading
    knows only by its prior) carry the same information: each is recognised for what it is and brings the NEDC back."""
    known = _vehicle(diesel_model, shape, "manual")
    measured = _measured_wltp(known, wltc_conditions.road_load, with_load_signal=True, load_form=form)
    recovered, report = calibrate_vehicle(known.spec, measured, "wltp_h")
    truth, predicted = _nedc(known, nedc_conditions.road_load), _nedc(recovered, nedc_conditions.road_load)
    assert report.load_signal_used and report.load_signal_note == ""
    assert report.parameters["co2_load_signal_r2"] == report.parameters[f"co2_load_signal_r2_{form}"]  # the one read
    assert report.parameters[f"co2_load_signal_r2_{form}"] == max(
        value for name, value in report.parameters.items() if name.startswith("co2_load_signal_r2_")
    )
    assert (predicted.co2_g_km / truth.co2_g_km - 1.0) * 100.0 == pytest.approx(0.0, abs=NEDC_TOLERANCE_PCT)
    assert all(quality.passed for quality in report.quality), [q for q in report.quality if not q.passed]


@pytest.mark.parametrize("shape", ["official_diesel", "indicated", "prior"])
def test_a_percent_torque_column_is_left_out_and_named(shape, diesel_model, wltc_conditions, nedc_conditions):
    """Brake torque over full-load torque is not a fuel flow in any form: the calibration leaves it out, says why
    in a warning, and predicts exactly what it predicts without the column."""
    known = _vehicle(diesel_model, shape, "manual")
    measured = _measured_wltp(known, wltc_conditions.road_load, with_load_signal=True, load_form="percent_torque")
    recovered, report = calibrate_vehicle(known.spec, measured, "wltp_h")
    without, _ = calibrate_vehicle(known.spec, replace(measured, engine_load_pct=None), "wltp_h")
    assert not report.load_signal_used
    assert "the engine-load column was left out" in report.load_signal_note
    assert any(report.load_signal_note in warning for warning in report.warnings)
    assert recovered.co2 == without.co2
    assert all(quality.passed for quality in report.quality), [q for q in report.quality if not q.passed]


@pytest.mark.parametrize("form", ["fuel_rate", "fuel_per_revolution", "full_load_fuel_share"])
def test_a_load_column_whose_idle_cannot_be_judged_is_left_out_and_named(form, diesel_model, wltc_conditions):
    """Without a declared idle consumption the R² alone would decide, and it cannot tell a percent-torque column
    read per revolution from a calculated load: even a right column is left out, saying why, and the bags decide."""
    known = _vehicle(diesel_model, "official_diesel", "manual")
    measured = _measured_wltp(known, wltc_conditions.road_load, with_load_signal=True, load_form=form)
    spec = replace(known.spec, engine=replace(known.spec.engine, idle_fuel_g_s=None))
    recovered, report = calibrate_vehicle(spec, measured, "wltp_h")
    without, _ = calibrate_vehicle(spec, replace(measured, engine_load_pct=None), "wltp_h")
    assert not report.load_signal_used
    assert "its idle not judged" in report.load_signal_note
    assert report.parameters[f"co2_load_signal_r2_{form}"] > co2_calibration.MIN_LOAD_SIGNAL_R2
    assert recovered.co2 == without.co2


def _degraded(column: np.ndarray, degradation: str) -> np.ndarray:
    """A fuel-rate column as a real logger may spoil it: an offset (an affine signal, not zero at zero fuel), two
    seconds of lag against the dyno, 5 % or 30 % noise on every second."""
    if degradation == "offset":
        return column + 0.3 * column.mean()
    if degradation == "lag":
        return np.concatenate((column[:2], column[:-2]))
    noise = np.random.default_rng(11).standard_normal(column.size)
    return np.maximum(column * (1.0 + {"light noise": 0.05, "noise": 0.3}[degradation] * noise), 0.0)


@pytest.mark.parametrize("degradation", ["offset", "lag", "light noise", "noise"])
@pytest.mark.parametrize("shape", ["official_diesel", "indicated"])
def test_a_spoiled_fuel_column_is_kept_only_where_it_does_not_worsen_the_nedc(shape, degradation, diesel_model,
                                                                             wltc_conditions, nedc_conditions):
    """An offset, a lag or noise on the fuel-rate column: the calibration either still reads it as the fuel flow,
    and then predicts the NEDC no worse than without it, or leaves it out, says so in a warning and predicts
    exactly what it predicts without the column. Never used silently for the worse. A lag is found and undone."""
    known = _vehicle(diesel_model, shape, "manual")
    measured = _measured_wltp(known, wltc_conditions.road_load, with_load_signal=True)
    spoiled = replace(measured, engine_load_pct=_degraded(measured.engine_load_pct, degradation))
    recovered, report = calibrate_vehicle(known.spec, spoiled, "wltp_h")
    without, _ = calibrate_vehicle(known.spec, replace(measured, engine_load_pct=None), "wltp_h")
    truth = _nedc(known, nedc_conditions.road_load).co2_g_km

    def error_pct(model: VehicleModel) -> float:
        return abs(_nedc(model, nedc_conditions.road_load).co2_g_km / truth - 1.0) * 100.0

    if degradation == "lag":
        assert report.load_signal_used and report.parameters["co2_load_signal_lag_s_fuel_rate"] == 2.0
    if report.load_signal_used:
        assert error_pct(recovered) <= max(error_pct(without), NEDC_TOLERANCE_PCT)
    else:
        assert "the engine-load column was left out" in report.load_signal_note
        assert any(report.load_signal_note in warning for warning in report.warnings)
        assert recovered.co2 == without.co2
    assert all(quality.passed for quality in report.quality), [q for q in report.quality if not q.passed]


@pytest.mark.parametrize("form", ["fuel_rate", "fuel_per_revolution", "percent_torque"])
def test_a_column_with_an_offset_is_zeroed_on_the_fuel_cut_off_seconds(form, diesel_model, wltc_conditions):
    """An affine column (the signal plus a constant): where the engine cuts its fuel the column reads its offset,
    which is subtracted before it is read; the calibration is then the clean column's, whatever the column's form
    (a percent-torque one is left out as it is when clean)."""
    known = _vehicle(diesel_model, "indicated", "manual")
    measured = _measured_wltp(known, wltc_conditions.road_load, with_load_signal=True, load_form=form)
    offset = 0.3 * float(measured.engine_load_pct.mean())
    shifted = replace(measured, engine_load_pct=measured.engine_load_pct + offset)
    clean, clean_report = calibrate_vehicle(known.spec, measured, "wltp_h")
    recovered, report = calibrate_vehicle(known.spec, shifted, "wltp_h")
    assert clean_report.parameters["co2_load_signal_zero_pct"] == 0.0
    assert report.parameters["co2_load_signal_zero_pct"] == pytest.approx(offset, rel=1e-9)
    assert report.load_signal_used == clean_report.load_signal_used == (form != "percent_torque")
    for name in ("a", "b", "c", "a2", "l", "l1", "l2", "t"):
        assert getattr(recovered.co2, name) == pytest.approx(getattr(clean.co2, name), rel=1e-6, abs=1e-9)
    if not report.load_signal_used:
        assert "zeroed at its fuel cut-off reading" in report.load_signal_note


def _with_declared_idle(model: VehicleModel, share_of_map: float) -> VehicleModel:
    """``model`` idling on ``share_of_map`` of its warm map's fuel at idle speed and the idle's own loads, with that
    consumption declared."""
    idle_rpm = model.idle.hot_idle_rpm
    idle_power = idle_load_power_kw(idle_rpm, model.engine_map.capacity_cc, model.electrics)
    on_map = float(fuel_rate_g_s(np.array([idle_power]), np.array([idle_rpm]), np.array([model.co2.trg_c]),
                                 model.co2, replace(model.engine_map, idle_speed_rpm=idle_rpm))[0])
    declared = share_of_map * on_map
    engine = replace(model.spec.engine, idle_fuel_g_s=declared)
    return replace(model, spec=replace(model.spec, engine=engine),
                   engine_map=replace(model.engine_map, idle_speed_rpm=idle_rpm, idle_fuel_g_s=declared))


@pytest.mark.parametrize(("form", "kept"), [("fuel_per_revolution", True), ("percent_torque", False)])
def test_a_start_stop_engines_cold_idle_judges_the_load_column(form, kept, diesel_model, wltc_conditions,
                                                                 nedc_conditions, monkeypatch):
    """A start-stop engine idles warm for a second or two in a whole test: its idle seconds are the cold ones
    before the system allows a stop. The idle agreement is judged on them, the declared hot idle raised as the
    map fitted on the reading raises a cold idle: a calculated load agrees, a percent-torque column (near zero at
    idle) does not, even with the R² limit lowered below its R²."""
    known = _with_declared_idle(_vehicle(diesel_model, "indicated", "manual"), 1.0)
    measured = _measured_wltp(known, wltc_conditions.road_load, with_load_signal=True, load_form=form)
    idle = (measured.velocity_kmh == 0.0) & (measured.engine_speed_rpm > 0.0)
    warm = measured.coolant_temperature_c >= known.co2.trg_c - 5.0
    assert int((idle & warm).sum()) < co2_calibration.MIN_IDLE_SAMPLES <= int(idle.sum())
    # below the torque column's R² read per revolution (0.989), above its R² read as a fuel rate (0.980)
    monkeypatch.setattr(co2_calibration, "MIN_LOAD_SIGNAL_R2", 0.985)
    recovered, report = calibrate_vehicle(known.spec, measured, "wltp_h")
    ratio = report.parameters["co2_load_signal_idle_ratio_fuel_per_revolution"]
    assert report.load_signal_used == kept
    if kept:
        assert ratio == pytest.approx(1.0, abs=0.1)
        truth, predicted = _nedc(known, nedc_conditions.road_load), _nedc(recovered, nedc_conditions.road_load)
        assert (predicted.co2_g_km / truth.co2_g_km - 1.0) * 100.0 == pytest.approx(0.0, abs=NEDC_TOLERANCE_PCT)
    else:
        assert ratio < 1.0 / co2_calibration.IDLE_AGREEMENT_RATIO
        assert "its idle at" in report.load_signal_note


@pytest.mark.parametrize(("share_of_map", "continuity_kept"), [(1.0, True), (0.6, False)])
def test_the_idle_continuity_is_kept_only_where_the_bags_agree(
    share_of_map, continuity_kept, diesel_model, wltc_conditions, nedc_conditions
):
    """The official tool's engines idle on a separate branch, well below their driving map (0.6 here). Forcing
    the map through the declared idle consumption then bends it until the bags miss their check: the
    calibration tests the continuity against the bags, drops it there, keeps it on an engine whose idle is on its
    map, and brings the NEDC back either way."""
    known = _with_declared_idle(_vehicle(diesel_model, "indicated", "manual"), share_of_map)
    measured = _measured_wltp(known, wltc_conditions.road_load, with_load_signal=False)
    recovered, report = calibrate_vehicle(known.spec, measured, "wltp_h")
    assert report.parameters["co2_idle_continuity_used"] == float(continuity_kept)
    assert all(quality.passed for quality in report.quality), [q for q in report.quality if not q.passed]
    truth, predicted = _nedc(known, nedc_conditions.road_load), _nedc(recovered, nedc_conditions.road_load)
    assert (predicted.co2_g_km / truth.co2_g_km - 1.0) * 100.0 == pytest.approx(0.0, abs=1.5)


def test_the_idle_continuity_holds_the_map_at_the_idle_loads(diesel_model, wltc_conditions):
    """The idle consumption is declared with the battery balanced: the engine idles driving its auxiliaries and
    the alternator that supplies the electric load (here 25 A, about 0.5 kW). The recovered map burns the
    declared consumption there, not at zero power, and its friction is the known engine's."""
    known = _with_declared_idle(_vehicle(diesel_model, "indicated", "manual"), 1.0)
    measured = _measured_wltp(known, wltc_conditions.road_load, with_load_signal=False)
    recovered, report = calibrate_vehicle(known.spec, measured, "wltp_h")
    assert report.parameters["co2_idle_continuity_used"] == 1.0
    idle_power = idle_load_power_kw(recovered.idle.hot_idle_rpm, recovered.engine_map.capacity_cc, recovered.electrics)
    assert idle_power == pytest.approx(0.55, abs=0.05)
    on_map = fuel_rate_g_s(np.array([idle_power]), np.array([recovered.idle.hot_idle_rpm]),
                           np.array([recovered.co2.trg_c]), recovered.co2, recovered.engine_map)[0]
    assert on_map == pytest.approx(known.spec.engine.idle_fuel_g_s, rel=0.02)
    assert recovered.co2.l == pytest.approx(known.co2.l, abs=0.1)


def test_the_idle_continuity_fits_the_maps_curvature(diesel_model, wltc_conditions, nedc_conditions, monkeypatch):
    """An engine whose efficiency falls faster with load than its type's prior (a2 three times the prior), its
    idle on its map: the bags and the idle together show the curvature, which the bags alone cannot, and the
    NEDC follows. Held at its prior, the curvature sends the map's straight line through the bags over the
    NEDC's lighter loads."""
    curved = _vehicle(diesel_model, "indicated", "manual")
    curved = replace(curved, co2=replace(curved.co2, a2=3.0 * curved.co2.a2))
    known = _with_declared_idle(curved, 1.0)
    measured = _measured_wltp(known, wltc_conditions.road_load, with_load_signal=False)
    truth = _nedc(known, nedc_conditions.road_load).co2_g_km
    recovered, report = calibrate_vehicle(known.spec, measured, "wltp_h")
    assert report.parameters["co2_idle_continuity_used"] == 1.0
    assert recovered.co2.a2 == pytest.approx(known.co2.a2, rel=0.3)
    fitted_error = abs(_nedc(recovered, nedc_conditions.road_load).co2_g_km / truth - 1.0) * 100.0
    monkeypatch.setattr(co2_calibration, "CONTINUITY_CURVATURE_SIGMA", 0.0)
    held, _ = calibrate_vehicle(known.spec, measured, "wltp_h")
    held_error = abs(_nedc(held, nedc_conditions.road_load).co2_g_km / truth - 1.0) * 100.0
    assert fitted_error < 0.15 and held_error > 2.5 * fitted_error



@pytest.mark.parametrize("shape", list(SHAPES))
def test_without_the_engine_load_the_familys_bags_choose_the_maps_shape(shape, diesel_model, wltc_conditions, nedc_conditions):
    """Vehicles H and L of one engine tested without the load signal: their bags together choose the official
    tool's shape for an engine of its maps and keep the blend for the others, and the NEDC of the shape chosen
    is the nearer one."""
    known = _vehicle(diesel_model, shape, "manual")
    road_load_h = wltc_conditions.road_load
    road_load_l = replace(road_load_h, test_mass_kg=0.9 * road_load_h.test_mass_kg, f0_n=0.85 * road_load_h.f0_n,
                          f2_n_per_kmh2=0.9 * road_load_h.f2_n_per_kmh2)
    measured = {name: _measured_wltp(known, road_load, with_load_signal=False)
                for name, road_load in (("wltp_h", road_load_h), ("wltp_l", road_load_l))}
    reports = [calibrate_vehicle(known.spec, test, name)[1] for name, test in measured.items()]
    family = co2_calibration.choose_shape_family([report.parameters["co2_shape_evidence"] for report in reports])
    assert family == ("official" if shape.startswith("official") else "blended")
    truth = _nedc(known, nedc_conditions.road_load).co2_g_km
    errors = {
        name: abs(_nedc(calibrate_vehicle(known.spec, measured["wltp_h"], "wltp_h", name)[0], nedc_conditions.road_load).co2_g_km
                  / truth - 1.0) * 100.0
        for name in SHAPE_FAMILIES
    }
    assert errors[family] == min(errors.values())
    assert errors[family] < NEDC_TOLERANCE_PCT
