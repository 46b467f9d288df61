"""Accuracy of the correlation on a folder of cases with known NEDC truth (``co2ta validate``).

Each case folder holds ``case.xlsx`` (a CO2MPAS-format input) and, where known, ``truth.json`` with
``nedc_h.combined`` / ``nedc_l.combined`` [g/km]. The error of a case is ``(predicted / truth − 1) · 100``;
the summary per NEDC-H and NEDC-L is the paper's table (Fontaras et al. 2018, Table 5).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

CYCLES = ("nedc_h", "nedc_l")
PHASES = ("udc", "eudc")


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

    def error_pct(self, cycle: str) -> float | None:
        return _relative_error_pct(self.predicted_g_km.get(cycle), self.truth_g_km.get(cycle))

    def phase_error_pct(self, cycle: str, phase: str) -> float | None:
        return _relative_error_pct(
            self.predicted_phases_g_km.get(cycle, {}).get(phase), self.truth_phases_g_km.get(cycle, {}).get(phase)
        )


def case_folders(root: Path) -> list[Path]:
    """Every folder under ``root`` (itself included) that holds a ``case.xlsx``, sorted."""
    return sorted(p.parent for p in Path(root).rglob("case.xlsx"))


def run_case(folder: Path) -> CaseOutcome:
    """Correlate one case folder; an input or model failure is reported, not raised."""
    from app.inputs import load_input_path
    from app.inputs.errors import InputErrors
    from simcore.correlate import correlate

    truth_file = folder / "truth.json"
    truth_doc = json.loads(truth_file.read_text()) if truth_file.exists() else {}
    truth = {c: (truth_doc.get(c) or {}).get("combined") for c in CYCLES}
    truth_phases = {
        c: {p: value for p in PHASES if (value := (truth_doc.get(c) or {}).get(p)) is not None} for c in CYCLES
    }
    try:
        result = correlate(load_input_path(folder / "case.xlsx", mode="declaration").to_simcore())
    except InputErrors as errors:
        return CaseOutcome(folder.name, {}, truth, "; ".join(e.message for e in errors.errors[:3]))
    except (ValueError, ArithmeticError) as error:
        return CaseOutcome(folder.name, {}, truth, f"model failed: {error}")
    results = {"nedc_h": result.nedc_h, "nedc_l": result.nedc_l}
    predicted = {c: r.co2_g_km if r is not None else None for c, r in results.items()}
    predicted_phases = {c: dict(r.phases_g_km) for c, r in results.items() if r is not None}
    return CaseOutcome(folder.name, predicted, truth, None, predicted_phases, truth_phases)


def validate(root: Path, workers: int | None = None, on_done: Callable[[CaseOutcome], None] | None = None) -> list[CaseOutcome]:
    """Run every case under ``root`` on a process pool (one per core by default)."""
    folders = case_folders(root)
    outcomes: list[CaseOutcome] = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for outcome in pool.map(run_case, folders):
            outcomes.append(outcome)
            if on_done:
                on_done(outcome)
    return outcomes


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
