"""Accuracy of the correlation on a folder of cases with known NEDC truth (``co2ta validate``).

Each case folder holds ``case.xlsx`` (a CO2MPAS-format input) and, where known, ``truth.json`` with
``nedc_h`` / ``nedc_l`` ``combined`` (and ``udc``, ``eudc``) [g/km]. The error of a case is
``(predicted / truth − 1) · 100``; the summary per NEDC-H and NEDC-L is the paper's table (Fontaras et al.
2018, Table 5). A set is a folder that holds case folders (``dev-cases``, ``load-signal-cases/torque``).

The intervals (``simcore.uncertainty``) are checked by their coverage, the share of predicted values whose
truth lies inside the 95 % interval, beside their mean half-width [% of the predicted value]: first exactly
the intervals ``co2ta run`` ships (``shipped_coverage``), per set, gearbox type and phase (combined, UDC,
EUDC), the WLTP self-checks (judged against the bags they were fitted on) apart. Then the structural terms
are re-estimated (``structural_estimate``: the joint maximum-likelihood terms per gearbox type and
calibration state beside the other sources' variance) from all sets, which is what
``simcore.uncertainty.STRUCTURAL_ERROR_PCT`` holds, and with one set left out at a time
(``leave_one_set_out``), the intervals rebuilt with them measured on the set left out: the coverage to
expect on vehicles of a physics none of the estimate saw.
"""

from __future__ import annotations

import json
import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

# Imported with this module, before the worker processes are forked from it: each starts with the input
# layer and the model loaded instead of importing them itself (0.7 s of CPU each).
from app.inputs import load_input_path
from app.inputs.errors import InputErrors
from app.process.cores import usable_cores
from simcore.calibrate.vehicle import measured_combined_g_km
from simcore.correlate import correlate
from simcore.types import CalibrationState, CorrelationResult, CycleResult, CycleUncertainty
from simcore.uncertainty import COMBINED, GEARBOX_TYPES, STRUCTURAL_ERROR_PCT, Z_95, structural_error

CYCLES = ("nedc_h", "nedc_l")
PHASES = ("udc", "eudc")
SELF_CHECKS = ("wltp_h", "wltp_l")
# A structural term is estimated from at least this many values carrying it (and, for a calibration state's
# term, as many without it): with fewer, one value more or less moves it by a percent. Its values are pooled
# into the other terms' estimate instead.
MIN_VALUES_PER_TERM = 5
# What the intervals should do on every set left out (issue #37): cover the truth that often, that sharply.
TARGET_COVERAGE_PCT = (90.0, 99.0)
TARGET_MEAN_HALF_WIDTH_PCT = 3.0


@dataclass(frozen=True)
class IntervalCheck:
    """One predicted value (``value``: nedc_h, nedc_l, wltp_h, wltp_l; ``phase``: combined, udc, eudc) against
    its truth [g/km], with the 95 % interval ``co2ta run`` shipped for it, the σ of the sources the calibration
    knows [% of the predicted value] and the calibration state its structural term was taken for (``None``
    on a WLTP self-check)."""

    value: str
    phase: str
    state: CalibrationState | None
    predicted_g_km: float
    truth_g_km: float
    interval_g_km: tuple[float, float]
    other_sigma_pct: float

    @property
    def error_pct(self) -> float:
        """The miss [% of the predicted value, the unit of the interval's σ]."""
        return (self.predicted_g_km - self.truth_g_km) / self.predicted_g_km * 100.0

    @property
    def covered(self) -> bool:
        return self.interval_g_km[0] <= self.truth_g_km <= self.interval_g_km[1]

    @property
    def half_width_pct(self) -> float:
        return (self.interval_g_km[1] - self.interval_g_km[0]) / 2.0 / self.predicted_g_km * 100.0

    @property
    def gearbox(self) -> str:
        return self.state.gearbox_type if self.state is not None else "wltp"


def _relative_error_pct(predicted: float | None, truth: float | None) -> float | None:
    if predicted is None or not truth:
        return None
    return (predicted / truth - 1.0) * 100.0


