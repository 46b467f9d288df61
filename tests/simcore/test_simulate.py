"""simulate() on the hand-built 1.5 l diesel over the NEDC (R83 schedule) and the WLTC class 3b."""

from dataclasses import replace

import numpy as np
import pytest

from simcore.clutch_tc import LOCKUP_VELOCITY_KMH, SlipModel
from simcore.correlate import correlate
from simcore.cycles import nedc
from simcore.simulate import simulate
from simcore.thermal import coolant_temperature_open_loop_c, heat_input_kw
from simcore.types import CorrelationCase, WltpMeasurement
from simcore.vehicle import acceleration_ms2


@pytest.fixture(scope="module")
def cycle_runs(diesel_model, nedc_conditions, nedc_manual_cycle, wltc_conditions):
    """(conditions, clutch_disengaged) per cycle name, the way each is driven."""
    return {
        "nedc": (nedc_conditions, nedc_manual_cycle.clutch_disengaged),
        "wltc": (wltc_conditions, None),
    }


@pytest.fixture(scope="module")
def results(diesel_model, cycle_runs):
    return {name: simulate(diesel_model, conditions, clutch) for name, (conditions, clutch) in cycle_runs.items()}


CYCLES = ["nedc", "wltc"]


def with_road_load(conditions, **changes):
    return replace(conditions, road_load=replace(conditions.road_load, **changes))


def trapezoid(times, values):
    total = 0.0
    for i in range(1, len(times)):
        total += 0.5 * (values[i] + values[i - 1]) * (times[i] - times[i - 1])
    return total


@pytest.mark.parametrize("cycle", CYCLES)
def test_no_fuel_and_no_co2_while_the_engine_is_off(results, cycle):
    series = results[cycle].series
    off = ~series["engine_on"]
    assert off.sum() > 20  # start-stop does stop the engine at the standstills
    assert np.all(series["fuel_g_s"][off] == 0.0)
    assert np.all(series["co2_g_s"][off] == 0.0)
    assert np.all(series["engine_speed_rpm"][off] == 0.0)
    assert np.all(series["fuel_g_s"][~off] >= 0.0)


@pytest.mark.parametrize("cycle", CYCLES)
def test_co2_rises_with_test_mass_and_with_f0(diesel_model, cycle_runs, results, cycle):
    conditions, clutch = cycle_runs[cycle]
    base = results[cycle].co2_g_km
    heavier = simulate(diesel_model, with_road_load(conditions, test_mass_kg=conditions.road_load.test_mass_kg + 150.0), clutch)
    more_rolling = simulate(diesel_model, with_road_load(conditions, f0_n=conditions.road_load.f0_n + 40.0), clutch)
    assert heavier.co2_g_km > base * 1.01
    assert more_rolling.co2_g_km > base * 1.01


@pytest.mark.parametrize("cycle", CYCLES)
def test_hot_start_emits_less_than_cold_start(diesel_model, cycle_runs, cycle):
    conditions, clutch = cycle_runs[cycle]
    cold = simulate(diesel_model, replace(conditions, initial_temperature_c=25.0), clutch)
    hot = simulate(diesel_model, replace(conditions, initial_temperature_c=90.0), clutch)
    assert hot.co2_g_km < cold.co2_g_km * 0.98
    assert np.all(hot.series["coolant_temperature_c"] >= 90.0 - 15.0)
    assert cold.series["coolant_temperature_c"][0] == 25.0


@pytest.mark.parametrize("cycle", CYCLES)
def test_phases_combine_to_the_combined_value_by_distance(results, cycle_runs, cycle):
    conditions, _ = cycle_runs[cycle]
    result = results[cycle]
    times = np.asarray(conditions.times_s, dtype=float)
    velocity = np.asarray(conditions.velocity_kmh, dtype=float)
    bounds = conditions.phase_bounds_s
    phase_km = []
    for start, end in zip(bounds[:-1], bounds[1:], strict=True):
        inside = (times >= start) & (times <= end)
        phase_km.append(trapezoid(times[inside], velocity[inside] / 3600.0))
    phase_g_km = np.array([result.phases_g_km[name] for name in conditions.phase_names])
    assert result.co2_g_km == pytest.approx(np.dot(phase_g_km, phase_km) / np.sum(phase_km), rel=1e-12)
    assert result.distance_km == pytest.approx(np.sum(phase_km), rel=1e-12)
    total_g = trapezoid(times, result.series["co2_g_s"])
    assert result.co2_g_km == pytest.approx(total_g / np.sum(phase_km), rel=1e-9)


