"""The dev vehicles with a textbook engine-load column: the column written into the case's own workbook, read back by
the input layer as the engine load, in the form asked for."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers.shared_data import SHARED_DATA

from app.benchmarks.dev_load_columns import load_column, textbook_fuel_and_power, write_case
from app.inputs import load_input_path

DEV = SHARED_DATA / "dev-cases" / "case-006"


def _series(csv: str) -> np.ndarray:
    return np.genfromtxt(DEV / csv, delimiter=",", names=True)


def test_the_column_is_written_into_the_workbook_and_read_back_as_the_engine_load(tmp_path):
    assert write_case(DEV, tmp_path, ("torque",)) == "case-006"
    assert (tmp_path / "torque" / "case-006" / "truth.json").read_text() == (DEV / "truth.json").read_text()
    case = load_input_path(tmp_path / "torque" / "case-006" / "case.xlsx", mode="engineering").to_simcore()
    scalars = json.loads((DEV / "case.json").read_text())
    series = _series("wltp_l.csv")
    fuel, power = textbook_fuel_and_power(series["velocities"], series["engine_speeds_out"],
                                          series["engine_coolant_temperatures"], scalars["cycles"]["WLTP-L"],
                                          scalars["all_cycles"])
    expected = load_column("torque", fuel, power, series["engine_speeds_out"], scalars["all_cycles"])
    assert case.wltp_l.engine_load_pct == pytest.approx(expected, abs=1e-9)
    assert not (tmp_path / "fuel-rate").exists()


def test_the_textbook_engine_burns_nothing_off_or_on_overrun_and_idles_on_its_friction():
    scalars = json.loads((DEV / "case.json").read_text())
    series = _series("wltp_h.csv")
    speed = series["engine_speeds_out"]
    fuel, power = textbook_fuel_and_power(series["velocities"], speed, series["engine_coolant_temperatures"],
                                          scalars["cycles"]["WLTP-H"], scalars["all_cycles"])
    assert np.all(fuel[speed <= 300.0] == 0.0) and np.all(fuel >= 0.0)
    overrun = (power < -5.0) & (speed > scalars["all_cycles"]["idle_engine_speed_median"] + 300.0)
    assert overrun.any() and np.all(fuel[overrun] == 0.0)
    idle = (series["velocities"] == 0.0) & (speed > 300.0)
    assert 0.05 < np.median(fuel[idle]) < 0.5  # g/s: a 2.2-litre diesel's idle
    shares = {form: load_column(form, fuel, power, speed, scalars["all_cycles"]) for form in
              ("fuel-rate", "per-revolution", "full-load-share")}
    assert all(column.max() == pytest.approx(100.0) and column.min() == 0.0 for column in shares.values())


def test_an_unknown_form_is_refused():
    with pytest.raises(ValueError, match="form 'percent'"):
        load_column("percent", np.ones(3), np.ones(3), np.full(3, 1000.0), {"full_load_speeds": [800, 4000],
                                                                            "full_load_powers": [10, 100],
                                                                            "engine_capacity": 2000})
