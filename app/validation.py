"""Accuracy of the correlation on a folder of cases with known NEDC truth (``co2ta validate``).

Each case folder holds ``case.xlsx`` (a CO2MPAS-format input) and, where known, ``truth.json`` with
``nedc_h.combined`` / ``nedc_l.combined`` [g/km]. The error of a case is ``(predicted / truth − 1) · 100``;
the summary per NEDC-H and NEDC-L is the paper's table (Fontaras et al. 2018, Table 5).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CYCLES = ("nedc_h", "nedc_l")


@dataclass(frozen=True)
class CaseOutcome:
    case: str
    predicted_g_km: dict[str, float | None]
    truth_g_km: dict[str, float | None]
    error: str | None = None

    def error_pct(self, cycle: str) -> float | None:
        predicted, truth = self.predicted_g_km.get(cycle), self.truth_g_km.get(cycle)
        if predicted is None or not truth:
            return None
        return (predicted / truth - 1.0) * 100.0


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
    try:
        result = correlate(load_input_path(folder / "case.xlsx", mode="declaration").to_simcore())
    except InputErrors as errors:
        return CaseOutcome(folder.name, {}, truth, "; ".join(e.message for e in errors.errors[:3]))
    except (ValueError, ArithmeticError) as error:
        return CaseOutcome(folder.name, {}, truth, f"model failed: {error}")
    predicted = {"nedc_h": result.nedc_h.co2_g_km, "nedc_l": result.nedc_l.co2_g_km if result.nedc_l else None}
    return CaseOutcome(folder.name, predicted, truth)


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
        if errors.size == 0:
            continue
        q25, q75 = np.percentile(errors, [25, 75])
        table[cycle] = {
            "count": int(errors.size),
            "mean_pct": float(errors.mean()),
            "std_pct": float(errors.std(ddof=1)) if errors.size > 1 else 0.0,
            "min_pct": float(errors.min()),
            "max_pct": float(errors.max()),
            "within_2_5_pct": float(np.mean(np.abs(errors) <= 2.5) * 100.0),
            "within_4_pct": float(np.mean(np.abs(errors) <= 4.0) * 100.0),
            "iqr_pct": float(q75 - q25),
        }
    return table
