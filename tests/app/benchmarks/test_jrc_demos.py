"""The JRC demo vehicles as validation cases: the truth and the load columns are built as the shared sets were
(checked against the shared copies of the same vehicles), from a wheel laid out as the official release's."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import openpyxl
import pytest
from helpers.shared_data import SHARED_DATA

from app.benchmarks.jrc_demos import (
    DEMO_PREFIX,
    LOAD_COLUMN,
    extract_demos,
    full_load_charge_bar,
    nedc_truth,
    sheet_columns,
    write_cases,
)

PHYSICS = SHARED_DATA / "co2mpas-physics-cases"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel with the release's layout holding two of its demos (the shared copies are byte for byte)."""
    path = tmp_path_factory.mktemp("wheel") / "co2mpas-1.5.5.post0-py2.py3-none-any.whl"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("co2mpas/__init__.py", "")
        for number in (9, 0):
            archive.write(PHYSICS / f"jrc-demo-{number}" / "case.xlsx", f"{DEMO_PREFIX}{number}.xlsx")
    return path


def test_the_demos_come_out_of_the_wheel_in_their_order(wheel, tmp_path):
    demos = extract_demos(wheel, tmp_path)
    assert [demo.name for demo in demos] == ["co2mpas_demo-0.xlsx", "co2mpas_demo-9.xlsx"]
    assert demos[0].read_bytes() == (PHYSICS / "jrc-demo-0" / "case.xlsx").read_bytes()


def test_a_wheel_without_demos_is_refused(tmp_path):
    empty = tmp_path / "empty.whl"
    with zipfile.ZipFile(empty, "w") as archive:
        archive.writestr("co2mpas/__init__.py", "")
    with pytest.raises(ValueError, match="no co2mpas/demos/co2mpas_demo-"):
        extract_demos(empty, tmp_path / "out")


def test_the_truth_is_the_shared_sets_and_none_where_the_declared_value_disagrees():
    shared = json.loads((PHYSICS / "jrc-demo-0" / "truth.json").read_text())["nedc_h"]
    truth = nedc_truth(openpyxl.load_workbook(PHYSICS / "jrc-demo-0" / "case.xlsx", read_only=True, data_only=True))
    assert truth["nedc_h"] == {phase: pytest.approx(value, rel=5e-4) for phase, value in shared.items()}
    edited = nedc_truth(openpyxl.load_workbook(PHYSICS / "jrc-demo-9" / "case.xlsx", read_only=True, data_only=True))
    assert "nedc_h" not in edited and edited["targets_in_file"]["nedc_h"]["declared_g_km"] == pytest.approx(145.9)


def _load_column(path: Path) -> np.ndarray:
    return sheet_columns(openpyxl.load_workbook(path, read_only=True, data_only=True)["WLTP-H"])[LOAD_COLUMN]


@pytest.mark.slow
def test_each_form_of_the_load_column_is_the_shared_sets(wheel, tmp_path):
    demo = extract_demos(wheel, tmp_path / "demos")[0]
    write_cases(demo, tmp_path)
    for form, shared in (("per-revolution", SHARED_DATA / "load-signal-cases" / "per-revolution"),
                         ("torque", SHARED_DATA / "load-signal-cases" / "torque"), ("fuel-rate", PHYSICS)):
        ours, theirs = _load_column(tmp_path / form / "jrc-demo-0" / "case.xlsx"), _load_column(shared / "jrc-demo-0" / "case.xlsx")
        np.testing.assert_allclose(ours, theirs, atol=1e-9, equal_nan=True)
    assert np.isnan(_load_column(tmp_path / "none" / "jrc-demo-0" / "case.xlsx")).all()
    assert json.loads((tmp_path / "torque" / "jrc-demo-0" / "truth.json").read_text())["nedc_h"]["combined"] == pytest.approx(
        json.loads((PHYSICS / "jrc-demo-0" / "truth.json").read_text())["nedc_h"]["combined"], rel=5e-4)


@pytest.mark.slow
def test_the_full_load_share_is_the_charge_per_stroke_over_the_full_load_charge_at_that_speed(wheel, tmp_path):
    """SAE J1979's calculated load: the per-revolution column divided, second by second, by the full-load charge at
    that speed, which rises with the T1 curve's torque (demo-0: 1911 cm³)."""
    demo = extract_demos(wheel, tmp_path / "demos")[0]
    write_cases(demo, tmp_path, ("per-revolution", "full-load-share"))
    per_revolution = _load_column(tmp_path / "per-revolution" / "jrc-demo-0" / "case.xlsx")
    share = _load_column(tmp_path / "full-load-share" / "jrc-demo-0" / "case.xlsx")
    series = sheet_columns(openpyxl.load_workbook(demo, read_only=True, data_only=True)["WLTP-H"])
    speed = series["engine_speeds_out"]
    workbook = openpyxl.load_workbook(demo, read_only=True)
    curve = [row[:2] for row in workbook["T1_map"].iter_rows(min_row=3, values_only=True) if isinstance(row[0], (int, float))]
    charge = full_load_charge_bar(speed, (np.array([c[0] for c in curve]), np.array([c[1] for c in curve])), 1911.0)
    running = per_revolution > 0.0
    ratio = share[running] * charge[running] / per_revolution[running]
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)
    assert np.nanmax(share) == pytest.approx(100.0)
    assert charge[running].max() / charge[running].min() > 1.5  # a normalisation that moves with the speed, not a constant
    assert (share[(per_revolution == 0.0)] == 0.0).all()  # the engine off
