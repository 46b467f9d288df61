"""Accuracy of the correlation on a folder of cases with known NEDC truth (``co2ta validate``).

Each case folder holds ``case.xlsx`` (a CO2MPAS-format input) and, where known, ``truth.json`` with
``nedc_h.combined`` / ``nedc_l.combined`` [g/km]. The error of a case is ``(predicted / truth − 1) · 100``;
the summary per NEDC-H and NEDC-L is the paper's table (Fontaras et al. 2018, Table 5).

The intervals (``simcore.uncertainty``) are checked by their coverage: the share of predicted values whose
truth lies inside the 95 % interval (NEDC-H/L against truth.json, each WLTP self-check against its bags).
The structural part of each interval is estimated out of sample by leaving out the vehicle: for the values
of one case it comes from the other cases alone (``structural_error_pct``), so no case is judged with an
estimate it was part of.
"""

from __future__ import annotations

import json
import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# Imported with this module, before the worker processes are forked from it: each starts with the input
# layer and the model loaded instead of importing them itself (0.7 s of CPU each).
from app.inputs import load_input_path
from app.inputs.errors import InputErrors
from app.process.cores import usable_cores
from simcore.calibrate.vehicle import measured_combined_g_km
from simcore.correlate import correlate
from simcore.uncertainty import Z_95

CYCLES = ("nedc_h", "nedc_l")
PHASES = ("udc", "eudc")
SELF_CHECKS = ("wltp_h", "wltp_l")


@dataclass(frozen=True)
class IntervalCheck:
    """One predicted value's error against its truth [%], with what its interval was made of [% of the value,
    1 σ]: the sources the calibration knows (``other_sigma_pct``) and the structural key it was given
    (``simcore.uncertainty.STRUCTURAL_ERROR_PCT``: the gearbox type, or ``wltp`` for a self-check)."""

    value: str  # nedc_h, nedc_l, wltp_h, wltp_l
    structural_key: str
    error_pct: float
    other_sigma_pct: float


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


def run_case(folder: Path, case_set: str = "") -> CaseOutcome:
    """Correlate one case folder; an input or model failure is reported, not raised."""
    truth_file = folder / "truth.json"
    truth_doc = json.loads(truth_file.read_text()) if truth_file.exists() else {}
    truth = {c: (truth_doc.get(c) or {}).get("combined") for c in CYCLES}
    truth_phases = {
        c: {p: value for p in PHASES if (value := (truth_doc.get(c) or {}).get(p)) is not None} for c in CYCLES
    }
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
                       _interval_checks(case, result, truth))


def _interval_checks(case, result, truth: dict[str, float | None]) -> tuple[IntervalCheck, ...]:
    gearbox = case.vehicle.drivetrain.gearbox_type
    checks = []
    for value, key, reference in (
        *((cycle, gearbox, truth.get(cycle)) for cycle in CYCLES),
        *((test, "wltp", measured_combined_g_km(getattr(case, test)) if getattr(case, test) else None)
          for test in SELF_CHECKS),
    ):
        predicted = getattr(result, value)
        if predicted is None or not reference or predicted.uncertainty is None:
            continue
        uncertainty = predicted.uncertainty
        other_variance = max(uncertainty.sigma_g_km**2 - uncertainty.structural_sigma_g_km**2, 0.0)
        checks.append(IntervalCheck(
            value, key, (predicted.co2_g_km / reference - 1.0) * 100.0,
            float(np.sqrt(other_variance)) / predicted.co2_g_km * 100.0,
        ))
    return tuple(checks)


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
    """The development set of a case: the first folder below ``root`` on its way (``root``'s own name when
    the cases lie directly in it)."""
    parts = folder.relative_to(root).parts
    return parts[0] if len(parts) > 1 else root.resolve().name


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


