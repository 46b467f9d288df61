"""``co2ta validate``: the accuracy table over case folders, run as a user runs it."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

SHARED_DEV_CASES = Path(__file__).resolve().parents[3] / "shared" / "data" / "dev-cases"
# A sanity bound, far wider than the accuracy targets (those are measured by `co2ta validate` and reported):
# a prediction this far off means the correlation chain is broken, not merely inaccurate.
SANITY_BOUND_PCT = 10.0


@pytest.fixture(scope="module")
def two_cases(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("cases")
    for name in ("case-002", "case-005"):
        shutil.copytree(SHARED_DEV_CASES / name, root / name)
    return root


def test_validate_prints_the_table_per_nedc_cycle_with_errors_against_truth(two_cases):
    completed = subprocess.run(
        [sys.executable, "-m", "app.cli", "validate", str(two_cases), "--json", "--workers", "2"],
        capture_output=True, text=True, timeout=300, check=True,
    )
    document = json.loads(completed.stdout)
    assert [c["case"] for c in document["cases"]] == ["case-002", "case-005"]
    for cycle in ("nedc_h", "nedc_l"):
        row = document["summary"][cycle]
        assert row["count"] == 2
        errors = []
        for case in document["cases"]:
            truth = json.loads((two_cases / case["case"] / "truth.json").read_text())[cycle]["combined"]
            expected = (case["predicted_g_km"][cycle] / truth - 1.0) * 100.0
            assert case["error_pct"][cycle] == pytest.approx(expected)
            assert abs(expected) < SANITY_BOUND_PCT
            errors.append(expected)
        assert row["mean_pct"] == pytest.approx(np.mean(errors))
        assert row["std_pct"] == pytest.approx(np.std(errors, ddof=1))
        assert row["within_4_pct"] == pytest.approx(100.0 * np.mean(np.abs(errors) <= 4.0))


def test_phase_errors_split_each_case_into_its_urban_and_extra_urban_part(two_cases):
    from app.validation import phase_summary, run_case

    outcomes = [run_case(two_cases / name) for name in ("case-002", "case-005")]
    for cycle in ("nedc_h", "nedc_l"):
        for phase in ("udc", "eudc"):
            errors = []
            for outcome in outcomes:
                truth = json.loads((two_cases / outcome.case / "truth.json").read_text())[cycle][phase]
                expected = (outcome.predicted_phases_g_km[cycle][phase] / truth - 1.0) * 100.0
                assert outcome.phase_error_pct(cycle, phase) == pytest.approx(expected)
                errors.append(expected)
            row = phase_summary(outcomes)[f"{cycle}.{phase}"]
            assert row["count"] == 2 and row["mean_pct"] == pytest.approx(np.mean(errors))
    # A case without phase truth has no phase error, and its cycle no phase row.
    bare = replace(outcomes[0], truth_phases_g_km={})
    assert bare.phase_error_pct("nedc_h", "udc") is None and phase_summary([bare]) == {}


def test_validate_on_a_folder_without_cases_is_a_clear_error(tmp_path):
    completed = subprocess.run(
        [sys.executable, "-m", "app.cli", "validate", str(tmp_path)], capture_output=True, text=True, timeout=60
    )
    assert completed.returncode != 0
    assert "no case folder" in completed.stderr
    assert "Traceback" not in completed.stderr


def test_coverage_rebuilds_each_interval_with_a_structural_error_estimated_without_its_own_vehicle():
    from app.validation import CaseOutcome, IntervalCheck, coverage, structural_error_pct, structural_table

    def outcome(case, case_set, error, other=0.5):
        return CaseOutcome(case, {}, {}, case_set=case_set,
                           intervals=(IntervalCheck("nedc_h", "manual", error, other), IntervalCheck("wltp_h", "wltp", 0.1, 0.4)))

    outcomes = [outcome("a", "one", 1.0), outcome("b", "one", -1.0), outcome("c", "two", 6.0)]
    checks = [(o.case, check) for o in outcomes for check in o.intervals]

    def likelihood_maximum(errors, others):  # by brute force on a fine grid
        grid = np.linspace(0.0, 10.0, 100_001)
        variance = grid[:, None] ** 2 + np.asarray(others) ** 2
        return grid[np.argmin(np.sum(np.log(variance) + np.asarray(errors) ** 2 / variance, axis=1))]

    # Left out, the large error of c does not widen its own interval.
    assert structural_error_pct(checks, "manual", leave_out="c") == pytest.approx(likelihood_maximum([1, -1], [0.5, 0.5]), abs=1e-3)
    assert structural_error_pct(checks, "manual") == pytest.approx(likelihood_maximum([1, -1, 6], [0.5] * 3), abs=1e-3)
    assert structural_table(outcomes)["wltp"] == pytest.approx(0.0, abs=1e-3)  # the other sources explain them
    table = coverage(outcomes)
    half_width = 1.959964 * np.sqrt(0.25 + structural_error_pct(checks, "manual", leave_out="c") ** 2)
    assert table["two manual"] == {"count": 1, "coverage_pct": 0.0, "mean_half_width_pct": pytest.approx(half_width)}
    assert table["one manual"]["coverage_pct"] == 100.0 and table["all"]["count"] == 6


def test_coverage_estimates_once_per_vehicle_what_each_of_its_values_would_get_alone():
    from app.validation import Z_95, CaseOutcome, IntervalCheck, coverage, structural_error_pct

    rng = np.random.default_rng(7)
    outcomes = [
        CaseOutcome(f"case-{i}", {}, {}, case_set="campaign", intervals=(
            IntervalCheck("nedc_h", "manual" if i % 3 else "automatic", float(rng.normal(0, 1.5)), 0.5),
            IntervalCheck("nedc_l", "manual" if i % 3 else "automatic", float(rng.normal(0, 1.5)), 0.6),
            IntervalCheck("wltp_h", "wltp", float(rng.normal(0, 0.3)), 0.4),
        ))
        for i in range(30)
    ]
    checks = [(o.case, check) for o in outcomes for check in o.intervals]
    half_widths = [
        Z_95 * np.sqrt(check.other_sigma_pct**2 + structural_error_pct(checks, check.structural_key, leave_out=case) ** 2)
        for case, check in checks
    ]
    inside = [abs(check.error_pct) <= width for (_, check), width in zip(checks, half_widths, strict=True)]
    table = coverage(outcomes)
    assert table["all"] == {"count": 90, "coverage_pct": 100.0 * np.mean(inside), "mean_half_width_pct": np.mean(half_widths)}


def test_validate_reports_every_cases_intervals(two_cases):
    from app.validation import validate

    outcomes = validate(two_cases, workers=1)
    for outcome in outcomes:
        assert {check.value for check in outcome.intervals} == {"nedc_h", "nedc_l", "wltp_h", "wltp_l"}
        assert all(check.other_sigma_pct > 0 for check in outcome.intervals)
    assert {check.structural_key for o in outcomes for check in o.intervals} == {"manual", "automatic", "wltp"}
