"""An engine-load column that agrees with its WLTP test is still left out where the NEDC it predicts lies outside
the 95 % interval of the bags' own prediction: real workbooks, the textbook columns of
``app.benchmarks.dev_load_columns`` and the shared official vehicles."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
from helpers.shared_data import SHARED_DATA

from app.benchmarks.dev_load_columns import load_column, textbook_fuel_and_power
from app.inputs import load_input_path
from simcore.calibrate.co2 import MIN_LOAD_SIGNAL_R2
from simcore.correlate import correlate, load_signal_contradiction
from simcore.types import CycleResult, CycleUncertainty


def _case(path: Path):
    return load_input_path(path, mode="engineering").to_simcore()


def _with_textbook_column(case, folder: Path, form: str):
    scalars = json.loads((folder / "case.json").read_text())
    tests = {}
    for name, sheet in (("wltp_h", "WLTP-H"), ("wltp_l", "WLTP-L")):
        test = getattr(case, name)
        fuel, power = textbook_fuel_and_power(test.velocity_kmh, test.engine_speed_rpm, test.coolant_temperature_c,
                                              scalars["cycles"][sheet], scalars["all_cycles"])
        column = load_column(form, fuel, power, test.engine_speed_rpm, scalars["all_cycles"])
        tests[name] = replace(test, engine_load_pct=column)
    return replace(case, **tests)


def test_a_column_read_in_a_form_not_its_own_is_left_out_by_the_nedc_it_predicts():
    """case-006's textbook calculated load over the full-load charge reads per revolution at R² 0.996 with its idle
    within the limit, and took the NEDC 5 % low; the bags' own prediction and its interval set it aside."""
    folder = SHARED_DATA / "dev-cases" / "case-006"
    without = correlate(_case(folder / "case.xlsx"))
    result = correlate(_with_textbook_column(_case(folder / "case.xlsx"), folder, "full-load-share"))
    for wltp, nedc in (("wltp_h", "nedc_h"), ("wltp_l", "nedc_l")):
        report = result.calibrations[wltp]
        assert report.parameters["co2_load_signal_r2_fuel_per_revolution"] >= MIN_LOAD_SIGNAL_R2  # it agreed
        assert not report.load_signal_used
        assert "contradicts the bags" in report.load_signal_note
        assert f"{wltp}: {report.load_signal_note}" in result.warnings
        assert getattr(result, nedc).co2_g_km == getattr(without, nedc).co2_g_km
        assert getattr(result, nedc).uncertainty.calibration_state.load_signal_left_out


def test_a_right_column_moves_the_nedc_within_the_bags_interval_and_is_kept():
    with_column = correlate(_case(SHARED_DATA / "load-signal-cases" / "per-revolution" / "jrc-demo-0" / "case.xlsx"))
    without = correlate(_case(SHARED_DATA / "load-signal-cases" / "none" / "jrc-demo-0" / "case.xlsx"))
    assert with_column.calibrations["wltp_h"].load_signal_used
    assert with_column.nedc_h.co2_g_km != without.nedc_h.co2_g_km
    assert not [warning for warning in with_column.warnings if "contradicts the bags" in warning]


def _cycle(co2_g_km: float, interval: tuple[float, float] | None = None) -> CycleResult:
    uncertainty = None if interval is None else CycleUncertainty(interval, 1.0, {}, 1.0)
    return CycleResult("nedc_h", co2_g_km, {}, 11.0, {}, uncertainty=uncertainty)


@pytest.mark.parametrize("with_signal_g_km", [95.0, 100.0, 105.0])
def test_a_column_inside_the_bags_interval_bounds_included_is_no_contradiction(with_signal_g_km):
    assert load_signal_contradiction("nedc_h", "fuel_rate", _cycle(with_signal_g_km), _cycle(100.0, (95.0, 105.0))) == ""


def test_a_contradiction_names_the_form_both_predictions_the_move_and_the_interval():
    note = load_signal_contradiction("nedc_l", "fuel_per_revolution", _cycle(90.0), _cycle(100.0, (95.0, 105.0)))
    assert "as fuel per revolution" in note and "NEDC-L to 90.0 g/km" in note
    assert "-10.00 %" in note and "100.0 g/km" in note and "(95.0-105.0 g/km)" in note
