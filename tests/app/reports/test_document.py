"""The result document of a real correlation of the shipped demo, and ``co2ta run``."""

from __future__ import annotations

import json
import math

import orjson
import pytest
from click.testing import CliRunner

from app.canonical import PlainJSON, large_canonical_json
from app.cli import main
from app.correlation import run_correlation
from app.inputs import demo_path, load_input_path
from app.reports.document import CUMULATIVE_SERIES, plot_series
from tests.app.inputs.conftest import DEV_CASES


@pytest.fixture(scope="module")
def demo_document() -> dict:
    return run_correlation(load_input_path(demo_path(ta=True), mode="ta"))


def test_document_carries_the_cycles_and_deviations(demo_document):
    document = demo_document
    assert document["mode"] == "ta" and document["engineering"] is False
    assert document["family_id"] == "IP-10-AAA-2017-0000"
    assert document["model_version"]
    for name in ("nedc_h", "nedc_l"):
        cycle = document[name]
        assert set(cycle["phases_g_km"]) == {"udc", "eudc"} and cycle["co2_g_km"] > 0
        assert cycle["declared_g_km"] > 0
        expected = (cycle["co2_g_km"] / cycle["declared_g_km"] - 1) * 100
        assert document["deviation_pct"][name] == pytest.approx(expected)
    wltp = document["wltp_h"]
    assert set(wltp["phases_g_km"]) == {"low", "medium", "high", "extra_high"}
    assert wltp["measured_g_km"] == pytest.approx(176.09, abs=0.05)  # the file's bags, distance-weighted
    assert document["wltp_m"] is None


def test_document_has_calibration_quality_and_plot_series(demo_document):
    calibration = demo_document["calibration"]["wltp_h"]
    assert calibration["parameters"] and calibration["quality"]
    assert set(calibration["quality"][0]) == {"submodel", "metric", "value", "limit", "passed", "detail"}
    series = demo_document["series"]
    for name in (
        "engine_speed_measured_rpm",
        "engine_speed_simulated_rpm",
        "coolant_measured_c",
        "coolant_simulated_c",
        "co2_simulated_g_s",
    ):
        assert len(series["wltp_h"][name]) == 1801
    assert len(series["nedc_h"]["co2_g_s"]) == 1181


def test_cumulative_co2_is_derived_for_plots_not_stored(demo_document):
    assert not any(name in signals for signals in demo_document["series"].values() for name in CUMULATIVE_SERIES)
    plotted = plot_series(demo_document)
    total_g = demo_document["nedc_h"]["co2_g_km"] * demo_document["nedc_h"]["distance_km"]
    assert len(plotted["nedc_h"]["co2_cumulative_g"]) == 1181
    assert plotted["nedc_h"]["co2_cumulative_g"][-1] == pytest.approx(total_g, rel=0.01)
    wltp = plotted["wltp_h"]
    assert wltp["co2_cumulative_identified_g"][-1] == pytest.approx(wltp["co2_cumulative_simulated_g"][-1], rel=0.05)
    assert wltp["co2_cumulative_simulated_g"][0] == 0 and len(wltp["co2_cumulative_simulated_g"]) == 1801
    schema_1 = {"series": {"nedc_h": {"times_s": [0, 1, 2], "co2_g_s": [1.0, None, 1.0], "co2_cumulative_g": [0, 9, 9]}}}
    assert plot_series(schema_1)["nedc_h"]["co2_cumulative_g"] == [0, 9, 9]  # stored before: kept
    with_gap = {"series": {"nedc_h": {"times_s": [0, 1, 2, 3], "co2_g_s": [1.0, 3.0, None, 1.0]}}}
    assert plot_series(with_gap)["nedc_h"]["co2_cumulative_g"] == [0, 2.0, None, None]


def test_plot_series_keep_the_resolution_a_plot_needs_and_no_more(demo_document):
    """The document is stored, hashed and served with every result: its series are rounded per unit."""
    wltp = demo_document["series"]["wltp_h"]
    assert all(type(value) is int for value in wltp["times_s"] + wltp["engine_speed_simulated_rpm"])
    assert all(value == round(value, 2) for value in wltp["coolant_simulated_c"])
    assert all(type(value) is int for value in demo_document["series"]["nedc_h"]["gear"])
    assert len(json.dumps(demo_document)) < 255_000


