"""Every constant of the model fitted on development data, and its choice with one set left out
(``co2ta constants ROOT``).

A constant chosen by the best figure on every set at once is an in-sample figure. Each constant here is
listed with the data it was fitted on; the two that trade one set against another are chosen again with each
shared set left out, from the others alone, and judged on the set left out:

* ``simcore.co2.OFFICIAL_SHAPE_WEIGHT``: the share of the official tool's map shape in the prior of a fit
  from the bags alone (without a usable engine-load column). The development sets hold two physics whose
  maps differ in exactly that shape, so the weight that suits one misses the other: the table shows how much.
* the load-signal thresholds (``simcore.calibrate.co2.MIN_LOAD_SIGNAL_R2`` and ``IDLE_AGREEMENT_RATIO``): per
  set, the evidence each reading of its load column gave. From the other sets, the idle threshold is the
  midpoint (in log) between their right and their wrong readings' idle ratios; the R² threshold the midpoint
  between their right readings and the wrong ones that idle threshold lets through (a wrong reading the idle
  rejects asks nothing of the R²; where the idle rejects every wrong one, the R² is not bound by them and the
  shipped limit judges, which is then the limit below which the map does not explain a column well enough to
  shape it). The table says whether they sort the left-out set's readings right. Which reading is right for a
  set is how that set's column was made (``KNOWN_COLUMN_FORMS``, from the sets' READMEs).

The weight is set in each case's process before its calibration (``_run_case``): the model reads it there.
"""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import simcore.calibrate.co2 as co2_calibration
import simcore.co2 as co2_map
from app.inputs import load_input_path
from app.validation import CYCLES, case_folders
from simcore.calibrate.engine_speed import LOCKED_SLIP_SHARE
from simcore.calibrate.shifting import ACCELERATION_BANDS_MS2, MIN_TIMES_IN_GEAR_S, VELOCITY_BANDS_KMH
from simcore.calibrate.vehicle import CO2_PHASE_ERROR_LIMIT_PCT
from simcore.correlate import correlate
from simcore.uncertainty import STRUCTURAL_ERROR_PCT

WEIGHT_GRID = (0.0, 0.2, 0.5, 0.8, 1.0)
# The reading each shared set's load column is made in (None: no fuel form; the column must be left out).
KNOWN_COLUMN_FORMS = {
    "co2mpas-physics-cases": "fuel_rate",
    "load-signal-cases/per-revolution": "fuel_per_revolution",
    "load-signal-cases/torque": None,
}

