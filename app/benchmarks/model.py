"""Model benchmark for ``co2ta bench``: simulation and correlation times, memory, input reading.

The case is the shipped CO2MPAS demo input (or any input file), read through the input layer. Its
WLTP-H test calibrates the vehicle model; ``simulate`` then runs in-process on exactly the cycles the
correlation predicts: the theoretical WLTC of the vehicle's class and the type-approval NEDC. Each
figure is the median of repeated runs (simulate after one warm-up run).

``peak_memory_mb`` is the peak resident set size of this process after the correlation runs (it
includes the interpreter, the imported libraries and the workbook reading: what a worker process
needs); ``correlate_traced_peak_mb`` the peak of the memory one correlation allocates (tracemalloc).
``import_s`` is the median time a fresh interpreter takes to import what ``co2ta run`` imports
(``RUN_IMPORTS``), timed inside that interpreter, each run in a new process.
"""

from __future__ import annotations

import os
import platform
import resource
import statistics
import subprocess
import sys
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

TARGETS = {"simulate_wltc_ms": 5.0, "simulate_nedc_ms": 3.0, "correlate_case_s": 0.5}
RUN_IMPORTS = ("app.cli", "app.inputs", "app.correlation", "app.canonical", "app.reports.document")
"""The modules ``co2ta run FILE --json`` imports (``app.cli``'s ``run``), with all they import."""
MIN_SIMULATE_RUNS = 20
MIN_CORRELATE_RUNS = 5


def median_seconds(action: Callable[[], object], runs: int, warm_up: bool = True) -> float:
    """Median wall time [s] of ``runs`` calls of ``action``, after one untimed warm-up call if asked."""
    if warm_up:
        action()
    timings = []
    for _ in range(max(runs, 1)):
        started = time.perf_counter()
        action()
        timings.append(time.perf_counter() - started)
    return statistics.median(timings)


def run_import_statement() -> str:
    return f"import {', '.join(RUN_IMPORTS)}"


def import_seconds(runs: int) -> float:
    """Median wall time [s] of a fresh interpreter importing ``RUN_IMPORTS``, each run a new process."""
    timed = f"import time\nstarted = time.perf_counter()\n{run_import_statement()}\nprint(time.perf_counter() - started)"
    timings = [
        float(subprocess.run([sys.executable, "-c", timed], capture_output=True, text=True, check=True).stdout)
        for _ in range(max(runs, 1))
    ]
    return statistics.median(timings)


def machine() -> dict[str, object]:
    from threadpoolctl import threadpool_info

    from app.process.cores import usable_cores

    return {
        "cpu_count": os.cpu_count(),
        "usable_cpus": usable_cores(),
        "platform": platform.platform(),
        "processor": platform.machine(),
        "python": platform.python_version(),
        # BLAS threads compete with the other worker processes: the calibration fits slow down with > 1.
        "blas_threads": max((pool["num_threads"] for pool in threadpool_info()), default=None),
        # Other processes on the machine slow every figure down: the load at the end of the run says how much.
        "load_average_1min": os.getloadavg()[0],
    }


def _peak_rss_mb() -> float:
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    # Linux reports kibibytes, macOS bytes.
    return peak / 2**20 if sys.platform == "darwin" else peak / 2**10


def traced_peak_mb(action: Callable[[], object]) -> float:
    """Peak memory [MB] allocated while ``action`` runs, above what was allocated before."""
    tracemalloc.start()
    try:
        action()
        return tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()


def run_bench(input_path: Path | None = None, simulate_runs: int = MIN_SIMULATE_RUNS,
              correlate_runs: int = MIN_CORRELATE_RUNS) -> dict[str, object]:
    """All figures as one JSON-ready dict (times in the unit their key names)."""
    from app.benchmarks.inputs import read_demo_ms
    from app.inputs import demo_path, load_input_path
    from simcore.calibrate.vehicle import calibrate_vehicle
    from simcore.correlate import correlate, nedc_conditions, theoretical_wltc_conditions
    from simcore.simulate import simulate

    path = input_path or demo_path()
    case = load_input_path(path).to_simcore()
    model, _ = calibrate_vehicle(case.vehicle, case.wltp_h, "wltp_h")
    wltc, _ = theoretical_wltc_conditions(model, case.wltp_h, "wltp_h")
    nedc, nedc_cycle = nedc_conditions(model, case.nedc_h, "nedc_h", case.nedc_h_declared_g_km)

    figures: dict[str, object] = {
        "input": str(input_path) if input_path else path.name,
        "gearbox_type": case.vehicle.drivetrain.gearbox_type,
        "simulate_wltc_ms": 1000.0 * median_seconds(lambda: simulate(model, wltc), simulate_runs),
        "simulate_nedc_ms": 1000.0 * median_seconds(
            lambda: simulate(model, nedc, nedc_cycle.clutch_disengaged), simulate_runs
        ),
        # The calibration above has already run every code path of the correlation once.
        "correlate_case_s": median_seconds(lambda: correlate(case), correlate_runs, warm_up=False),
        "peak_memory_mb": _peak_rss_mb(),
        "correlate_traced_peak_mb": traced_peak_mb(lambda: correlate(case)),
    }
    figures["read_xlsx_ms"] = read_demo_ms(max(correlate_runs, 1))
    figures["import_s"] = import_seconds(correlate_runs)
    figures["runs"] = {"simulate": max(simulate_runs, 1), "correlate": max(correlate_runs, 1)}
    figures["targets"] = dict(TARGETS)
    figures["machine"] = machine()
    return figures


def format_table(figures: dict[str, object]) -> str:
    """The figures as a readable table, with the targets where there is one."""
    runs = figures["runs"]
    rows = [
        ("simulate WLTC", f"{figures['simulate_wltc_ms']:.2f} ms", f"median of {runs['simulate']}", "simulate_wltc_ms"),
        ("simulate NEDC", f"{figures['simulate_nedc_ms']:.2f} ms", f"median of {runs['simulate']}", "simulate_nedc_ms"),
        ("correlate case", f"{figures['correlate_case_s']:.3f} s", f"median of {runs['correlate']}", "correlate_case_s"),
        ("peak memory", f"{figures['peak_memory_mb']:.0f} MB", "process peak RSS", None),
        ("correlate alloc", f"{figures['correlate_traced_peak_mb']:.1f} MB", "tracemalloc peak", None),
        ("read demo xlsx", f"{figures['read_xlsx_ms']:.0f} ms", "median", None),
        ("import for run", f"{figures['import_s']:.3f} s", "fresh interpreter", None),
    ]
    lines = [f"{'input':<16}{figures['input']} ({figures['gearbox_type']} gearbox)"]
    for label, value, note, key in rows:
        target = ""
        if key is not None:
            met = figures[key] <= TARGETS[key]
            target = f"target ≤ {TARGETS[key]:g} {'ok' if met else 'MISSED'}"
        lines.append(f"{label:<16}{value:>10}  {note:<18}{target}")
    info = figures["machine"]
    lines.append(f"{'machine':<16}{info['cpu_count']} CPUs, {info['platform']}, Python {info['python']}, "
                 f"load {info['load_average_1min']:.2f}, BLAS threads {info['blas_threads']}")
    return "\n".join(lines)
