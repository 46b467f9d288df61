"""The side-by-side benchmark's measurement of one whole process, and its refusal of a missing tool."""

import json
import subprocess
import sys

import pytest

from app.benchmarks.official import main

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
