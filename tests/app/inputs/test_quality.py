"""Data-quality checks, each shown by mutating dev case 001 (JSON form) the way real files go wrong."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.inputs import InputErrors, load_input
from app.inputs.quality import _robust_mean, velocity_shift_s
from simcore import cycles
from tests.app.inputs.conftest import mutated_json


def outcome(document: dict, mutate):
    """(errors, warnings) of the mutated document."""
    try:
        validated = load_input(mutated_json(document, mutate))
    except InputErrors as raised:
        return raised.errors, []
    return [], list(validated.warnings)


def series_update(name: str, change):
    def mutate(document):
        series = document["wltp_h"]["series"]
        series[name] = change(np.array(series[name])).tolist()
    return mutate


def found(items, field: str, code: str):
    hits = [item for item in items if field in item.loc and getattr(item, "code", getattr(item, "rule", None)) == code]
    assert hits, f"nothing for {field}/{code} in {[(i.loc, getattr(i, 'code', getattr(i, 'rule', None))) for i in items]}"
    return hits[0]


def test_unmodified_dev_case_has_no_quality_findings(dev_case_json):
    errors, warnings = outcome(dev_case_json, lambda d: None)
    assert not errors
    assert not [w for w in warnings if w.code not in ("default_applied", "identified", "unused_input", "missing_series")]


@pytest.mark.parametrize("shift,is_error", [(5, True), (-4, True), (2, False)])
def test_obd_velocity_time_shift_is_estimated(dev_case_json, shift, is_error):
    errors, warnings = outcome(dev_case_json, series_update("obd_velocity_kmh", lambda v: np.roll(v, shift)))
    if is_error:
        assert found(errors, "wltp_h.series.obd_velocity_kmh", "time_shift").value == shift
    else:
        assert found(warnings, "wltp_h.series.obd_velocity_kmh", "time_shift").value == shift


@pytest.mark.parametrize("shift,is_error", [(4, True), (-1, False)])
def test_engine_speed_time_shift_is_estimated(dev_case_json, shift, is_error):
    errors, warnings = outcome(dev_case_json, series_update("engine_speed_rpm", lambda n: np.roll(n, shift)))
    if is_error:
        assert found(errors, "wltp_h.series.engine_speed_rpm", "time_shift").value == shift
    else:
        assert found(warnings, "wltp_h.series.engine_speed_rpm", "time_shift").value == shift


def test_coolant_in_kelvin_is_an_error(dev_case_json):
    errors, _ = outcome(dev_case_json, series_update("coolant_temperature_c", lambda t: t + 273.15))
    assert found(errors, "coolant_temperature_c", "unit_kelvin").value > 290


def test_velocity_in_metres_per_second_is_an_error(dev_case_json):
    def to_mps(document):
        for name in ("velocity_kmh", "obd_velocity_kmh"):
            series_update(name, lambda v: v / 3.6)(document)
    errors, _ = outcome(dev_case_json, to_mps)
    assert found(errors, "wltp_h.series.velocity_kmh", "unit_mps").value == pytest.approx(100 / 3.6, abs=2)
    found(errors, "wltp_h.series.obd_velocity_kmh", "unit_mps")


def test_alternator_current_with_the_wrong_sign_is_an_error(dev_case_json):
    errors, _ = outcome(dev_case_json, series_update("alternator_current_a", lambda a: -a))
    assert found(errors, "alternator_current_a", "current_sign").value > 1


def test_battery_current_with_the_wrong_sign_is_an_error(dev_case_json):
    errors, _ = outcome(dev_case_json, series_update("battery_current_a", lambda b: -b))
    assert found(errors, "battery_current_a", "current_sign").value > 0.3


def test_flat_signals_are_errors(dev_case_json):
    errors, _ = outcome(dev_case_json, series_update("engine_speed_rpm", lambda n: np.full_like(n, 800.0)))
    found(errors, "engine_speed_rpm", "flat_signal")
    errors, _ = outcome(dev_case_json, series_update("coolant_temperature_c", lambda t: np.full_like(t, 23.0)))
    found(errors, "coolant_temperature_c", "flat_signal")


@pytest.mark.parametrize(("name", "value"), [("obd_velocity_kmh", 0.0), ("engine_speed_rpm", 800.0), ("velocity_kmh", 0.0)])
def test_a_flat_signal_is_named_flat_not_shifted(dev_case_json, name, value, recwarn):
    """A flat signal has no lag to estimate nor distance to weigh the bags with: one error says it is flat, none
    reports a time shift of the search's limit, and no numpy warning leaks from a division by no distance."""
    errors, _ = outcome(dev_case_json, series_update(name, lambda v: np.full_like(v, value)))
    assert [(error.loc, error.rule) for error in errors if name in error.loc] == [(f"wltp_h.series.{name}", "flat_signal")]
    assert not [warning for warning in recwarn if issubclass(warning.category, RuntimeWarning)]