FITTED_CONSTANTS = (
    ("simcore.co2.OFFICIAL_SHAPE_WEIGHT", lambda: co2_map.OFFICIAL_SHAPE_WEIGHT,
     "dev-cases and the official vehicles without a usable load column (none, torque)",
     "NEDC mean and σ on both; with one set left out: the table below"),
    ("simcore.calibrate.co2.SHAPE_FAMILY_CHI2_95", lambda: co2_calibration.SHAPE_FAMILY_CHI2_95,
     "none: the 95 % quantile of χ² with one degree of freedom",
     "the prior odds of the official map against the blend, exp(−3.841/2): the two shapes weigh the same where a "
     "family's bags favour the official one by it (each test's evidence over its fit's dispersion)"),
    ("simcore.calibrate.co2.SHAPE_PRIOR_SIGMA", lambda: co2_calibration.SHAPE_PRIOR_SIGMA,
     "the spread between the official tool's default maps and an indicated-efficiency map",
     "set to cover both families (physics, not a fit); used only with a load column"),
    ("simcore.calibrate.co2 priors a/l/t σ (0.1, 1.0, 1.5)", lambda: (0.1, 1.0, 1.5),
     "the official tool's engine-type defaults and their bounds",
     "wide against what the bags inform (posterior/prior widths in every report)"),
    ("simcore.calibrate.co2.BLOCK_SIGMA_RELATIVE", lambda: co2_calibration.BLOCK_SIGMA_RELATIVE,
     "co2mpas-physics-cases (load column)", "the bags keep the totals: block misfit of the right reading ≤ 5 %"),
    ("simcore.calibrate.co2.IDLE_CONTINUITY_SIGMA_RELATIVE", lambda: co2_calibration.IDLE_CONTINUITY_SIGMA_RELATIVE,
     "dev-cases (maps continuous at idle)", "kept only where the likelihood-ratio test on the bags allows it"),
    ("simcore.calibrate.co2.CONTINUITY_CURVATURE_SIGMA", lambda: co2_calibration.CONTINUITY_CURVATURE_SIGMA,
     "dev-cases (the only set whose fits keep the idle continuity)",
     "a weak prior, 10× the engine types' spread: the dev NEDC is the same from 3× on; the other sets do not use it"),
    ("simcore.calibrate.co2.MIN_LOAD_SIGNAL_R2", lambda: co2_calibration.MIN_LOAD_SIGNAL_R2,
     "physics, per-revolution and torque sets", "midpoint rule against the wrong readings the idle lets through, one set left out: the table below"),
    ("simcore.calibrate.co2.IDLE_AGREEMENT_RATIO", lambda: co2_calibration.IDLE_AGREEMENT_RATIO,
     "physics, per-revolution and torque sets", "midpoint rule (in log) with one set left out: the table below"),
    ("simcore.calibrate.co2.MIN_IDLE_SAMPLES", lambda: co2_calibration.MIN_IDLE_SAMPLES,
     "none: the idle seconds needed to judge a column's idle (without them, or a declared idle, it is left out)",
     "not fitted; the official files' start-stop engines idle 13-36 s in a WLTP, the others 241-249 s"),
    ("simcore.calibrate.co2.MIN_FUEL_CUT_SAMPLES", lambda: co2_calibration.MIN_FUEL_CUT_SAMPLES,
     "none: the fuel cut-off seconds a column's zero is read on (fewer: the column is read as it is)",
     "not fitted; the official files' WLTP tests have 113-267 such seconds, on each of which every column reads 0"),
    ("simcore.calibrate.co2.MAX_LOAD_SIGNAL_LAG_S", lambda: co2_calibration.MAX_LOAD_SIGNAL_LAG_S,
     "none: a logger's delay against the dyno (a second or two)", "not fitted: the range searched; every shared "
     "column is found at 0 s, a column made 2 s late at 2 s (the lag found is in each report)"),
    ("simcore.calibrate.vehicle.CO2_PHASE_ERROR_LIMIT_PCT", lambda: CO2_PHASE_ERROR_LIMIT_PCT,
     "the bags' measurement uncertainty (±0.5-1 %)", "not fitted; co2ta checks gives its false alarms and detection"),
    ("simcore.calibrate.engine_speed.LOCKED_SLIP_SHARE", lambda: LOCKED_SLIP_SHARE,
     "the engine-speed noise (±10 rpm) and the cruise slip of converters not locked (1-2 %, dev-cases)",
     "physics, not a fit: between the two; the physics sets show no slip in any gear"),
    ("simcore.calibrate.shifting.MIN_TIMES_IN_GEAR_S", lambda: MIN_TIMES_IN_GEAR_S,
     "none: the range tried", "each vehicle's minimum time in gear chosen on its own WLTP by the engine speed it reproduces"),
    ("simcore.calibrate.shifting operating classes",
     lambda: (VELOCITY_BANDS_KMH, ACCELERATION_BANDS_MS2),
     "none: set before the first fit (20 km/h bands; braking, steady, accelerating at ±0.1 m/s²), not tried against others",
     "the operating classes an automatic's WLTP seconds are weighted in towards the NEDC's; narrower classes "
     "(10 km/h, or five acceleration classes) gave the dev automatics a UDC σ of 3.17 and 2.64 % against 2.49 %"),
    ("simcore.uncertainty.STRUCTURAL_ERROR_PCT", lambda: STRUCTURAL_ERROR_PCT,
     "every shared set (joint maximum likelihood beside the other sources); quality_check_failed: the shared "
     "cases broken one way at a time (none as given fails a check)",
     "co2ta validate prints it and each set left out, co2ta checks the failed-check term; "
     "tests/app/test_structural_constants.py and tests/app/evidence/test_check_corpus.py hold them to that"),
)


