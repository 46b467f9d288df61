"""The fuel map's shape family chosen by the bags of a family's tests, on real input files with a known NEDC:
the official tool's vehicles without their load signal take its map; a dev-generator family keeps the blend even
where one of its tests alone would have taken the official map (one engine in both)."""

from __future__ import annotations

import json
from pathlib import Path

from app.inputs import load_input_path
from simcore.calibrate.co2 import SHAPE_FAMILY_CHI2_95
from simcore.calibrate.vehicle import calibrate_vehicle
from simcore.correlate import correlate

SHARED_DATA = Path(__file__).resolve().parents[3] / "shared" / "data"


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