def test_engine_speed_stuck_while_driving_is_a_warning(dev_case_json):
    def freeze(speeds):
        speeds[1500:1560] = speeds[1500]
        return speeds
    _, warnings = outcome(dev_case_json, series_update("engine_speed_rpm", freeze))
    assert found(warnings, "engine_speed_rpm", "stuck_signal").value >= 30


def test_bag_co2_inconsistent_with_the_fuel_consumption(dev_case_json):
    targets = dev_case_json["wltp_h"]["targets"]
    errors, _ = outcome(dev_case_json, lambda d: d["wltp_h"]["targets"].update(
        fuel_consumption_l_100km=targets["fuel_consumption_l_100km"] * 1.5))
    assert found(errors, "fuel_consumption_l_100km", "bag_co2_fuel").value == pytest.approx(50, abs=1)
    _, warnings = outcome(dev_case_json, lambda d: d["wltp_h"]["targets"].update(
        fuel_consumption_l_100km=targets["fuel_consumption_l_100km"] * 1.1))
    assert found(warnings, "fuel_consumption_l_100km", "bag_co2_fuel").value == pytest.approx(10, abs=1)


def test_combined_value_inconsistent_with_the_bags(dev_case_json):
    targets = dev_case_json["wltp_h"]["targets"]
    _, warnings = outcome(dev_case_json, lambda d: d["wltp_h"]["targets"].update(
        co2_emission_value_g_km=targets["co2_emission_value_g_km"] * 1.05))
    assert found(warnings, "co2_emission_value_g_km", "combined_co2").value == pytest.approx(5, abs=0.3)


def test_bag_phase_distance_off_the_cycle_is_a_warning(dev_case_json):
    def slow_extra_high(velocity):
        velocity[1478:] *= 0.8
        return velocity
    _, warnings = outcome(dev_case_json, series_update("velocity_kmh", slow_extra_high))
    assert found(warnings, "bag_co2_g_km.extra_high", "phase_distance").value == pytest.approx(-20, abs=1)


@given(st.lists(st.floats(-500, 500), min_size=1, max_size=400), st.booleans())
def test_the_outlier_robust_mean_of_a_current_is_the_mean_between_its_5th_and_95th_percentiles(values, repeated):
    currents = np.round(values) if repeated else np.array(values)  # ties at the percentiles too
    low, high = np.percentile(currents, [5, 95])
    inside = currents[(currents >= low) & (currents <= high)]
    expected = inside.mean() if inside.size else currents.mean()  # [0, 1]: no value lies within 0.05 … 0.95
    assert _robust_mean(currents) == pytest.approx(expected, rel=1e-12, abs=1e-9)


def test_a_flat_velocity_has_no_lag_rather_than_the_searchs_limit():
    trace = np.asarray(cycles.wltc("3b").velocity_kmh[:600], dtype=float)
    assert velocity_shift_s(trace, np.concatenate((np.zeros(3), trace[:-3]))) == 3
    assert velocity_shift_s(trace, np.zeros_like(trace)) == 0
    assert velocity_shift_s(np.zeros_like(trace), trace) == 0