@dataclass(frozen=True)
class CaseOutcome:
    """One case's predicted and true NEDC values [g/km]; ``*_phases_g_km`` map a cycle to its UDC / EUDC
    values where the truth file gives them (the urban part carries the cold start, the extra-urban part the
    warm engine: the split says which part of the model an error comes from)."""

    case: str
    predicted_g_km: dict[str, float | None]
    truth_g_km: dict[str, float | None]
    error: str | None = None
    predicted_phases_g_km: dict[str, dict[str, float]] = field(default_factory=dict)
    truth_phases_g_km: dict[str, dict[str, float]] = field(default_factory=dict)
    case_set: str = ""  # the development set: the folder under the validated root that holds the case
    intervals: tuple[IntervalCheck, ...] = ()

    def error_pct(self, cycle: str) -> float | None:
        return _relative_error_pct(self.predicted_g_km.get(cycle), self.truth_g_km.get(cycle))

    def phase_error_pct(self, cycle: str, phase: str) -> float | None:
        return _relative_error_pct(
            self.predicted_phases_g_km.get(cycle, {}).get(phase), self.truth_phases_g_km.get(cycle, {}).get(phase)
        )


def case_folders(root: Path) -> list[Path]:
    """Every folder under ``root`` (itself included) that holds a ``case.xlsx``, sorted."""
    return sorted(p.parent for p in Path(root).rglob("case.xlsx"))


def read_truth(folder: Path) -> tuple[dict[str, float | None], dict[str, dict[str, float]]]:
    """A case folder's NEDC truth [g/km] (``truth.json``; empty where absent): the combined value per cycle,
    and per cycle each phase it gives."""
    truth_file = folder / "truth.json"
    truth_doc = json.loads(truth_file.read_text()) if truth_file.exists() else {}
    truth = {c: (truth_doc.get(c) or {}).get("combined") for c in CYCLES}
    truth_phases = {
        c: {p: value for p in PHASES if (value := (truth_doc.get(c) or {}).get(p)) is not None} for c in CYCLES
    }
    return truth, truth_phases


def run_case(folder: Path, case_set: str = "") -> CaseOutcome:
    """Correlate one case folder; an input or model failure is reported, not raised."""
    truth, truth_phases = read_truth(folder)
    try:
        case = load_input_path(folder / "case.xlsx", mode="declaration").to_simcore()
        result = correlate(case)
    except InputErrors as errors:
        return CaseOutcome(folder.name, {}, truth, "; ".join(e.message for e in errors.errors[:3]), case_set=case_set)
    except (ValueError, ArithmeticError) as error:
        return CaseOutcome(folder.name, {}, truth, f"model failed: {error}", case_set=case_set)
    results = {"nedc_h": result.nedc_h, "nedc_l": result.nedc_l}
    predicted = {c: r.co2_g_km if r is not None else None for c, r in results.items()}
    predicted_phases = {c: dict(r.phases_g_km) for c, r in results.items() if r is not None}
    return CaseOutcome(folder.name, predicted, truth, None, predicted_phases, truth_phases, case_set,
                       interval_checks(case, result, truth, truth_phases))


def interval_checks(case, result: CorrelationResult, truth: dict[str, float | None],
                    truth_phases: dict[str, dict[str, float]]) -> tuple[IntervalCheck, ...]:
    """Every value of ``result`` with a truth (``read_truth``; a WLTP self-check's is its test's bags) against
    the interval shipped for it."""
    checks = []
    for cycle in CYCLES:
        predicted = getattr(result, cycle)
        if predicted is None or predicted.uncertainty is None:
            continue
        checks += _checks(cycle, COMBINED, predicted.co2_g_km, truth.get(cycle), predicted.uncertainty)
        for phase, uncertainty in predicted.uncertainty.phases.items():
            checks += _checks(cycle, phase, predicted.phases_g_km[phase], truth_phases[cycle].get(phase), uncertainty)
    for test in SELF_CHECKS:
        simulated: CycleResult | None = getattr(result, test)
        if simulated is not None and simulated.uncertainty is not None:
            checks += _checks(test, COMBINED, simulated.co2_g_km, measured_combined_g_km(getattr(case, test)),
                              simulated.uncertainty)
    return tuple(checks)


