"""``co2ta bench`` as a real process: one JSON object with the figures as numbers."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from sqlalchemy import func, select

from app.benchmarks.model import format_table, median_seconds
from app.benchmarks.service import server_timing_seconds
from app.db.models import Result

CO2TA = Path(sys.executable).with_name("co2ta")


@pytest.mark.slow
def test_bench_json_prints_one_object_of_numbers():
    completed = subprocess.run(
        [str(CO2TA), "bench", "--json", "--repeats", "2"],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    figures = json.loads(completed.stdout)
    for key in (
        "simulate_wltc_ms",
        "simulate_nedc_ms",
        "correlate_case_s",
        "peak_memory_mb",
        "read_xlsx_ms",
        "correlate_traced_peak_mb",
        "import_s",
    ):
        value = figures[key]
        assert isinstance(value, float) and 0.0 < value < 1e6, key
    # A WLTC is longer than an NEDC (1800 vs 1180 s) and a correlation simulates several cycles.
    assert figures["correlate_case_s"] * 1000.0 > figures["simulate_wltc_ms"]
    assert figures["correlate_traced_peak_mb"] < figures["peak_memory_mb"]
    # importing the model and its libraries takes longer than one correlation simulates a WLTC
    assert figures["import_s"] * 1000.0 > figures["simulate_wltc_ms"]
    assert figures["runs"] == {"simulate": 2, "correlate": 1}
    assert figures["machine"]["cpu_count"] >= 1 and figures["machine"]["python"].startswith("3.")
    table = format_table(figures)
    assert "simulate WLTC" in table and "target ≤ 5" in table and "import for run" in table


def test_median_seconds_times_each_run_after_a_warm_up():
    calls = []
    assert median_seconds(lambda: calls.append(1), 3) >= 0.0
    assert len(calls) == 4
    median_seconds(lambda: calls.append(1), 2, warm_up=False)
    assert len(calls) == 6


def test_the_service_bench_reads_the_durations_of_a_server_timing_header():
    header = 'validation;dur=4.5, persistence;desc="database";dur=2, cache, total;dur=7.25'
    assert server_timing_seconds(header) == pytest.approx({"validation": 0.0045, "persistence": 0.002, "total": 0.00725})
    assert server_timing_seconds("") == {}


@pytest.mark.slow
def test_service_bench_reports_latency_per_phase_and_jobs_against_the_model_time(database_url, session_factory):
    """``python -m app.benchmarks.service`` on its own small service: every phase prints its figures."""
    completed = subprocess.run(
        [sys.executable, "-m", "app.benchmarks.service", "--clients", "2", "--submissions", "5", "--warm-up", "2"]
        + ["--rate", "4", "6", "--settle", "0", "--model-runs", "1", "--database-url", database_url],
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    lines = completed.stdout.splitlines()
    assert "API alone: no worker runs meanwhile" in completed.stdout
    phases = [line for line in lines if "latency p50" in line]
    assert [line.split(":")[0] for line in phases][:2] == [
        "1 client, back to back",
        "2 clients, back to back (saturated)",
    ]
    assert phases[2].startswith("2 concurrent clients at 4.0/s in all (")
    assert phases[3].startswith("2 concurrent clients at 6.0/s in all (") and len(phases) == 4
    assert all(", 0 refused or failed," in line for line in phases)
    assert all("; of which validation + persistence in the submission process p50 " in line for line in phases)
    assert all(re.search(r": validation p50 [\d.]+ / p99 [\d.]+ ms, persistence p50 [\d.]+ / p99 [\d.]+ ms$", line)
               for line in phases)  # fmt: skip
    judged = [line for line in phases if " (target p99 ≤ 50 ms: " in line]
    assert judged == [phases[0], *phases[2:]]  # not the saturated phase: its latency is the line's length
    # each judged through HTTP, and its validation + persistence alone
    verdicts = [part for line in judged for part in line.split(" (target p99 ≤ 50 ms: ")[1:]]
    assert len(verdicts) == 2 * len(judged) and all(part.startswith(("met)", "missed)")) for part in verdicts)
    assert "warm-up: 2 submissions from one client, not counted" in lines
    (jobs,) = [line for line in lines if line.startswith("jobs: 22 succeeded, 0 not;")]
    assert "; target ≥ 90%: met);" in jobs or "; target ≥ 90%: missed);" in jobs
    assert any(line.startswith("CPU per job in the workers") for line in lines), completed.stdout
    with session_factory() as session:  # the bench's service ran on the database it was given
        assert session.scalar(select(func.count()).select_from(Result)) == 22


def test_the_reader_bench_times_both_libraries_on_the_same_cells_of_the_demo():
    completed = subprocess.run(
        [sys.executable, "-m", "app.benchmarks.inputs", "--json", "--repeats", "1"],
        capture_output=True, text=True, timeout=300, check=True,
    )
    (demo,) = json.loads(completed.stdout)["workbooks"]
    assert demo["file"].endswith("co2mpas_conventional.xlsx")
    for key in ("read_workbook_ms", "openpyxl_ms", "calamine_ms"):
        assert 0.0 < demo[key] < 1e5, key
    assert demo["differing_cells"] == 0  # calamine reads the values openpyxl reads


def test_cells_read_differently_are_counted_cell_by_cell():
    from app.benchmarks.inputs import differing_cells

    openpyxl = {"WLTP-H": [["times", None], [0, 1.5]], "Inputs.mt": [["fuel_type", "diesel"]]}
    assert differing_cells(openpyxl, {"WLTP-H": [["times", ""], [0.0, 1.5]], "Inputs.mt": [["fuel_type", "diesel"]]}) == 0
    assert differing_cells(openpyxl, {"WLTP-H": [["times", ""], [0.0, 1.25, 7]]}) == 4  # 1.25, the 7, 2 lost cells
