"""``co2ta bench`` as a real process: one JSON object with the figures as numbers."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from app.bench import format_table, median_seconds

CO2TA = Path(sys.executable).with_name("co2ta")


@pytest.mark.slow
def test_bench_json_prints_one_object_of_numbers():
    completed = subprocess.run(
        [str(CO2TA), "bench", "--json", "--repeats", "2"], capture_output=True, text=True, timeout=300, check=True
    )
    figures = json.loads(completed.stdout)
    for key in ("simulate_wltc_ms", "simulate_nedc_ms", "correlate_case_s", "peak_memory_mb", "read_xlsx_ms",
                "correlate_traced_peak_mb"):
        value = figures[key]
        assert isinstance(value, float) and 0.0 < value < 1e6, key
    # A WLTC is longer than an NEDC (1800 vs 1180 s) and a correlation simulates several cycles.
    assert figures["correlate_case_s"] * 1000.0 > figures["simulate_wltc_ms"]
    assert figures["correlate_traced_peak_mb"] < figures["peak_memory_mb"]
    assert figures["runs"] == {"simulate": 2, "correlate": 1}
    assert figures["machine"]["cpu_count"] >= 1 and figures["machine"]["python"].startswith("3.")
    table = format_table(figures)
    assert "simulate WLTC" in table and "target ≤ 5" in table


def test_median_seconds_times_each_run_after_a_warm_up():
    calls = []
    assert median_seconds(lambda: calls.append(1), 3) >= 0.0
    assert len(calls) == 4
    median_seconds(lambda: calls.append(1), 2, warm_up=False)
    assert len(calls) == 6
