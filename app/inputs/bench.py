"""Benchmark of the input layer, for ``co2ta bench``."""

from __future__ import annotations

import statistics
import time

from app.inputs import demo_path, load_input


def read_demo_ms(repeats: int = 5) -> float:
    """Median wall time [ms] to read and validate the shipped demo workbook (bytes in memory)."""
    data = demo_path().read_bytes()
    timings = []
    for _ in range(max(repeats, 1)):
        started = time.perf_counter()
        load_input(data, filename="co2mpas_conventional.xlsx")
        timings.append((time.perf_counter() - started) * 1000.0)
    return statistics.median(timings)
