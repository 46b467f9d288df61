"""The shipped structural terms (``simcore.uncertainty.STRUCTURAL_ERROR_PCT``) are what ``co2ta validate``
estimates from the shared sets: a change of the model that moves the errors fails here until the constants
are estimated again (``co2ta validate ../shared/data`` prints them). The term of a calibration that failed a
check has no value in the shared sets as given; ``tests/app/evidence/test_check_corpus.py`` holds it."""

from __future__ import annotations

import pytest
from helpers.shared_data import SHARED_DATA

from app.evidence.broken_inputs import QUALITY_FLAG
from app.validation import case_folders, self_check_structural_pct, structural_estimate, validate
from simcore.uncertainty import SELF_CHECK_STRUCTURAL_ERROR_PCT, STRUCTURAL_ERROR_PCT

SHARED_SETS = {"dev-cases", "co2mpas-physics-cases", "load-signal-cases/per-revolution", "load-signal-cases/torque",
               "load-signal-cases/none"}
# The constants are kept to two decimals.
TOLERANCE_PCT = 0.05


@pytest.mark.slow
def test_the_shipped_structural_terms_are_the_estimate_from_every_shared_set():
    assert case_folders(SHARED_DATA), f"the shared sets are not at {SHARED_DATA}"
    outcomes = validate(SHARED_DATA, workers=2)
    assert {outcome.case_set for outcome in outcomes} == SHARED_SETS
    checks = [check for outcome in outcomes for check in outcome.intervals]
    assert not any(check.state is not None and QUALITY_FLAG in check.state.flags for check in checks)
    estimate = structural_estimate(checks).pct
    shipped = {phase: {term: value for term, value in terms.items() if term != QUALITY_FLAG}
               for phase, terms in STRUCTURAL_ERROR_PCT.items()}
    assert {phase: set(terms) for phase, terms in shipped.items()} == {phase: set(terms) for phase, terms in estimate.items()}
    assert shipped == {
        phase: {term: pytest.approx(value, abs=TOLERANCE_PCT) for term, value in terms.items()}
        for phase, terms in estimate.items()}
    assert SELF_CHECK_STRUCTURAL_ERROR_PCT == pytest.approx(self_check_structural_pct(checks), abs=TOLERANCE_PCT)