@pytest.mark.parametrize("cycle", CYCLES)
def test_engine_speed_equals_gearbox_speed_where_coupled(diesel_model, results, cycle_runs, cycle):
    conditions, clutch = cycle_runs[cycle]
    series = results[cycle].series
    velocity, gears = series["velocity_kmh"], series["gear"]
    wheel_rpm = velocity / 3.6 / diesel_model.dynamic_radius_m * 60.0 / (2.0 * np.pi)
    ratios = np.array((0.0, *diesel_model.gear_ratios))
    gearbox_rpm = wheel_rpm * diesel_model.spec.drivetrain.final_drive_ratio * ratios[gears]
    idle_rpm = diesel_model.idle.idle_speed_rpm(series["coolant_temperature_c"])
    acceleration = acceleration_ms2(series["times_s"], velocity)
    launching = (gears == 1) & (acceleration > 0.0)
    clutch_open = np.zeros(velocity.size, dtype=bool) if clutch is None else np.asarray(clutch)
    coupled = series["engine_on"] & (gears > 0) & (velocity > 0.0) & ~launching & ~clutch_open
    above_idle = coupled & (gearbox_rpm >= idle_rpm)
    assert above_idle.sum() > 0.6 * (velocity > 0).sum()
    np.testing.assert_allclose(series["engine_speed_rpm"][above_idle], gearbox_rpm[above_idle], rtol=1e-12)
    # Below idle in gear, and declutched or standing with the engine running: the engine idles.
    idling = series["engine_on"] & ((coupled & (gearbox_rpm < idle_rpm)) | clutch_open | (velocity <= 0.0))
    np.testing.assert_allclose(series["engine_speed_rpm"][idling], idle_rpm[idling], rtol=1e-12)


def test_cold_idle_raise_at_the_start(results):
    series = results["nedc"].series
    # Standing, engine on, coolant still near 25 °C: idle = 800 + 4 rpm/K · (45 − T).
    first = slice(0, 10)
    expected = 800.0 + 4.0 * (45.0 - series["coolant_temperature_c"][first])
    np.testing.assert_allclose(series["engine_speed_rpm"][first], expected)
    assert np.all(expected > 870.0)


@pytest.mark.parametrize("cycle", CYCLES)
def test_start_stop_behaviour_on_the_cycle(results, cycle):
    series = results[cycle].series
    times, velocity, on = series["times_s"], series["velocity_kmh"], series["engine_on"]
    standstill_s = np.zeros(velocity.size)
    for i in range(velocity.size):
        standstill_s[i] = (standstill_s[i - 1] + 1.0 if i else 1.0) if velocity[i] <= 0.0 else 0.0
    off = ~on
    # Off only after the 30 s activation time, at standstill, once stood still for the 2 s delay.
    assert np.all(times[off] >= 30.0)
    assert np.all(velocity[off] == 0.0)
    assert np.all(standstill_s[off] >= 2.0)
    # Moving off, the engine is running.
    assert np.all(on[velocity > 0.0])
    # Every restart keeps the engine on for at least 4 s (or to the end of the trace).
    starts = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    assert starts.size > 5
    for start in starts:
        run = on[start:start + 4]
        assert run.all() or start + 4 > on.size
    # Long standstills after the activation time do stop the engine, until the second before moving off.
    next_velocity = np.append(velocity[1:], 0.0)
    long_stops = (standstill_s >= 5.0) & (times > 40.0) & (next_velocity == 0.0)
    assert long_stops.sum() > 50
    assert np.all(off[long_stops])


@pytest.mark.parametrize("cycle", CYCLES)
def test_state_of_charge_integrates_the_battery_current(diesel_model, results, cycle_runs, cycle):
    conditions, _ = cycle_runs[cycle]
    series = results[cycle].series
    electrics = diesel_model.electrics
    soc = series["state_of_charge_pct"]
    assert 0.0 < soc.min() and soc.max() < 100.0
    # No recuperation: the alternator delivers its running current while the engine runs, the load is constant.
    battery_a = np.where(series["engine_on"], electrics.running_current_a, 0.0) - electrics.load_current_a
    ampere_hours = np.sum(battery_a) / 3600.0
    expected_end = conditions.initial_state_of_charge_pct + ampere_hours / electrics.battery_capacity_ah * 100.0
    assert soc[-1] == pytest.approx(expected_end, abs=1e-9)


