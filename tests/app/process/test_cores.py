"""The default number of worker, submission and validation processes is the number of cores this
process may use: its CPU affinity, and its cgroup's CPU quota where one is set."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from app.process.cores import cgroup_cpu_quota, own_cgroup, usable_cores


def test_a_process_pinned_to_one_core_uses_one():
    pinned = subprocess.run(
        [sys.executable, "-c",
         "import os; os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})\n"
         "from app.process.cores import usable_cores; print(usable_cores())"],
        capture_output=True, text=True, timeout=60, check=True,
    )
    assert int(pinned.stdout) == 1
    assert usable_cores(Path("/nonexistent")) == len(os.sched_getaffinity(0))


def test_the_smallest_cpu_quota_on_the_way_to_the_cgroup_root_limits_the_cores(tmp_path):
    folder = tmp_path / "system.slice" / "co2ta.service"
    folder.mkdir(parents=True)
    cgroup = "/system.slice/co2ta.service"
    assert cgroup_cpu_quota(tmp_path, cgroup) is None
    (tmp_path / "cpu.max").write_text("max 100000\n")
    assert cgroup_cpu_quota(tmp_path, cgroup) is None
    (folder / "cpu.max").write_text("50000 100000\n")  # half a core
    assert cgroup_cpu_quota(tmp_path, cgroup) == 0.5
    (folder / "cpu.max").write_text("150000 100000\n")
    (tmp_path / "system.slice" / "cpu.max").write_text("300000 100000\n")
    assert cgroup_cpu_quota(tmp_path, cgroup) == 1.5
    (tmp_path / "cpu.max").write_text("100000 100000\n")
    assert cgroup_cpu_quota(tmp_path, cgroup) == 1.0


def test_this_process_is_limited_by_the_quota_of_its_own_cgroup(tmp_path):
    cgroup = own_cgroup()
    if cgroup is None:
        pytest.skip("this machine has no cgroup v2 hierarchy")
    folder = tmp_path / cgroup.lstrip("/")
    folder.mkdir(parents=True, exist_ok=True)
    assert usable_cores(tmp_path) == len(os.sched_getaffinity(0))
    (folder / "cpu.max").write_text("50000 100000\n")
    assert usable_cores(tmp_path) == 1