def _checks(value: str, phase: str, predicted_g_km: float, truth_g_km: float | None,
            uncertainty: CycleUncertainty) -> list[IntervalCheck]:
    if not truth_g_km:
        return []
    other_variance = max(uncertainty.sigma_g_km**2 - uncertainty.structural_sigma_g_km**2, 0.0)
    return [IntervalCheck(value, phase, uncertainty.calibration_state, predicted_g_km, truth_g_km,
                          uncertainty.interval_g_km, float(np.sqrt(other_variance)) / predicted_g_km * 100.0)]


def validate(root: Path, workers: int | None = None, on_done: Callable[[CaseOutcome], None] | None = None) -> list[CaseOutcome]:
    """Run every case under ``root``, in the order of ``case_folders``, on ``workers`` processes forked
    from this one (by default one per core this process may use), each taking the next case as it
    finishes one; one worker runs them here. ``on_done`` is called as each case ends."""
    folders = case_folders(root)
    sets = [_case_set(Path(root), folder) for folder in folders]
    workers = min(workers or usable_cores(), len(folders))
    if workers <= 1:
        return [_reported(run_case(folder, case_set), on_done) for folder, case_set in zip(folders, sets, strict=True)]
    outcomes: list[CaseOutcome | None] = [None] * len(folders)
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
        positions = {pool.submit(run_case, folder, case_set): n
                     for n, (folder, case_set) in enumerate(zip(folders, sets, strict=True))}
        for done in as_completed(positions):
            outcomes[positions[done]] = _reported(done.result(), on_done)
    return outcomes


def _case_set(root: Path, folder: Path) -> str:
    """The set of a case: the folder that holds it, relative to ``root`` (``root``'s own name when the cases
    lie directly in it)."""
    parent = folder.parent.relative_to(root)
    return parent.as_posix() if parent.parts else Path(root).resolve().name


def _reported(outcome: CaseOutcome, on_done: Callable[[CaseOutcome], None] | None) -> CaseOutcome:
    if on_done:
        on_done(outcome)
    return outcome


def summary(outcomes: list[CaseOutcome]) -> dict[str, dict[str, float]]:
    """Per cycle: count, mean, std, min, max, % within ±2.5 % and ±4 %, P75 − P25 of the errors [%]."""
    table: dict[str, dict[str, float]] = {}
    for cycle in CYCLES:
        errors = np.array([e for o in outcomes if (e := o.error_pct(cycle)) is not None])
        if errors.size:
            table[cycle] = _error_statistics(errors)
    return table


def phase_summary(outcomes: list[CaseOutcome]) -> dict[str, dict[str, float]]:
    """The same statistics per NEDC phase, keyed ``nedc_h.udc``, ``nedc_h.eudc``, …, where truth has phases."""
    table: dict[str, dict[str, float]] = {}
    for cycle in CYCLES:
        for phase in PHASES:
            errors = np.array([e for o in outcomes if (e := o.phase_error_pct(cycle, phase)) is not None])
            if errors.size:
                table[f"{cycle}.{phase}"] = _error_statistics(errors)
    return table


def _error_statistics(errors: np.ndarray) -> dict[str, float]:
    q25, q75 = np.percentile(errors, [25, 75])
    return {
        "count": int(errors.size),
        "mean_pct": float(errors.mean()),
        "std_pct": float(errors.std(ddof=1)) if errors.size > 1 else 0.0,
        "min_pct": float(errors.min()),
        "max_pct": float(errors.max()),
        "within_2_5_pct": float(np.mean(np.abs(errors) <= 2.5) * 100.0),
        "within_4_pct": float(np.mean(np.abs(errors) <= 4.0) * 100.0),
        "iqr_pct": float(q75 - q25),
    }


NEDC_PHASES = (COMBINED, *PHASES)


@dataclass(frozen=True)
class StructuralFit:
    """Structural terms [% of the predicted value, 1 σ] per phase (the form of
    ``simcore.uncertainty.STRUCTURAL_ERROR_PCT``: a term per gearbox type and per calibration state flag) and,
    per phase, how many values carry each term, estimated or pooled (fewer than ``MIN_VALUES_PER_TERM``)."""

    pct: dict[str, dict[str, float]]
    counts: dict[str, dict[str, int]]

    def pooled(self, phase: str) -> dict[str, int]:
        """The terms of ``phase`` that were not estimated, with the number of values that carry them."""
        return {term: n for term, n in self.counts[phase].items() if term not in self.pct[phase]}