def structural_error_pct(checks: list[tuple[str, IntervalCheck]], key: str, leave_out: str | None = None) -> float:
    """The structural σ [%] of ``key`` from the checks of every case but ``leave_out``: the maximum-likelihood
    σ_s of errors e_i ~ N(0, σ_s² + σ_i²), each with the σ_i its other sources give (0 where they explain
    the errors). ``checks`` pairs each check with its case."""
    return _sigma_without(*_key_errors(checks, key), leave_out)


def _key_errors(checks: list[tuple[str, IntervalCheck]], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The case, the error [%] and the other sources' σ [%] of every check of ``key``, in the checks' order."""
    rows = [(case, check.error_pct, check.other_sigma_pct) for case, check in checks if check.structural_key == key]
    cases, errors, others = zip(*rows, strict=True) if rows else ((), (), ())
    return np.array(cases, dtype=object), np.array(errors, dtype=float), np.array(others, dtype=float)


def _sigma_without(cases: np.ndarray, errors: np.ndarray, others: np.ndarray, leave_out: str | None) -> float:
    """The maximum-likelihood structural σ [%] of the checks of every case but ``leave_out``."""
    kept = cases != leave_out
    return _likelihood_sigma_pct(errors[kept], others[kept])


def _likelihood_sigma_pct(errors: np.ndarray, others: np.ndarray) -> float:
    if not errors.size:
        return float("nan")
    # here, not with the module: the worker processes forked from it never need scipy.optimize (0.4 s)
    from scipy.optimize import minimize_scalar

    def negative_log_likelihood(sigma: float) -> float:
        variance = sigma**2 + others**2
        return float(np.sum(np.log(variance) + errors**2 / variance))

    return float(minimize_scalar(negative_log_likelihood, bounds=(0.0, 10.0), method="bounded").x)


def structural_table(outcomes: list[CaseOutcome]) -> dict[str, float]:
    """The structural σ [%] per key from every case (what ``simcore.uncertainty.STRUCTURAL_ERROR_PCT`` holds).
    Automatic and CVT boxes are pooled: the development sets hold too few CVTs with a truth to judge apart."""
    checks = [(o.case, _pooled(check)) for o in outcomes for check in o.intervals]
    return {key: structural_error_pct(checks, key) for key in sorted({c.structural_key for _, c in checks})}


def coverage(outcomes: list[CaseOutcome]) -> dict[str, dict[str, float]]:
    """Per development set and structural key (and over all): the share [%] of values whose truth lies inside
    the 95 % interval rebuilt with the structural σ left out of sample, and the mean half-width [%]."""
    checks = [(o.case, _pooled(check)) for o in outcomes for check in o.intervals]
    sets = {o.case: o.case_set for o in outcomes}
    # one estimate per case and key, not per value: a case's values share it (a campaign of 7 916 cases
    # holds 31 664 values, and each estimate reads every value of its key)
    left_out: dict[tuple[str, str], float] = {}
    for key in sorted({check.structural_key for _, check in checks}):
        key_errors = _key_errors(checks, key)
        for case in dict.fromkeys(key_errors[0]):
            left_out[case, key] = _sigma_without(*key_errors, case)
    rows: dict[str, list[tuple[bool, float]]] = {}
    for case, check in checks:
        structural = left_out[case, check.structural_key]
        half_width = Z_95 * float(np.sqrt(check.other_sigma_pct**2 + (0.0 if np.isnan(structural) else structural**2)))
        inside = abs(check.error_pct) <= half_width
        for group in (f"{sets[case]} {check.structural_key}", sets[case], "all"):
            rows.setdefault(group, []).append((inside, half_width))
    return {
        group: {"count": len(values), "coverage_pct": 100.0 * float(np.mean([v[0] for v in values])),
                "mean_half_width_pct": float(np.mean([v[1] for v in values]))}
        for group, values in sorted(rows.items())
    }


def _pooled(check: IntervalCheck) -> IntervalCheck:
    return check if check.structural_key != "cvt" else IntervalCheck(check.value, "automatic", check.error_pct,
                                                                      check.other_sigma_pct)
