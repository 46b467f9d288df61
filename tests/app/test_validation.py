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
from helpers.shared_data import SHARED_DATA

SHARED_DEV_CASES = SHARED_DATA / "dev-cases"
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


def _check(error_pct, other_pct, state, phase="combined", value="nedc_h", half_width_pct=None):
    """An IntervalCheck of a value predicted at 100 g/km missing its truth by ``error_pct``."""
    from app.validation import IntervalCheck

    half_width = 1.959964 * other_pct if half_width_pct is None else half_width_pct
    return IntervalCheck(value, phase, state, 100.0, 100.0 - error_pct, (100.0 - half_width, 100.0 + half_width), other_pct)


def _likelihood_maximum(errors, others):  # by brute force on a fine grid
    grid = np.linspace(0.0, 10.0, 100_001)
    variance = grid[:, None] ** 2 + np.asarray(others) ** 2
    return grid[np.argmin(np.sum(np.log(variance) + np.asarray(errors) ** 2 / variance, axis=1))]


def test_one_structural_term_is_the_likelihood_maximum_and_the_other_sources_can_explain_it_all():
    from app.validation import self_check_structural_pct, structural_estimate
    from simcore.types import CalibrationState

    manual = CalibrationState("manual")
    errors = [1.0, -1.0, 6.0, 0.5, -2.0, 3.0]
    fit = structural_estimate([_check(e, 0.5, manual) for e in errors])
    assert fit.pct["combined"] == {"manual": pytest.approx(_likelihood_maximum(errors, [0.5] * 6), abs=1e-3)}
    assert self_check_structural_pct([_check(e, 1.0, None, value="wltp_h") for e in (0.1, -0.3, 0.2)]) == pytest.approx(0.0, abs=1e-3)


def test_the_terms_of_gearbox_types_and_calibration_states_are_estimated_jointly():
    from app.validation import structural_estimate
    from simcore.types import CalibrationState

    rng = np.random.default_rng(37)
    truth = {"manual": 1.0, "automatic": 2.0, "shape_terms_at_priors": 1.5}
    checks = []
    for n in range(6000):
        state = CalibrationState("manual" if n % 2 else "automatic", shape_terms_at_priors=n % 3 == 0)
        sigma = np.sqrt(0.5**2 + truth[state.gearbox_type] ** 2 + (truth["shape_terms_at_priors"] ** 2 if state.flags else 0.0))
        checks.append(_check(float(rng.normal(0.0, sigma)), 0.5, state))
    fit = structural_estimate(checks)
    assert fit.pct["combined"] == {term: pytest.approx(value, abs=0.1) for term, value in truth.items()}
    assert fit.pooled("combined") == {"cvt": 0, "quality_check_failed": 0, "load_signal_left_out": 0}


def test_a_state_with_too_few_values_is_pooled_and_a_gearbox_type_without_values_takes_the_largest_term():
    from app.validation import MIN_VALUES_PER_TERM, structural_estimate
    from simcore.types import CalibrationState
    from simcore.uncertainty import GEARBOX_WITHOUT_TRUTH, structural_error

    failed = CalibrationState("manual", quality_check_failed=True)
    checks = [_check(e, 0.5, CalibrationState("manual")) for e in (1.0, -2.0, 0.5, 1.5, -1.0, 0.2)]
    checks += [_check(e, 0.5, CalibrationState("automatic")) for e in (4.0, -3.0, 5.0, -6.0, 2.0)]
    checks += [_check(9.0, 0.5, failed)] * (MIN_VALUES_PER_TERM - 1)
    fit = structural_estimate(checks)
    assert set(fit.pct["combined"]) == {"manual", "automatic"}
    assert fit.pooled("combined")["quality_check_failed"] == MIN_VALUES_PER_TERM - 1
    # pooled: the failed fits' large errors widen the manual term itself
    without_them = structural_estimate(checks[:-(MIN_VALUES_PER_TERM - 1)])
    assert fit.pct["combined"]["manual"] > without_them.pct["combined"]["manual"] + 1.0
    cvt = structural_error(CalibrationState("cvt"), fit.pct)
    assert cvt.pct["combined"] == pytest.approx(max(fit.pct["combined"].values()))
    assert cvt.widened_by == (GEARBOX_WITHOUT_TRUTH,)


def test_a_flag_s_term_is_estimated_beside_the_other_sources_and_the_rest_of_each_state():
    """The term of a flag the shared sets do not carry, from a corpus that does: each value's variance is its
    other sources', the table's terms for the rest of its state, and the flag's term."""
    from app.validation import MIN_VALUES_PER_TERM, flag_term_estimate
    from simcore.types import CalibrationState

    table = {"combined": {"manual": 1.0, "automatic": 2.0, "quality_check_failed": 9.0}}
    rng = np.random.default_rng(36)
    checks = []
    for n in range(4000):
        state = CalibrationState("manual" if n % 2 else "automatic", quality_check_failed=True)
        sigma = np.sqrt(0.5**2 + table["combined"][state.gearbox_type] ** 2 + 3.0**2)
        checks.append(_check(float(rng.normal(0.0, sigma)), 0.5, state))
    checks += [_check(20.0, 0.5, CalibrationState("manual"))] * 50  # values without the flag do not count
    assert flag_term_estimate(checks, "quality_check_failed", table) == {"combined": pytest.approx(3.0, abs=0.1)}
    few = [_check(5.0, 0.5, CalibrationState("manual", quality_check_failed=True))] * (MIN_VALUES_PER_TERM - 1)
    assert flag_term_estimate(few, "quality_check_failed", table) == {}