def structural_estimate(checks: list[IntervalCheck]) -> StructuralFit:
    """The structural terms of the NEDC checks among ``checks``, per phase: the maximum-likelihood terms σ_k
    of errors e_i ~ N(0, σ_i² + Σ_k x_ik σ_k²), where σ_i is what the other sources give value i and x_ik
    says whether term k (its gearbox type; each flag of its calibration state) applies to it. A gearbox type
    with too few values is left out of the estimate (its intervals take the largest gearbox term); a flag
    with too few values with or without it gets no term of its own, its values pooled into the others'."""
    flags = CalibrationState.flag_names()
    pct, counts = {}, {}
    for phase in NEDC_PHASES:
        rows = [check for check in checks if check.phase == phase and check.state is not None]
        gearbox_counts = {gearbox: sum(check.gearbox == gearbox for check in rows) for gearbox in GEARBOX_TYPES}
        gearboxes = [gearbox for gearbox, n in gearbox_counts.items() if n >= MIN_VALUES_PER_TERM]
        rows = [check for check in rows if check.gearbox in gearboxes]
        flag_counts = {flag: sum(flag in check.state.flags for check in rows) for flag in flags}
        estimated_flags = [flag for flag, n in flag_counts.items()
                           if n >= MIN_VALUES_PER_TERM and len(rows) - n >= MIN_VALUES_PER_TERM]
        terms = [*gearboxes, *estimated_flags]
        design = np.array([[check.gearbox == term or term in check.state.flags for term in terms] for check in rows],
                          dtype=float).reshape(len(rows), len(terms))
        sigmas = _likelihood_sigmas_pct(np.array([c.error_pct for c in rows]),
                                        np.array([c.other_sigma_pct for c in rows]), design)
        pct[phase] = dict(zip(terms, (float(s) for s in sigmas), strict=True))
        counts[phase] = gearbox_counts | flag_counts
    return StructuralFit(pct, counts)


def flag_term_estimate(checks: list[IntervalCheck], flag: str,
                       table: dict[str, dict[str, float]] = STRUCTURAL_ERROR_PCT) -> dict[str, float]:
    """Per phase, the maximum-likelihood σ [%] of the term of calibration-state ``flag`` from the NEDC checks
    among ``checks`` that carry it, beside the other sources and the terms ``table`` gives the rest of their
    state; a phase with fewer than ``MIN_VALUES_PER_TERM`` such values gets none. For a flag the shared sets
    carry too seldom for ``structural_estimate``, on a corpus that carries it (``co2ta checks``)."""
    terms = {}
    for phase in NEDC_PHASES:
        rows = [check for check in checks if check.phase == phase and check.state is not None and flag in check.state.flags]
        if len(rows) < MIN_VALUES_PER_TERM:
            continue
        rest = [structural_error(replace(check.state, **{flag: False}), table).pct[phase] for check in rows]
        others = np.hypot([check.other_sigma_pct for check in rows], rest)
        errors = np.array([check.error_pct for check in rows])
        terms[phase] = float(_likelihood_sigmas_pct(errors, others, np.ones((len(rows), 1)))[0])
    return terms


def self_check_structural_pct(checks: list[IntervalCheck]) -> float:
    """The maximum-likelihood structural σ [%] of the WLTP self-checks among ``checks``."""
    rows = [check for check in checks if check.state is None]
    if not rows:
        return float("nan")
    return float(_likelihood_sigmas_pct(np.array([c.error_pct for c in rows]), np.array([c.other_sigma_pct for c in rows]),
                                        np.ones((len(rows), 1)))[0])


def _likelihood_sigmas_pct(errors: np.ndarray, others: np.ndarray, design: np.ndarray) -> np.ndarray:
    """The σ_k ≥ 0 (at most 10 %) maximising the likelihood of ``errors`` under variances others² + design·σ²."""
    if not design.shape[1]:
        return np.zeros(0)
    # here, not with the module: the worker processes forked from it never need scipy.optimize (0.4 s)
    from scipy.optimize import minimize

    def negative_log_likelihood(variances: np.ndarray) -> tuple[float, np.ndarray]:
        total = np.maximum(others**2 + design @ variances, 1e-12)
        return float(np.sum(np.log(total) + errors**2 / total)), design.T @ (1.0 / total - errors**2 / total**2)

    fits = [minimize(negative_log_likelihood, np.full(design.shape[1], start), jac=True, method="L-BFGS-B",
                     bounds=[(0.0, 100.0)] * design.shape[1], options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 1000})
            for start in (0.25, 4.0)]  # two starts: the likelihood of several terms need not have one maximum
    return np.sqrt(min(fits, key=lambda fit: fit.fun).x)


