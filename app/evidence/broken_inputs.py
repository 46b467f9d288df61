"""The calibration's quality checks on a corpus of broken inputs (``co2ta checks ROOT``).

Each shared case is correlated as given and then broken in one way at a time, on the WLTP test of its first
vehicle (H, or L in a family of L alone):

* ``bags_scaled_5pct``: every bag 5 % high (a wrong dilution factor or analyser span);
* ``one_bag_5pct``: the medium bag alone 5 % high;
* ``bags_swapped``: the low and the medium bags exchanged;
* ``capacity_halved``: the engine capacity half the true one (a unit or typing error);
* ``coolant_of_another_test``: the coolant trace of the next case's test (a file mixed up).

A case is flagged when the correlation names a failed check of that test. The false-alarm rate is the share
of cases as given that are flagged; the detection rate of a fault the share of broken cases flagged. Some
faults are invisible to any check on the WLTP test alone: every bag scaled alike is a vehicle that emits
5 % more, and a plausible coolant trace of another car is a car that warms up otherwise.

The broken copies are also the evidence of how far a NEDC predicted from a calibration that failed a check
misses the vehicle's true NEDC (the case's ``truth.json``): the shared sets as given have no such value, so
the structural term of that calibration state (``simcore.uncertainty.STRUCTURAL_ERROR_PCT``,
``quality_check_failed``) is estimated on the flagged copies (``quality_check_term``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from app.inputs import load_input_path
from app.validation import (
    NEDC_PHASES,
    IntervalCheck,
    case_folders,
    flag_term_estimate,
    interval_checks,
    read_truth,
)
from simcore.correlate import correlate
from simcore.types import CorrelationCase, WltpMeasurement
from simcore.uncertainty import STRUCTURAL_ERROR_PCT

AS_GIVEN = "as_given"
QUALITY_FLAG = "quality_check_failed"


@dataclass(frozen=True)
class CheckOutcome:
    """Whether the checks flagged one case in one state, and the first reason; ``intervals``: the NEDC values
    with a truth predicted from a calibration that failed a check, against their shipped intervals."""

    case_set: str
    case: str
    fault: str
    flagged: bool
    reason: str
    intervals: tuple[IntervalCheck, ...] = ()


def _first_test(case: CorrelationCase) -> tuple[str, WltpMeasurement]:
    return ("wltp_h", case.wltp_h) if case.wltp_h is not None else ("wltp_l", case.wltp_l)


def _with_bags(test: WltpMeasurement, change: Callable[[dict[str, float]], dict[str, float]]) -> WltpMeasurement:
    return replace(test, bag_co2_g_km=change(dict(test.bag_co2_g_km)))


def _swapped_low_medium(bags: dict[str, float]) -> dict[str, float]:
    low, medium = list(bags)[:2]
    return {**bags, low: bags[medium], medium: bags[low]}


def _one_high(bags: dict[str, float]) -> dict[str, float]:
    medium = list(bags)[1]
    return {**bags, medium: bags[medium] * 1.05}


def broken_cases(case: CorrelationCase, other: CorrelationCase) -> Iterator[tuple[str, CorrelationCase]]:
    """``case`` as given, then once per fault (module docstring); ``other`` lends its coolant trace."""
    key, test = _first_test(case)

    def with_test(changed: WltpMeasurement) -> CorrelationCase:
        return replace(case, **{key: changed})

    yield AS_GIVEN, case
    yield "bags_scaled_5pct", with_test(_with_bags(test, lambda bags: {k: v * 1.05 for k, v in bags.items()}))
    yield "one_bag_5pct", with_test(_with_bags(test, _one_high))
    yield "bags_swapped", with_test(_with_bags(test, _swapped_low_medium))
    engine = replace(case.vehicle.engine, capacity_cc=case.vehicle.engine.capacity_cc / 2.0)
    yield "capacity_halved", replace(case, vehicle=replace(case.vehicle, engine=engine))
    coolant = np.resize(np.asarray(_first_test(other)[1].coolant_temperature_c, dtype=float), test.times_s.size)
    yield "coolant_of_another_test", with_test(replace(test, coolant_temperature_c=coolant))


def _check_case(folder: Path, lender: Path, case_set: str) -> list[CheckOutcome]:
    case = load_input_path(folder / "case.xlsx", mode="declaration").to_simcore()
    other = load_input_path(lender / "case.xlsx", mode="declaration").to_simcore()
    truth, truth_phases = read_truth(folder)
    key, _ = _first_test(case)
    outcomes = []
    for fault, broken in broken_cases(case, other):
        result = correlate(broken)
        failures = [failure for failure in result.failures if failure.startswith(key)]
        flagged_values = tuple(check for check in interval_checks(broken, result, truth, truth_phases)
                               if check.state is not None and check.state.quality_check_failed)
        outcomes.append(CheckOutcome(case_set, folder.name, fault, bool(failures), failures[0] if failures else "",
                                     flagged_values))
    return outcomes


def check_corpus(root: Path, workers: int = 2) -> list[CheckOutcome]:
    """Every case under ``root`` as given and broken (its set: the folder under ``root`` that holds it)."""
    folders = case_folders(root)
    if not folders:
        raise FileNotFoundError(f"no case folders with case.xlsx under {root}")
    lenders = folders[1:] + folders[:1]
    sets = [str(folder.parent.relative_to(root)) if folder.parent != root else root.name for folder in folders]
    with ProcessPoolExecutor(workers) as pool:
        return [outcome for outcomes in pool.map(_check_case, folders, lenders, sets) for outcome in outcomes]


def rates(outcomes: list[CheckOutcome]) -> dict[tuple[str, str], tuple[int, int]]:
    """(set, fault) → (flagged, cases), with the set ``all`` pooling every set."""
    table: dict[tuple[str, str], list[int]] = {}
    for outcome in outcomes:
        for case_set in (outcome.case_set, "all"):
            counts = table.setdefault((case_set, outcome.fault), [0, 0])
            counts[0] += outcome.flagged
            counts[1] += 1
    return {key: (flagged, total) for key, (flagged, total) in table.items()}


def quality_check_term(outcomes: list[CheckOutcome]) -> dict[str, float]:
    """Per phase, the structural term [% of the value, 1 σ] of a calibration that failed a check, estimated on
    the NEDC values of ``outcomes`` predicted from such calibrations (``app.validation.flag_term_estimate``)."""
    return flag_term_estimate([check for outcome in outcomes for check in outcome.intervals], QUALITY_FLAG)


def format_rates(outcomes: list[CheckOutcome]) -> str:
    table = rates(outcomes)
    faults = list(dict.fromkeys(outcome.fault for outcome in outcomes))
    sets = sorted({case_set for case_set, _ in table} - {"all"}) + ["all"]
    width = max(len(s) for s in sets) + 2
    lines = [f"{'set':<{width}}" + "".join(f"{fault:>26}" for fault in faults)]
    for case_set in sets:
        cells = []
        for fault in faults:
            flagged, total = table[(case_set, fault)]
            cells.append(f"{flagged:>3}/{total:<3} {100.0 * flagged / total:5.1f} %".rjust(26))
        lines.append(f"{case_set:<{width}}" + "".join(cells))
    lines.append(f"{AS_GIVEN}: false alarms (flagged cases as given); every other column: detection of that fault")
    return "\n".join(lines)


def format_quality_term(outcomes: list[CheckOutcome]) -> str:
    """The term of a calibration that failed a check as ``outcomes`` estimate it beside the shipped one, and
    the coverage of the shipped intervals of those values."""
    checks = [check for outcome in outcomes for check in outcome.intervals]
    estimate = quality_check_term(outcomes)
    lines = [f"structural term of a calibration that failed a check [% of the value, 1 σ], from the NEDC values "
             f"predicted from one ({QUALITY_FLAG}):"]
    for phase in NEDC_PHASES:
        rows = [check for check in checks if check.phase == phase]
        if not rows:
            continue
        estimated = f"{estimate[phase]:.2f}" if phase in estimate else "too few values"
        lines.append(f"  {phase:<9} n {len(rows):>4}  estimated {estimated}  shipped "
                     f"{STRUCTURAL_ERROR_PCT[phase].get(QUALITY_FLAG, 0.0):.2f}  shipped intervals cover "
                     f"{100.0 * np.mean([check.covered for check in rows]):.0f} % at a mean half-width "
                     f"{np.mean([check.half_width_pct for check in rows]):.1f} %")
    return "\n".join(lines)
