"""``co2ta run`` beside the official tool on the same workbook, whole processes, in one run.

    python -m app.benchmarks.official --co2mpas PATH/TO/co2mpas [FILE.xlsx] [--rounds 3] [--co2ta-runs 3] [--json]

Each round runs ``co2ta run FILE --json`` ``--co2ta-runs`` times, then ``co2mpas run FILE`` once (into a
temporary output folder), so that both tools see the same drift of the machine's pace. Every process is
timed from its start to its exit and its peak resident memory read from the kernel (``os.wait4``). It
prints the median wall time and peak of each tool, their range, and the ratio of the medians: the figure
the speed target names (the official tool at least 70× slower on the shipped demo). Beside them, what each
tool predicts for the workbook's NEDCs (co2ta's ``--json`` document from one more, untimed run; the
official tool's summary workbook of its last run) and the declared values.

A child forked from this process counts this process's resident memory as its own until it executes its
command, so this module imports nothing heavy: ``parent_peak_mib``, printed with the figures, is the floor
below which no child's peak can be read.

The official tool is not a dependency of co2ta: it is installed apart (CO2MPAS 4.3.7 needs numpy 1.26,
scipy 1.11, scikit-learn 1.3, pandas 2.1 and xlref in its own virtualenv) and named by ``--co2mpas``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from app.benchmarks.model import machine
from app.data import demo_path
from app.process.procfs import peak_rss_bytes

NEDC_CYCLES = ("nedc_h", "nedc_l")
OFFICIAL_FIELDS = {"value": "combined", "UDC": "udc", "EUDC": "eudc"}
"""The official summary's fields of a predicted NEDC, by the names this benchmark gives them."""


@dataclass(frozen=True)
class ProcessRun:
    wall_s: float
    peak_mib: float
    returncode: int
    # The official tool exits 0 when its model fails (a missing dependency, a broken input): a run counts as
    # done only where it wrote its summary workbook.
    produced_result: bool = True

    @property
    def failed(self) -> bool:
        return self.returncode != 0 or not self.produced_result


