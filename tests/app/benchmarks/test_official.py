"""The side-by-side benchmark's measurement of one whole process, and its refusal of a missing tool."""

import sys

import pytest

from app.benchmarks.official import main, timed_process


def test_a_process_is_timed_to_its_exit_with_its_own_peak_memory_and_exit_code():
    run = timed_process([sys.executable, "-c", "import sys, time; b = bytearray(300 * 2**20); time.sleep(0.2); sys.exit(3)"])
    assert run.returncode == 3
    assert run.wall_s >= 0.2
    assert 300 <= run.peak_mib < 600  # the 300 MiB it held, not this test process's


def test_a_missing_official_tool_is_named_before_anything_runs(tmp_path, capsys):
    missing = tmp_path / "co2mpas"
    with pytest.raises(SystemExit) as stopped:
        main(["--co2mpas", str(missing)])
    assert stopped.value.code == 2
    assert f"--co2mpas {missing}: no such executable" in capsys.readouterr().err