@dataclass(frozen=True)
class CaseRun:
    """One case at one weight: its NEDC errors [%] and the evidence of its load-column readings."""

    case_set: str
    case: str
    weight: float
    errors_pct: tuple[float, ...]
    readings: dict[str, tuple[float, float | None]]  # form → (explained share, idle ratio)


def _run_case(folder: Path, case_set: str, weight: float) -> CaseRun:
    co2_map.OFFICIAL_SHAPE_WEIGHT = weight
    case = load_input_path(folder / "case.xlsx", mode="declaration").to_simcore()
    result = correlate(case)
    truth_file = folder / "truth.json"
    truth = json.loads(truth_file.read_text()) if truth_file.exists() else {}
    errors = []
    for cycle in CYCLES:
        predicted, true = getattr(result, cycle), (truth.get(cycle) or {}).get("combined")
        if predicted is not None and true:
            errors.append((predicted.co2_g_km / true - 1.0) * 100.0)
    readings = {}
    for report in result.calibrations.values():
        for name, value in report.parameters.items():
            if name.startswith("co2_load_signal_r2_"):
                form = name.removeprefix("co2_load_signal_r2_")
                readings[form] = (value, report.parameters.get(f"co2_load_signal_idle_ratio_{form}"))
        break  # the first test's readings speak for the column
    return CaseRun(case_set, folder.name, weight, tuple(errors), readings)


def run_grid(root: Path, workers: int = 2) -> list[CaseRun]:
    folders = case_folders(root)
    sets = [str(folder.parent.relative_to(root)) for folder in folders]
    jobs = [(folder, case_set, weight) for weight in WEIGHT_GRID for folder, case_set in zip(folders, sets, strict=True)]
    with ProcessPoolExecutor(workers, max_tasks_per_child=None) as pool:
        return list(pool.map(_run_case, *zip(*jobs, strict=True)))


def _shipped_weight() -> float:
    """The grid weight nearest the shipped one."""
    return min(WEIGHT_GRID, key=lambda w: abs(w - co2_map.OFFICIAL_SHAPE_WEIGHT))


def _errors(runs: list[CaseRun], sets: set[str], weight: float) -> np.ndarray:
    return np.array([e for run in runs if run.case_set in sets and run.weight == weight for e in run.errors_pct])


def _score(errors: np.ndarray) -> float:
    """Root mean square error [%]: bias and spread alike."""
    return float(np.sqrt(np.mean(errors**2))) if errors.size else np.inf


def weight_table(runs: list[CaseRun]) -> list[dict]:
    """Per set left out: the weight chosen on the others and the left-out set's errors at it and at the shipped one."""
    sets = sorted({run.case_set for run in runs})
    rows = []
    for left_out in sets:
        others = set(sets) - {left_out}
        chosen = min(WEIGHT_GRID, key=lambda w: _score(_errors(runs, others, w)))
        at_chosen = _errors(runs, {left_out}, chosen)
        shipped = _errors(runs, {left_out}, _shipped_weight())
        rows.append({"left_out": left_out, "chosen_weight": chosen, "n": int(at_chosen.size),
                     "mean_pct": float(at_chosen.mean()) if at_chosen.size else np.nan,
                     "std_pct": float(at_chosen.std()) if at_chosen.size else np.nan,
                     "shipped_mean_pct": float(shipped.mean()) if shipped.size else np.nan,
                     "shipped_std_pct": float(shipped.std()) if shipped.size else np.nan})
    return rows


def _midpoint(wrong: list[float], right: list[float], log: bool = False) -> float | None:
    if not wrong or not right:
        return None
    if log:
        return float(np.exp(0.5 * (np.log(max(wrong)) + np.log(min(right)))))
    return 0.5 * (max(wrong) + min(right))


def _idle_agrees(idle: float | None, threshold: float | None) -> bool:
    """Whether an idle ratio lies within ×/÷ ``threshold`` of 1 (a reading without one, or no threshold: yes)."""
    return idle is None or threshold is None or max(idle, 1.0 / idle) <= threshold