def test_the_shipped_intervals_are_judged_by_their_own_bounds_per_set_gearbox_type_and_phase():
    from app.validation import CaseOutcome, shipped_coverage
    from simcore.types import CalibrationState

    manual, automatic = CalibrationState("manual"), CalibrationState("automatic")
    outcomes = [
        CaseOutcome("a", {}, {}, case_set="one", intervals=(
            _check(1.0, 0.5, manual, half_width_pct=2.0), _check(3.0, 0.5, manual, "udc", half_width_pct=2.0),
            _check(0.1, 0.5, None, value="wltp_h", half_width_pct=1.0))),
        CaseOutcome("b", {}, {}, case_set="two", intervals=(_check(-1.0, 0.5, automatic, half_width_pct=4.0),)),
    ]
    table = shipped_coverage(outcomes)
    assert table["nedc"]["one"]["manual"]["combined"] == {"count": 1, "coverage_pct": 100.0, "mean_half_width_pct": pytest.approx(2.0)}
    assert table["nedc"]["one"]["manual"]["udc"]["coverage_pct"] == 0.0
    assert table["nedc"]["all"]["all"]["combined"] == {"count": 2, "coverage_pct": 100.0, "mean_half_width_pct": pytest.approx(3.0)}
    assert table["wltp"] == {group: {"all": {"combined": {"count": 1, "coverage_pct": 100.0, "mean_half_width_pct": pytest.approx(1.0)}}}
                             for group in ("all", "one")}


def test_leaving_one_set_out_judges_each_set_with_terms_estimated_from_the_others_alone():
    from app.validation import Z_95, CaseOutcome, leave_one_set_out, structural_estimate
    from simcore.types import CalibrationState

    rng = np.random.default_rng(5)
    spread = {"narrow": 0.5, "wide": 3.0, "middle": 1.5}
    outcomes = [
        CaseOutcome(f"case-{n}", {}, {}, case_set=case_set, intervals=tuple(
            _check(float(rng.normal(0.0, sigma)), 0.5, CalibrationState("manual"), phase) for phase in ("combined", "udc", "eudc")))
        for case_set, sigma in spread.items() for n in range(8)
    ]
    left_out = leave_one_set_out(outcomes)
    assert list(left_out) == ["middle", "narrow", "wide"]
    others = [check for o in outcomes if o.case_set != "wide" for check in o.intervals]
    assert left_out["wide"].fit.pct == structural_estimate(others).pct
    wide = [check for o in outcomes if o.case_set == "wide" for check in o.intervals if check.phase == "udc"]
    half_widths = [Z_95 * np.hypot(0.5, left_out["wide"].fit.pct["udc"]["manual"])] * len(wide)
    assert left_out["wide"].coverage["manual"]["udc"] == {
        "count": 8, "coverage_pct": pytest.approx(100.0 * np.mean([abs(c.error_pct) <= w for c, w in zip(wide, half_widths, strict=True)])),
        "mean_half_width_pct": pytest.approx(half_widths[0])}
    # the narrow sets cannot foresee the wide one
    assert left_out["wide"].coverage["all"]["combined"]["coverage_pct"] < 90.0 and not left_out["wide"].meets_target()
    assert leave_one_set_out([o for o in outcomes if o.case_set == "wide"]) == {}


def test_validate_reports_every_cases_intervals_as_co2ta_run_ships_them(two_cases):
    from app.correlation import run_correlation
    from app.inputs import load_input_path
    from app.validation import validate

    outcomes = validate(two_cases, workers=1)
    for outcome in outcomes:
        assert outcome.case_set == two_cases.name
        assert {(check.value, check.phase) for check in outcome.intervals} == {
            *((cycle, phase) for cycle in ("nedc_h", "nedc_l") for phase in ("combined", "udc", "eudc")),
            ("wltp_h", "combined"), ("wltp_l", "combined")}
        assert all(check.other_sigma_pct > 0 for check in outcome.intervals)
        document = run_correlation(load_input_path(two_cases / outcome.case / "case.xlsx", mode="declaration"))
        for check in outcome.intervals:
            shipped = document[check.value]["interval_g_km"] if check.phase == "combined" else \
                document[check.value]["phase_intervals_g_km"][check.phase]
            assert list(check.interval_g_km) == pytest.approx(shipped, rel=1e-12)
    assert {check.gearbox for o in outcomes for check in o.intervals} == {"manual", "automatic", "wltp"}