def _plain_types(value, where="document") -> list[str]:
    """Where ``value`` holds anything but str, bool, int, finite float, None, list and dict (exact types)."""
    if type(value) in (dict, PlainJSON):
        return [problem for key, item in value.items() for problem in _plain_types(item, f"{where}.{key}")]
    if type(value) is list:
        return [problem for index, item in enumerate(value) for problem in _plain_types(item, f"{where}[{index}]")]
    if type(value) is float and not math.isfinite(value):
        return [f"{where} = {value}"]
    return [] if type(value) in (str, bool, int, float, type(None)) else [f"{where}: {type(value).__name__}"]


@pytest.mark.parametrize("path", [demo_path(ta=True), DEV_CASES[0]], ids=["demo", "dev-case"])
def test_document_is_plain_json_as_its_type_says(path):
    """``record_result`` stores a ``PlainJSON`` document without reading its bytes back."""
    document = run_correlation(load_input_path(path, mode="engineering"))
    assert isinstance(document, PlainJSON)
    assert _plain_types(document) == []
    assert orjson.loads(large_canonical_json(document)) == document


def test_document_is_plain_json_with_input_warnings(demo_document):
    text = json.dumps(demo_document, allow_nan=False)
    assert json.loads(text)["family_id"] == "IP-10-AAA-2017-0000"
    codes = {warning["code"] for warning in demo_document["warnings"]}
    assert {"default_applied", "identified"} <= codes


def test_engineering_results_are_marked():
    document = run_correlation(load_input_path(DEV_CASES[0], mode="engineering"))
    assert document["engineering"] is True and document["mode"] == "engineering"


def test_run_command_prints_the_document_and_a_summary(tmp_path):
    runner = CliRunner()
    report = tmp_path / "report.xlsx"
    outcome = runner.invoke(
        main, ["run", str(demo_path(ta=True)), "--mode", "ta", "--json", "--report", str(report)]
    )
    assert outcome.exit_code == 0, outcome.output
    assert json.loads(outcome.output)["nedc_h"]["co2_g_km"] > 0
    assert report.read_bytes().startswith(b"PK")
    outcome = runner.invoke(main, ["run", str(DEV_CASES[2])])
    assert outcome.exit_code == 0, outcome.output
    assert "NEDC-H: predicted" in outcome.output and "declared" in outcome.output
    outcome = runner.invoke(main, ["run", str(demo_path()), "--mode", "ta"])
    assert outcome.exit_code == 2


def _with_extra_cycle(document: dict) -> bytes:
    from simcore import cycles

    wltc = cycles.wltc("3b")
    extra = {
        "name": "WLTC 3b at 14 °C",
        "road_load": document["nedc_h"]["road_load"],
        "times_s": wltc.times_s.tolist(),
        "velocity_kmh": wltc.velocity_kmh.tolist(),
        "phase_names": list(wltc.phase_names),
        "phase_bounds_s": list(wltc.phase_bounds_s),
        "initial_temperature_c": 14.0,
        "initial_state_of_charge_pct": 90.0,
    }
    return json.dumps({**document, "engineering": {"extra_cycles": [extra]}}).encode()


def test_engineering_mode_simulates_another_cycle_and_ta_refuses_it():
    from app.inputs import InputErrors, load_input

    data = _with_extra_cycle(json.loads(load_input_path(DEV_CASES[0]).canonical_json()))
    document = run_correlation(load_input(data, mode="engineering"))
    assert document["engineering"] is True
    assert document["extra_cycles"][0]["name"] == "WLTC 3b at 14 °C"
    assert document["extra_cycles"][0]["co2_g_km"] > 0
    with pytest.raises(InputErrors) as raised:
        load_input(data, mode="ta")
    assert [error.rule for error in raised.value.errors] == ["ta_whitelist"]
    assert "extra_cycles" in raised.value.errors[0].loc