@pytest.mark.parametrize("cycle", CYCLES)
def test_fuel_energy_exceeds_engine_work(diesel_model, results, cycle):
    series = results[cycle].series
    fuel_kj = trapezoid(series["times_s"], series["fuel_g_s"]) * diesel_model.engine_map.lower_heating_value_kj_kg / 1000.0
    work_kj = trapezoid(series["times_s"], np.maximum(series["engine_power_kw"], 0.0))
    # A car diesel on a cycle: between 20 and 40 % of the fuel energy becomes brake work.
    assert 0.20 < work_kj / fuel_kj < 0.40


@pytest.mark.parametrize("cycle", CYCLES)
def test_fuel_consumption_follows_from_co2(diesel_model, results, cycle):
    result = results[cycle]
    fuel = diesel_model.spec.fuel
    assert result.fuel_l_100km == pytest.approx(result.co2_g_km / fuel.co2_per_fuel_g_per_g / fuel.density_g_l * 100.0)


@pytest.mark.parametrize("cycle", CYCLES)
def test_simulation_is_deterministic(diesel_model, cycle_runs, results, cycle):
    conditions, clutch = cycle_runs[cycle]
    again = simulate(diesel_model, conditions, clutch)
    first = results[cycle]
    assert again.co2_g_km == first.co2_g_km and again.phases_g_km == first.phases_g_km
    assert again.series.keys() == first.series.keys()
    for key, values in first.series.items():
        assert np.array_equal(again.series[key], values), key


def test_automatic_gears_come_from_the_shifting_model(results):
    series = results["wltc"].series
    moving = series["velocity_kmh"] > 0.0
    assert set(np.unique(series["gear"][moving])) == set(range(1, 7))
    assert np.all(series["gear"][~moving] == 1)


def test_a_model_without_shifting_needs_gears(diesel_model, wltc_conditions):
    with pytest.raises(ValueError, match="shifting"):
        simulate(replace(diesel_model, shifting=None), wltc_conditions)


def test_correlation_round_trip_recovers_the_models_own_nedc(diesel_model, wltc_conditions, nedc_conditions, nedc_manual_cycle):
    """Calibrate on a WLTP test simulated by the hand-built model: the correlation must predict its NEDC."""
    wltp = simulate(diesel_model, wltc_conditions)
    series = wltp.series
    moving = series["velocity_kmh"] > 0.0
    measurement = WltpMeasurement(
        road_load=wltc_conditions.road_load,
        times_s=series["times_s"],
        velocity_kmh=series["velocity_kmh"],
        engine_speed_rpm=series["engine_speed_rpm"],
        coolant_temperature_c=series["coolant_temperature_c"],
        bag_co2_g_km=wltp.phases_g_km,
        initial_temperature_c=wltc_conditions.initial_temperature_c,
        gears=np.where(moving, series["gear"], 0),
        alternator_current_a=series["alternator_current_a"],
        battery_current_a=series["battery_current_a"],
    )
    truth = simulate(diesel_model, nedc_conditions, nedc_manual_cycle.clutch_disengaged)
    result = correlate(CorrelationCase(vehicle=diesel_model.spec, wltp_h=measurement, nedc_h=nedc_conditions.road_load))
    assert result.failures == ()
    assert result.wltp_h.co2_g_km == pytest.approx(wltp.co2_g_km, rel=0.005)
    # The hand-built engine has the official tool's diesel shape, an efficiency rising with piston speed
    # (b, c), which the calibration does not fit (``simcore.calibrate.co2``: four bags cannot tell it from a
    # load effect). The low, cold WLTP phase then carries it into the cold-start exponent, so the UDC is
    # missed most; a vehicle of the calibration's own shape is recovered within 0.5 % (test_calibration).
    assert result.nedc_h.co2_g_km == pytest.approx(truth.co2_g_km, rel=0.015)
    assert result.nedc_h.phases_g_km["udc"] == pytest.approx(truth.phases_g_km["udc"], rel=0.025)
    assert result.nedc_h.phases_g_km["eudc"] == pytest.approx(truth.phases_g_km["eudc"], rel=0.015)
    parameters = result.calibrations["wltp_h"].parameters
    assert parameters["idle_speed_rpm"] == pytest.approx(diesel_model.idle.hot_idle_rpm, abs=10.0)
    assert parameters["electric_load_a"] == pytest.approx(diesel_model.electrics.load_current_a, abs=0.5)
    assert parameters["start_stop_delay_s"] == diesel_model.start_stop.stop_delay_s
    assert parameters["thermal_k_heat_k_per_kj"] == pytest.approx(diesel_model.thermal.k_heat_k_per_kj, rel=0.1)


