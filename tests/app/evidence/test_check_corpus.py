"""``co2ta checks``: the calibration checks stay quiet on shared cases as given and fire on broken copies."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from helpers.shared_data import SHARED_DATA

from app.evidence.broken_inputs import AS_GIVEN, QUALITY_FLAG, check_corpus, quality_check_term, rates
from simcore.uncertainty import STRUCTURAL_ERROR_PCT

# Two physics, both gearbox kinds, a family of L alone, and a column that must be left out.
CASES = {
    "dev-cases": ("case-002", "case-009", "case-013"),
    "co2mpas-physics-cases": ("jrc-demo-2",),
    "load-signal-cases/torque": ("jrc-demo-0",),
}


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("corpus")
    for case_set, names in CASES.items():
        for name in names:
            shutil.copytree(SHARED_DATA / case_set / name, root / case_set / name)
    return root


@pytest.fixture(scope="module")
def outcomes(corpus):
    return check_corpus(corpus, workers=2)


def test_no_case_as_given_is_flagged(outcomes):
    flagged = [o for o in outcomes if o.fault == AS_GIVEN and o.flagged]
    assert flagged == []


@pytest.mark.parametrize("fault", ["one_bag_5pct", "bags_swapped"])
def test_bags_that_disagree_with_each_other_are_caught_on_every_case(outcomes, fault):
    assert rates(outcomes)[("all", fault)] == (5, 5)
    assert all("co2_params" in o.reason for o in outcomes if o.fault == fault)


def test_a_halved_capacity_is_caught_where_the_full_load_curve_cannot_be_reached(outcomes):
    """The dev cases' turbocharged engines need 36-55 bar at full load over half their capacity, the naturally
    aspirated one 23 bar: all beyond any production engine. The official demo's large diesel needs 29 bar,
    which a turbocharged engine may still reach: that one passes."""
    caught = {o.case for o in outcomes if o.fault == "capacity_halved" and o.flagged}
    assert {"case-002", "case-009", "case-013"} <= caught
    assert all("engine_capacity" in o.reason or "co2_params" in o.reason
               for o in outcomes if o.fault == "capacity_halved" and o.flagged)


def test_the_values_of_a_calibration_that_failed_a_check_are_kept_with_their_truth_and_intervals(outcomes):
    """Only the broken test's own NEDC carries the flag (the other vehicle's calibration is clean), each value
    with the truth of the case as given and an interval widened by the flag's term."""
    for outcome in outcomes:
        if not outcome.flagged:
            assert outcome.intervals == ()
    flagged = [check for outcome in outcomes for check in outcome.intervals]
    assert {check.phase for check in flagged} == {"combined", "udc", "eudc"}
    assert all(QUALITY_FLAG in check.state.flags for check in flagged)
    swapped = [c for o in outcomes if o.fault == "bags_swapped" and o.case == "case-002" for c in o.intervals]
    assert {check.value for check in swapped} == {"nedc_h"}
    # the truth is the vehicle's, whatever was broken
    assert {c.truth_g_km for c in swapped if c.phase == "combined"} == {
        c.truth_g_km for o in outcomes if o.case == "case-002" and o.fault == "one_bag_5pct" for c in o.intervals
        if c.phase == "combined"}


@pytest.mark.slow
def test_the_shipped_term_of_a_failed_check_is_the_estimate_from_every_shared_case_broken():
    """``STRUCTURAL_ERROR_PCT``'s ``quality_check_failed`` term is what ``co2ta checks ../shared/data`` estimates;
    the shipped intervals of those values then cover the truth about 95 % of the time."""
    everything = check_corpus(SHARED_DATA, workers=2)
    estimate = quality_check_term(everything)
    assert estimate == {phase: pytest.approx(terms[QUALITY_FLAG], abs=0.05) for phase, terms in STRUCTURAL_ERROR_PCT.items()}
    flagged = [check for outcome in everything for check in outcome.intervals if check.phase == "combined"]
    assert len(flagged) >= 100
    assert 0.90 <= sum(check.covered for check in flagged) / len(flagged) <= 0.99


def test_bags_scaled_alike_are_a_vehicle_that_emits_more(outcomes):
    """No check on the WLTP test alone can see it: documented as undetected, and the test says so if it changes."""
    assert rates(outcomes)[("all", "bags_scaled_5pct")] == (0, 5)


def test_the_command_prints_the_rates_per_set(corpus):
    completed = subprocess.run(
        [sys.executable, "-m", "app.cli", "checks", str(corpus), "--workers", "2"],
        capture_output=True, text=True, timeout=600, check=True,
    )
    lines = completed.stdout.splitlines()
    assert lines[0].split()[:3] == ["set", AS_GIVEN, "bags_scaled_5pct"]
    assert any(line.startswith("all") and "5/5" in line for line in lines)
    assert any(line.startswith("as_given:") and "false alarms" in line for line in lines)
    term = next(line for line in lines if line.split()[:1] == ["combined"])
    assert "estimated" in term and f"shipped {STRUCTURAL_ERROR_PCT['combined'][QUALITY_FLAG]:.2f}" in term