def timed_process(command: list[str], cwd: Path | None = None) -> ProcessRun:
    """Wall time from spawn to exit and the peak resident set size of one process (output discarded)."""
    started = time.perf_counter()
    process = subprocess.Popen(command, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - started
    process.returncode = os.waitstatus_to_exitcode(status)  # reaped here: Popen must not wait for it again
    return ProcessRun(wall, usage.ru_maxrss / 1024.0, process.returncode)


def _summary(runs: list[ProcessRun]) -> dict[str, object]:
    """The runs' times and peak memory; the times of the runs that did their job (None where none did)."""
    done = [run for run in runs if not run.failed]
    walls = [run.wall_s for run in done]
    return {
        "runs": len(runs),
        "median_s": statistics.median(walls) if walls else None,
        "min_s": min(walls) if walls else None,
        "max_s": max(walls) if walls else None,
        "peak_mib": max(run.peak_mib for run in done) if done else None,
        "failed": len(runs) - len(done),
    }


def co2ta_run_command(workbook: Path) -> list[str]:
    return [sys.executable, "-m", "app.cli", "run", str(workbook), "--json"]


def co2ta_predictions(workbook: Path) -> dict[str, dict[str, float | None]]:
    """Per NEDC of the workbook: co2ta's combined, UDC and EUDC CO2 and the declared value [g/km]."""
    completed = subprocess.run(co2ta_run_command(workbook), capture_output=True, check=True)
    document = json.loads(completed.stdout)
    return {
        cycle: {"combined": result["co2_g_km"], **result["phases_g_km"], "declared": result["declared_g_km"]}
        for cycle in NEDC_CYCLES
        if (result := document.get(cycle))
    }


def official_predictions(summary: Path) -> dict[str, dict[str, float]]:
    """Per NEDC: the official tool's predicted combined, UDC and EUDC CO2 [g/km], from its summary workbook.

    The summary's first four rows name each column (cycle, stage, kind, field), each name written once over
    the columns it spans; below them, the first row with numbers holds the file's values.
    """
    from openpyxl import load_workbook

    rows = list(load_workbook(summary, read_only=True, data_only=True)["summary"].iter_rows(values_only=True))
    spans = [_filled_forward(row) for row in rows[:3]]
    values = next(row for row in rows[4:] if any(isinstance(cell, int | float) for cell in row))
    predictions: dict[str, dict[str, float]] = {}
    for column, field in enumerate(rows[3]):
        cycle, stage, kind = (span[column] for span in spans)
        if cycle in NEDC_CYCLES and (stage, kind) == ("prediction", "output") and field in OFFICIAL_FIELDS:
            predictions.setdefault(cycle, {})[OFFICIAL_FIELDS[field]] = float(values[column])
    return predictions


def _filled_forward(row: tuple[object, ...]) -> list[object]:
    filled, last = [], None
    for cell in row:
        last = cell if cell is not None else last
        filled.append(last)
    return filled


def side_by_side(co2mpas: Path, workbook: Path, rounds: int, co2ta_runs: int) -> dict[str, object]:
    parent_peak_mib = peak_rss_bytes(os.getpid()) / 2**20
    ours: list[ProcessRun] = []
    official: list[ProcessRun] = []
    co2ta_command = co2ta_run_command(workbook)
    with tempfile.TemporaryDirectory(prefix="co2mpas-") as folder:
        for round_number in range(rounds):
            ours.extend(timed_process(co2ta_command) for _ in range(co2ta_runs))
            # its cache and key folders default to the working directory: keep them in the temporary one
            output = Path(folder) / f"round-{round_number}"
            output.mkdir()
            run = timed_process([str(co2mpas), "run", str(workbook), "-O", str(output)], cwd=output)
            official.append(replace(run, produced_result=any(output.glob("*summary.xlsx"))))
        # read after every timed run, so that no process starts from a parent grown by openpyxl
        summaries = sorted(Path(folder).glob("round-*/*summary.xlsx"))
        reference_predictions = official_predictions(summaries[-1]) if summaries else {}
    co2ta, reference = _summary(ours), _summary(official)
    return {
        "workbook": str(workbook),
        "parent_peak_mib": parent_peak_mib,
        "co2ta": co2ta,
        "official": reference,
        "official_over_co2ta": (reference["median_s"] / co2ta["median_s"]
                                if reference["median_s"] is not None and co2ta["median_s"] is not None else None),
        "predictions_g_km": {"co2ta": co2ta_predictions(workbook), "official": reference_predictions},
        "machine": machine(),
        "runs": [{"tool": "co2ta", **asdict(run)} for run in ours] + [{"tool": "official", **asdict(run)} for run in official],
    }


def format_table(figures: dict[str, object]) -> str:
    lines = [f"{Path(figures['workbook']).name}, whole processes (os.wait4)"]
    for name in ("co2ta", "official"):
        row = figures[name]
        if row["median_s"] is None:
            lines.append(f"  {name:<9} every one of its {row['runs']} runs failed (an exit status other than 0, or "
                         "no result written): run it alone to see why")
            continue
        lines.append(f"  {name:<9} {row['median_s']:8.3f} s median ({row['min_s']:.3f}–{row['max_s']:.3f}) of "
                     f"{row['runs'] - row['failed']} done, peak {row['peak_mib']:.0f} MiB, {row['failed']} failed")
    if figures["official_over_co2ta"] is not None:
        lines.append(f"  the official tool takes {figures['official_over_co2ta']:.0f}× co2ta's time "
                     f"(load {figures['machine']['load_average_1min']:.2f}; no peak reads below this process's "
                     f"{figures['parent_peak_mib']:.0f} MiB)")
    predictions = figures["predictions_g_km"]
    for cycle in NEDC_CYCLES:
        ours, theirs = predictions["co2ta"].get(cycle), predictions["official"].get(cycle)
        if ours is None:
            continue
        official = f"{theirs['combined']:.2f} ({theirs['udc']:.2f} / {theirs['eudc']:.2f})" if theirs else "none"
        declared = f"{ours['declared']:.2f}" if ours["declared"] is not None else "none"
        lines.append(f"  {cycle.upper().replace('_', '-')} [g/km] (UDC / EUDC): co2ta {ours['combined']:.2f} "
                     f"({ours['udc']:.2f} / {ours['eudc']:.2f}), official {official}, declared {declared}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("workbook", nargs="?", type=Path, default=None, help="input workbook [the shipped demo]")
    parser.add_argument("--co2mpas", type=Path, required=True, help="the official tool's co2mpas executable")
    parser.add_argument("--rounds", type=int, default=3, help="rounds of co2ta runs followed by one official run")
    parser.add_argument("--co2ta-runs", type=int, default=3, help="co2ta runs in each round")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    options = parser.parse_args(argv)
    if not options.co2mpas.is_file():
        parser.error(f"--co2mpas {options.co2mpas}: no such executable")
    for name in ("rounds", "co2ta_runs"):
        if getattr(options, name) < 1:
            parser.error(f"--{name.replace('_', '-')} {getattr(options, name)}: must be at least 1")
    figures = side_by_side(options.co2mpas, (options.workbook or demo_path()).resolve(), options.rounds, options.co2ta_runs)
    print(json.dumps(figures, indent=1) if options.json else format_table(figures))


if __name__ == "__main__":
    main()
