"""The fuel map's shape family weighed by the bags of a family's tests, on real input files with a known NEDC:
the official tool's vehicles without their load signal take its map; a dev-generator family keeps the blend even
where one of its tests alone would have taken the official map (one engine in both); where the bags leave the shape
open, the NEDC is the mean of both shapes' predictions weighed by their posterior, so that bags within their noise
move it smoothly."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from helpers.shared_data import SHARED_DATA

from app.inputs import load_input_path
from simcore.calibrate.co2 import SHAPE_FAMILY_CHI2_95, shape_family_weights
from simcore.calibrate.vehicle import calibrate_vehicle, finish_calibration, prepare_family
from simcore.correlate import _predicted_nedc, correlate


def _case(folder: Path):
    return load_input_path(folder / "case.xlsx", mode="declaration").to_simcore()


def _error_pct(predicted: float, folder: Path, cycle: str) -> float:
    return (predicted / json.loads((folder / "truth.json").read_text())[cycle]["combined"] - 1.0) * 100.0


def test_an_official_tool_vehicle_without_its_load_signal_takes_the_official_map():
    folder = SHARED_DATA / "load-signal-cases" / "none" / "jrc-demo-0"
    result = correlate(_case(folder))
    report = result.calibrations["wltp_h"]
    assert report.parameters["co2_official_shape"] == 1.0 and report.parameters["co2_load_signal_used"] == 0.0
    assert report.parameters["co2_shape_evidence"] > SHAPE_FAMILY_CHI2_95
    # the blend predicted this NEDC at +1.78 % (simcore-0.4.4)
    assert abs(_error_pct(result.nedc_h.co2_g_km, folder, "nedc_h")) < 0.5


def test_bags_scattering_beyond_their_noise_weigh_less_in_the_choice():
    """jrc-demo-5's bags scatter about twice their stated variance around the better (official) fit: its
    evidence, 6.7 in the objective, counts for 3.5, short of the 95 % line, and the blend is kept."""
    folder = SHARED_DATA / "load-signal-cases" / "none" / "jrc-demo-5"
    report = correlate(_case(folder)).calibrations["wltp_h"]
    assert report.parameters["co2_official_shape"] == 0.0
    assert 0.0 < report.parameters["co2_shape_evidence"] < SHAPE_FAMILY_CHI2_95


def test_a_familys_tests_share_one_map_shape_decided_by_both():
    folder = SHARED_DATA / "dev-cases" / "case-019"
    case = _case(folder)
    _, alone = calibrate_vehicle(case.vehicle, case.wltp_h, "wltp_h")
    assert alone.parameters["co2_official_shape"] == 1.0  # WLTP-H's bags alone prefer the official map ...
    result = correlate(case)
    # ... WLTP-L's prefer the blend by more: the family's engine keeps the blend in both
    assert [result.calibrations[name].parameters["co2_official_shape"] for name in ("wltp_h", "wltp_l")] == [0.0, 0.0]
    assert abs(_error_pct(result.nedc_h.co2_g_km, folder, "nedc_h")) < 1.0  # taken alone: −5.57 %


def _bags_between(case, truth: dict, share: float):
    """``case`` with each WLTP bag moved ``share`` of the way from its measured value to the noise-free truth."""
    tests = {}
    for name in ("wltp_h", "wltp_l"):
        test = getattr(case, name)
        bags = {phase: value + share * (truth[name][phase] - value) for phase, value in test.bag_co2_g_km.items()}
        tests[name] = replace(test, bag_co2_g_km=bags)
    return replace(case, **tests)


def _family_predictions(case, wltp_name: str, nedc_name: str) -> dict[str, float]:
    prepared = prepare_family(case.vehicle, {wltp_name: getattr(case, wltp_name)})[wltp_name]
    return {family: _predicted_nedc(*finish_calibration(prepared, family, use_load_signal=False),
                                    getattr(case, nedc_name), nedc_name, None).co2_g_km
            for family in ("blended", "official")}


def test_the_nedc_weighs_both_map_shapes_by_their_posterior():
    """jrc-demo-5's bags favour the official map by 3.5, just short of the 95 % line: the posterior gives it 0.46,
    and the NEDC lies between the blend's +1.49 % and the official map's −0.66 %."""
    folder = SHARED_DATA / "load-signal-cases" / "none" / "jrc-demo-5"
    case = _case(folder)
    result = correlate(case)
    report = result.calibrations["wltp_h"]
    evidence = report.parameters["co2_shape_evidence"]
    weight = report.parameters["co2_official_shape_weight"]
    assert weight == pytest.approx(1.0 / (1.0 + math.exp(-(evidence - SHAPE_FAMILY_CHI2_95) / 2.0)))
    assert 0.3 < weight < 0.5
    assert shape_family_weights([evidence]) == pytest.approx({"blended": 1.0 - weight, "official": weight})
    families = _family_predictions(case, "wltp_h", "nedc_h")
    expected = (1.0 - weight) * families["blended"] + weight * families["official"]
    assert result.nedc_h.co2_g_km == pytest.approx(expected, rel=1e-9)
    assert abs(_error_pct(result.nedc_h.co2_g_km, folder, "nedc_h")) < 1.0
    low, high = result.nedc_h.uncertainty.interval_g_km
    assert low < result.nedc_h.co2_g_km < high
    series_g = np.trapezoid(result.nedc_h.series["co2_g_s"], result.nedc_h.series["times_s"])
    assert series_g / result.nedc_h.distance_km == pytest.approx(result.nedc_h.co2_g_km, rel=0.01)


def test_bags_within_their_noise_move_the_nedc_smoothly_across_the_map_shapes():
    """case-013's measured bags keep the blend (evidence −0.7), its noise-free bags, each within 0.4 % of them,
    choose the official map (12.6), whose NEDC-H is 4.7 % lower: a hard choice jumps by all of it at one point
    of the way between them, the posterior moves by a fraction at each step."""
    folder = SHARED_DATA / "dev-cases" / "case-013"
    case = _case(folder)
    truth = json.loads((folder / "truth.json").read_text())
    families = _family_predictions(case, "wltp_h", "nedc_h")
    gap = abs(families["official"] / families["blended"] - 1.0)
    assert gap > 0.04
    values = np.array([correlate(_bags_between(case, truth, share)).nedc_h.co2_g_km for share in np.linspace(0, 1, 11)])
    steps = np.abs(np.diff(values)) / values[:-1]
    assert values[0] > values[-1]
    assert steps.max() < 0.4 * gap