def _checks_by_set(outcomes: list[CaseOutcome]) -> dict[str, list[IntervalCheck]]:
    by_set: dict[str, list[IntervalCheck]] = {}
    for outcome in outcomes:
        by_set.setdefault(outcome.case_set, []).extend(outcome.intervals)
    return dict(sorted(by_set.items()))


def _coverage_rows(rows: list[tuple[str, IntervalCheck, bool, float]]) -> dict[str, dict[str, dict[str, dict]]]:
    """Per set (and ``all``), gearbox type (and ``all``; a self-check's only) and phase: the count, the
    coverage [%] and the mean half-width [%] of ``rows`` (set, check, covered, half-width [%])."""
    grouped: dict[tuple[str, str, str], list[tuple[bool, float]]] = {}
    for case_set, check, covered, half_width in rows:
        for group_set in (case_set, "all"):
            for gearbox in dict.fromkeys(("all", check.gearbox if check.state is not None else "all")):
                grouped.setdefault((group_set, gearbox, check.phase), []).append((covered, half_width))
    table: dict[str, dict[str, dict[str, dict]]] = {}
    for (case_set, gearbox, phase), values in sorted(grouped.items()):
        table.setdefault(case_set, {}).setdefault(gearbox, {})[phase] = {
            "count": len(values),
            "coverage_pct": 100.0 * float(np.mean([covered for covered, _ in values])),
            "mean_half_width_pct": float(np.mean([width for _, width in values])),
        }
    return table


def shipped_coverage(outcomes: list[CaseOutcome]) -> dict[str, dict]:
    """The coverage and mean half-width of exactly the intervals ``co2ta run`` ships (the NEDC's, per set,
    gearbox type and phase; the WLTP self-checks', per set, apart)."""
    rows = [(case_set, check, check.covered, check.half_width_pct)
            for case_set, checks in _checks_by_set(outcomes).items() for check in checks]
    return {"nedc": _coverage_rows([row for row in rows if row[1].state is not None]),
            "wltp": _coverage_rows([row for row in rows if row[1].state is None])}


@dataclass(frozen=True)
class LeftOutSet:
    """One set left out: the structural terms estimated without it and the coverage, on it, of the NEDC
    intervals rebuilt with them (``coverage``: per gearbox type and ``all``, per phase)."""

    fit: StructuralFit
    coverage: dict[str, dict[str, dict]]

    def meets_target(self) -> bool:
        """Whether every phase of the set covers within ``TARGET_COVERAGE_PCT``, no wider than
        ``TARGET_MEAN_HALF_WIDTH_PCT`` on average."""
        low, high = TARGET_COVERAGE_PCT
        return all(low <= row["coverage_pct"] <= high and row["mean_half_width_pct"] <= TARGET_MEAN_HALF_WIDTH_PCT
                   for row in self.coverage["all"].values())


def leave_one_set_out(outcomes: list[CaseOutcome]) -> dict[str, LeftOutSet]:
    """For each set with NEDC truth, the structural terms estimated from every other set, and the coverage
    on it of its NEDC intervals rebuilt with them (the other sources' σ as shipped). Empty with fewer than
    two sets."""
    by_set = {case_set: [check for check in checks if check.state is not None]
              for case_set, checks in _checks_by_set(outcomes).items()}
    by_set = {case_set: checks for case_set, checks in by_set.items() if checks}
    if len(by_set) < 2:
        return {}
    left_out = {}
    for case_set, checks in by_set.items():
        fit = structural_estimate([check for other, rest in by_set.items() if other != case_set for check in rest])
        rows = []
        for check in checks:
            half_width = Z_95 * float(np.hypot(check.other_sigma_pct, structural_error(check.state, fit.pct).pct[check.phase]))
            rows.append((case_set, check, abs(check.error_pct) <= half_width, half_width))
        left_out[case_set] = LeftOutSet(fit, _coverage_rows(rows)[case_set])
    return left_out