def threshold_table(runs: list[CaseRun]) -> list[dict]:
    """Per load-column set left out: the R² and idle thresholds from the others and whether they sort its readings."""
    shipped = [run for run in runs if run.weight == _shipped_weight() and run.case_set in KNOWN_COLUMN_FORMS and run.readings]
    rows = []
    for left_out in sorted({run.case_set for run in shipped}):
        r2_right, r2_wrong, idle_right, idle_wrong = [], [], [], []
        for run in shipped:
            if run.case_set == left_out:
                continue
            for form, (r2, idle) in run.readings.items():
                right = form == KNOWN_COLUMN_FORMS[run.case_set]
                if right:
                    r2_right.append(r2)
                else:
                    r2_wrong.append((r2, idle))
                if idle is not None:
                    # the idle test is symmetric in log: distance from 1 as a ratio ≥ 1
                    (idle_right if right else idle_wrong).append(max(idle, 1.0 / idle))
        # a wrong idle ratio is far from 1, a right one near it: the threshold lies between them
        idle_threshold = _midpoint(idle_right, idle_wrong, log=True) if idle_right and idle_wrong else None

        r2_threshold = _midpoint([r2 for r2, idle in r2_wrong if _idle_agrees(idle, idle_threshold)], r2_right)
        judging_r2 = co2_calibration.MIN_LOAD_SIGNAL_R2 if r2_threshold is None else r2_threshold
        sorted_right = True
        for run in (r for r in shipped if r.case_set == left_out):
            for form, (r2, idle) in run.readings.items():
                kept = r2 >= judging_r2 and _idle_agrees(idle, idle_threshold)
                sorted_right &= kept == (form == KNOWN_COLUMN_FORMS[left_out])
        rows.append({"left_out": left_out, "r2_threshold": r2_threshold, "idle_ratio_threshold": idle_threshold,
                     "sorts_left_out_right": sorted_right})
    return rows


def format_tables(runs: list[CaseRun]) -> str:
    lines = ["constants fitted on development data", f"{'constant':<58}{'value':<28}fitted on / how chosen"]
    for name, value, data, how in FITTED_CONSTANTS:
        lines.append(f"{name:<58}{str(value()):<28} {data}; {how}")
    lines += ["", "OFFICIAL_SHAPE_WEIGHT with one set left out (chosen on the others by RMS NEDC error; "
              f"shipped {co2_map.OFFICIAL_SHAPE_WEIGHT:g})",
              f"{'set left out':<36}{'chosen':>8}{'n':>5}{'mean %':>9}{'σ %':>7}{'shipped mean %':>16}{'σ %':>7}"]
    for row in weight_table(runs):
        lines.append(f"{row['left_out']:<36}{row['chosen_weight']:>8g}{row['n']:>5}{row['mean_pct']:>+9.2f}"
                     f"{row['std_pct']:>7.2f}{row['shipped_mean_pct']:>+16.2f}{row['shipped_std_pct']:>7.2f}")
    lines += ["", "load-signal thresholds with one set left out (the idle: midpoint between the others' right and wrong "
              "readings; the R²: midpoint between their right readings and the wrong ones that idle lets through, "
              f"'–' where it lets none through and the shipped limit judges; shipped R² {co2_calibration.MIN_LOAD_SIGNAL_R2:g}, "
              f"idle ×/÷ {co2_calibration.IDLE_AGREEMENT_RATIO:g})",
              f"{'set left out':<36}{'R² threshold':>14}{'idle ×/÷':>10}  sorts the left-out set's readings right"]
    for row in threshold_table(runs):
        r2 = f"{row['r2_threshold']:.4f}" if row["r2_threshold"] is not None else "–"
        idle = f"{row['idle_ratio_threshold']:.2f}" if row["idle_ratio_threshold"] is not None else "–"
        lines.append(f"{row['left_out']:<36}{r2:>14}{idle:>10}  {'yes' if row['sorts_left_out_right'] else 'NO'}")
    lines += ["", "readings of each set's load column (explained share, idle over the declared idle, raised while cold), shipped weight:"]
    for run in runs:
        if run.weight == _shipped_weight() and run.readings:
            cells = "; ".join(f"{form} {r2:.4f}" + (f", idle {idle:.2f}" if idle is not None else "")
                              for form, (r2, idle) in run.readings.items())
            lines.append(f"  {run.case_set + '/' + run.case:<52}{cells}")
    return "\n".join(lines)
