"""The official demo and the dev cases read and validate; round trips are lossless; reading is fast."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.inputs import InputErrors, demo_path, load_input, load_input_path
from app.inputs.jsonform import example_case
from tests.app.inputs.conftest import DEV_CASES


def test_demo_validates_in_declaration_mode_with_defaults_announced():
    validated = load_input_path(demo_path(), mode="declaration")
    assert validated.source_format == "xlsx" and validated.family_id is None
    case = validated.case
    assert case.fuel.fuel_type == "diesel" and case.engine.capacity_cc == 2433
    assert case.drivetrain.gear_ratios == [] and case.engine.full_load_speeds_rpm == []
    assert case.technologies.has_selective_catalytic_reduction is True  # id with a trailing space
    assert case.wltp_h.series.times_s.size == 1801 and case.wltp_l.series.engine_load_pct is not None
    assert case.nedc_h.declared_co2_g_km == pytest.approx(160.5784481)
    assert case.wltp_h.road_load.test_mass_kg == 1815 and case.nedc_l.road_load.test_mass_kg == 1378
    assert case.wltp_h.n_dyno_axes == 2  # the ALL column reaches the WLTP tests only
    codes = {(warning.code, warning.loc.split(" (")[-1].rstrip(")")) for warning in validated.warnings}
    assert ("default_applied", "fuel.lower_heating_value_kj_kg") in codes
    assert ("identified", "drivetrain.gear_ratios") in codes
    combined = [w for w in validated.warnings if w.code == "combined_co2"]
    assert combined and combined[0].value == pytest.approx(-6.9, abs=0.1)  # the file's 164 vs its bags


def test_demo_fails_ta_mode_with_exactly_the_missing_family_id():
    with pytest.raises(InputErrors) as raised:
        load_input_path(demo_path(), mode="ta")
    errors = raised.value.errors
    assert len(errors) == 1
    assert errors[0].rule == "ta_required" and "vehicle_family_id" in errors[0].loc


def test_demo_with_family_id_validates_in_ta_mode():
    validated = load_input_path(demo_path(ta=True), mode="ta")
    assert validated.family_id == "IP-10-AAA-2017-0000"
    assert validated.case.engineering is None


@pytest.mark.parametrize("path", DEV_CASES, ids=lambda path: path.parent.name)
def test_every_dev_case_validates_in_declaration_and_ta_mode(path):
    for mode in ("declaration", "ta"):
        validated = load_input_path(path, mode=mode)
        assert validated.family_id.startswith("IP-10-AAA-2017-")
        assert not [w for w in validated.warnings if w.code in ("time_shift", "bag_co2_fuel", "current_sign")]
    reference = np.genfromtxt(path.parent / "wltp_h.csv", delimiter=",", names=True)
    series = validated.case.wltp_h.series
    assert np.array_equal(series.engine_speed_rpm, reference["engine_speeds_out"])
    assert np.array_equal(series.battery_current_a, reference["service_battery_currents"])
    truth = json.loads((path.parent / "case.json").read_text())
    assert validated.case.nedc_h.road_load.f0_n == truth["cycles"]["NEDC-H"]["f0"]
    assert validated.case.engine.full_load_powers_kw == truth["all_cycles"]["full_load_powers"]


@pytest.mark.parametrize(
    "path,mode", [(demo_path(), "declaration"), (demo_path(ta=True), "ta"), (DEV_CASES[1], "ta")]
)
def test_round_trip_xlsx_model_json_model_is_lossless(path, mode):
    from_xlsx = load_input_path(path, mode=mode)
    canonical = from_xlsx.canonical_json()
    from_json = load_input(canonical, mode=mode)
    assert from_json.source_format == "json"
    assert from_json.canonical_json() == canonical
    for name in type(from_xlsx.case.wltp_h.series).model_fields:
        left, right = getattr(from_xlsx.case.wltp_h.series, name), getattr(from_json.case.wltp_h.series, name)
        assert (left is None and right is None) or np.array_equal(left, right)
    assert from_json.case.model_dump(
        exclude={"wltp_h", "wltp_l", "nedc_h", "nedc_l"}
    ) == from_xlsx.case.model_dump(exclude={"wltp_h", "wltp_l", "nedc_h", "nedc_l"})
    assert from_json.sha256() != from_xlsx.sha256()  # the hash is of the raw bytes as received


def test_canonical_json_is_deterministic():
    first = load_input_path(demo_path()).canonical_json()
    assert first == load_input_path(demo_path()).canonical_json()
    assert b" " not in first[:200] and first.startswith(b'{"drivetrain"')


def test_to_simcore_builds_the_correlation_case_with_defaults():
    case = load_input_path(demo_path()).to_simcore()
    assert case.vehicle.fuel.lower_heating_value_kj_kg == 43100  # diesel table value
    assert case.vehicle.engine.ignition_type == "compression"
    assert case.vehicle.electrics.alternator_nominal_voltage_v == 12
    assert case.wltp_h.road_load.n_dyno_axes == 2 and case.nedc_h.n_dyno_axes == 1
    assert case.wltp_h.initial_temperature_c == 23.0
    assert case.nedc_l_declared_g_km == pytest.approx(144.7859171)
    assert case.wltp_h.bag_co2_g_km["extra_high"] == pytest.approx(188.6159577851496)


@pytest.mark.parametrize("velocity_range,expected_kmh", [("110", 110.0), (">150", None), (None, None)])
def test_the_declared_maximum_speed_reaches_the_model(velocity_range, expected_kmh):
    """It picks the self-check's WLTC class (3a below 120 km/h); the open-ended range means 3b."""
    case = example_case()
    case["wltp_h"]["maximum_velocity_range"] = velocity_range
    measurement = load_input(json.dumps(case).encode(), mode="declaration").to_simcore().wltp_h
    assert measurement.maximum_velocity_kmh == expected_kmh
