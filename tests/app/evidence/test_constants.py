"""``co2ta constants``: the fitted constants' table and their choice with one set left out, on a small copy of
two shared sets (a dev case and the official demo vehicles with their three load-column kinds)."""

from __future__ import annotations

import shutil

import pytest
from helpers.shared_data import SHARED_DATA

from app.evidence.constants import KNOWN_COLUMN_FORMS, format_tables, run_grid, threshold_table, weight_table


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("sets")
    shutil.copytree(SHARED_DATA / "dev-cases" / "case-002", root / "dev-cases" / "case-002")
    for case_set in KNOWN_COLUMN_FORMS:
        shutil.copytree(SHARED_DATA / case_set / "jrc-demo-0", root / case_set / "jrc-demo-0")
    return run_grid(root, workers=2)


def test_each_set_left_out_gets_a_weight_chosen_without_it(runs):
    rows = {row["left_out"]: row for row in weight_table(runs)}
    assert set(rows) == {"dev-cases", *KNOWN_COLUMN_FORMS}
    assert rows["dev-cases"]["n"] == 2 and all(row["n"] == 1 for name, row in rows.items() if name != "dev-cases")


def test_the_load_thresholds_from_the_other_sets_sort_each_left_out_sets_readings(runs):
    rows = threshold_table(runs)
    assert {row["left_out"] for row in rows} == set(KNOWN_COLUMN_FORMS)
    assert all(row["sorts_left_out_right"] for row in rows), rows


def test_the_printed_table_lists_every_fitted_constant(runs):
    text = format_tables(runs)
    for name in ("OFFICIAL_SHAPE_WEIGHT", "SHAPE_PRIOR_SIGMA", "MIN_LOAD_SIGNAL_R2", "IDLE_AGREEMENT_RATIO",
                 "LOCKED_SLIP_SHARE", "MIN_TIMES_IN_GEAR_S", "STRUCTURAL_ERROR_PCT", "CONTINUITY_CURVATURE_SIGMA",
                 "MIN_IDLE_SAMPLES", "MIN_FUEL_CUT_SAMPLES"):
        assert name in text


def test_a_wrong_reading_the_idle_rejects_does_not_bind_the_r2_threshold():
    """The idle threshold comes first; the R² one is the midpoint between the right readings and the wrong ones the
    idle lets through, so a wrong reading of high R² that the idle rejects asks nothing of it."""
    from app.evidence.constants import CaseRun

    def run(case_set, readings):
        return CaseRun(case_set, "jrc-demo-0", 0.2, (0.0,), readings)

    physics, per_revolution, torque = KNOWN_COLUMN_FORMS
    runs = [
        run(physics, {"fuel_rate": (0.999, 1.0), "fuel_per_revolution": (0.97, 0.5), "full_load_fuel_share": (0.96, 0.25)}),
        run(per_revolution, {"fuel_rate": (0.96, 1.75), "fuel_per_revolution": (0.998, 1.2),
                             "full_load_fuel_share": (0.997, 0.45)}),
        run(torque, {"fuel_rate": (0.97, 0.3), "fuel_per_revolution": (0.99, 1.1), "full_load_fuel_share": (0.98, 0.1)}),
    ]
    rows = {row["left_out"]: row for row in threshold_table(runs)}
    # without the torque set, no wrong reading passes the others' idle: the R² is not bound
    assert rows[torque]["r2_threshold"] is None
    # without the physics set, the idle threshold lies between 1.2 (right) and 1.1 (wrong): the torque column read
    # per revolution passes it and binds the R²
    assert rows[physics]["r2_threshold"] == pytest.approx(0.5 * (0.99 + 0.998))
