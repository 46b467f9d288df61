"""The side-by-side benchmark: its measurement of one whole process, the predictions it reads from both tools,
and its refusal of a missing tool."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from app.benchmarks.official import co2ta_predictions, main, official_predictions
from app.data import demo_path

# A child counts its parent's memory until it executes its command: time it from a fresh interpreter that
# imports the benchmark and nothing else, as `python -m app.benchmarks.official` does, not from this one.
MEASURE = """
import dataclasses, json, os, sys
from app.benchmarks.official import timed_process
from app.process.procfs import peak_rss_bytes
run = timed_process([sys.executable, "-c", "import sys, time; b = bytearray(300 * 2**20); time.sleep(0.2); sys.exit(3)"])
print(json.dumps({**dataclasses.asdict(run), "parent_mib": peak_rss_bytes(os.getpid()) / 2**20}))
"""


def test_a_process_is_timed_to_its_exit_with_its_own_peak_memory_and_exit_code():
    completed = subprocess.run([sys.executable, "-c", MEASURE], capture_output=True, text=True, check=True, timeout=60)
    run = json.loads(completed.stdout)
    assert run["returncode"] == 3
    assert run["wall_s"] >= 0.2
    assert run["parent_mib"] < 50  # the benchmark's own process stays small
    assert 300 <= run["peak_mib"] < 340  # the 300 MiB it held and an interpreter, not the parent's memory


def test_a_missing_official_tool_is_named_before_anything_runs(tmp_path, capsys):
    missing = tmp_path / "co2mpas"
    with pytest.raises(SystemExit) as stopped:
        main(["--co2mpas", str(missing)])
    assert stopped.value.code == 2
    assert f"--co2mpas {missing}: no such executable" in capsys.readouterr().err


def test_a_round_count_below_one_is_refused_by_name(capsys):
    with pytest.raises(SystemExit) as stopped:
        main(["--co2mpas", sys.executable, "--co2ta-runs", "0"])
    assert stopped.value.code == 2
    assert "--co2ta-runs 0: must be at least 1" in capsys.readouterr().err


def test_the_official_predictions_are_read_from_its_summary_workbook():
    # the summary CO2MPAS 4.3.7 wrote for the shipped demo (co2mpas run co2mpas_conventional.xlsx, 2026-12-24)
    summary = Path(__file__).with_name("data") / "co2mpas-4.3.7-demo-summary.xlsx"
    predictions = official_predictions(summary)
    assert predictions["nedc_h"] == pytest.approx({"combined": 132.0761, "udc": 166.6373, "eudc": 112.0362}, abs=1e-4)
    assert predictions["nedc_l"] == pytest.approx({"combined": 149.7938, "udc": 172.5617, "eudc": 136.5921}, abs=1e-4)


def test_co2ta_predictions_come_from_its_own_run_of_the_workbook():
    predictions = co2ta_predictions(demo_path())
    assert set(predictions) == {"nedc_h", "nedc_l"}
    for cycle, declared in (("nedc_h", 160.58), ("nedc_l", 144.79)):
        assert predictions[cycle]["declared"] == pytest.approx(declared, abs=0.01)
        # the combined value lies between its urban and extra-urban parts
        assert predictions[cycle]["eudc"] < predictions[cycle]["combined"] < predictions[cycle]["udc"]


def test_an_official_run_that_exits_0_without_a_result_counts_as_failed(tmp_path, capsys):
    """CO2MPAS exits 0 when its model cannot run (seen here: a missing module): its 0.2 s must not be timed as a
    correlation, nor divided by co2ta's."""
    fake = tmp_path / "co2mpas"
    fake.write_text("#!/bin/sh\necho 'ModuleNotFoundError: No module named xlref' >&2\nexit 0\n")
    fake.chmod(0o755)
    main(["--co2mpas", str(fake), "--rounds", "1", "--co2ta-runs", "1"])
    printed = capsys.readouterr().out
    assert "official  every one of its 1 runs failed" in printed
    assert "× co2ta's time" not in printed
    assert "co2ta" in printed and "1 done" in printed