def test_the_state_loop_warms_the_coolant_with_the_waste_heat_of_its_own_fuel(diesel_model, wltc_conditions):
    """The per-second loop evaluates fuel from precomputed series; with a recuperating alternator (which
    decides whether the engine is fired while braking) they must still give the heat of the final fuel."""
    electrics = replace(diesel_model.electrics, running_current_a=0.0, recuperation_current_a=80.0,
                        has_energy_recuperation=True)
    model = replace(diesel_model, electrics=electrics)
    series = simulate(model, wltc_conditions).series
    fuel_power_kw = series["fuel_g_s"] * model.engine_map.lower_heating_value_kj_kg / 1000.0
    heat = np.where(
        series["engine_on"],
        heat_input_kw(fuel_power_kw, series["engine_power_kw"], model.thermal.brake_power_weight),
        0.0,
    )
    balance = coolant_temperature_open_loop_c(
        heat, wltc_conditions.initial_temperature_c, wltc_conditions.initial_temperature_c, model.thermal
    )
    warming = balance < model.thermal.thermostat_c - 2.0
    assert warming.sum() > 300
    np.testing.assert_allclose(series["coolant_temperature_c"][warming], balance[warming], atol=0.3)


@pytest.fixture(scope="module")
def converter_runs(diesel_model, nedc_conditions):
    """The same car as an automatic on the NEDC automatic trace: with a torque converter and with a locked coupling."""
    cycle = nedc("automatic")
    conditions = replace(nedc_conditions, times_s=cycle.times_s, velocity_kmh=cycle.velocity_kmh, gears=None)
    converter = SlipModel(kind="torque_converter", c0_rpm=150.0, c_power_rpm_per_kw=8.0, c_accel_rpm_per_ms2=100.0)
    with_converter = simulate(replace(diesel_model, slip=converter), conditions)
    locked = simulate(replace(diesel_model, slip=SlipModel(kind="none")), conditions)
    return with_converter, locked


def test_torque_converter_slips_below_lockup_only(diesel_model, converter_runs):
    with_converter, locked = converter_runs
    series = with_converter.series
    np.testing.assert_array_equal(series["gear"], locked.series["gear"])
    velocity = series["velocity_kmh"]
    acceleration = acceleration_ms2(series["times_s"], velocity)
    gearbox_rpm = velocity * diesel_model.speed_velocity_ratios[series["gear"]]
    idle_rpm = diesel_model.idle.idle_speed_rpm(series["coolant_temperature_c"])
    running = series["engine_on"] & (velocity > 0.0)
    assert np.all(series["engine_speed_rpm"][running] >= np.maximum(gearbox_rpm[running], idle_rpm[running]) - 1e-9)
    slipping = running & (velocity < LOCKUP_VELOCITY_KMH) & (gearbox_rpm > idle_rpm)
    assert np.all(series["engine_speed_rpm"][slipping] >= gearbox_rpm[slipping] + 150.0 - 1e-9)
    locked_up = running & (velocity >= LOCKUP_VELOCITY_KMH) & (acceleration <= 0.3) & (gearbox_rpm > idle_rpm)
    assert locked_up.sum() > 100
    np.testing.assert_allclose(series["engine_speed_rpm"][locked_up], gearbox_rpm[locked_up], rtol=1e-12)


def test_torque_converter_losses_cost_co2(converter_runs):
    with_converter, locked = converter_runs
    assert with_converter.co2_g_km > locked.co2_g_km * 1.01
    # Locked above 48 km/h, the EUDC differs far less than the urban part.
    udc_increase = with_converter.phases_g_km["udc"] / locked.phases_g_km["udc"]
    eudc_increase = with_converter.phases_g_km["eudc"] / locked.phases_g_km["eudc"]
    assert udc_increase > eudc_increase
