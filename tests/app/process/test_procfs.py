"""The /proc readers the benchmarks and the service tests use, on real processes."""

from __future__ import annotations

import os
import subprocess
import sys

from app.process.procfs import (
    child_pids,
    command_line,
    cpu_seconds,
    descendant_pids,
    peak_rss_bytes,
    pss_bytes,
    rss_bytes,
    tree_cpu_seconds,
)

NO_SUCH_PROCESS = 2**22 + 12345


def test_cpu_seconds_grow_with_work():
    before = cpu_seconds(os.getpid())
    sum(range(3_000_000))
    assert cpu_seconds(os.getpid()) > before > 0


def test_a_tree_of_processes_is_found_and_measured():
    # a child that starts a grandchild, which burns CPU and then waits to be stopped
    grandchild = "import sys; sum(range(20_000_000)); sys.stdout.write('busy\\n'); sys.stdout.flush(); sys.stdin.read()"
    child = (
        "import subprocess, sys; "
        f"g = subprocess.Popen([sys.executable, '-c', {grandchild!r}], stdin=subprocess.PIPE, stdout=sys.stdout); "
        "sys.stdin.read(); g.stdin.close(); g.wait()"
    )
    with subprocess.Popen(
        [sys.executable, "-c", child], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    ) as process:
        assert process.stdout.readline() == "busy\n"
        (grandchild_pid,) = child_pids(process.pid)
        assert child_pids(grandchild_pid) == []
        assert command_line(grandchild_pid).startswith(sys.executable.encode() + b"\0-c\0import sys; sum(")
        assert descendant_pids(process.pid) == [grandchild_pid]
        assert {process.pid, grandchild_pid} <= set(descendant_pids(os.getpid()))
        assert tree_cpu_seconds(process.pid) >= cpu_seconds(grandchild_pid) > 0.1
        assert rss_bytes(grandchild_pid) > 1_000_000
        # the interpreter's pages are shared with the other Pythons running: a share of each is its own
        assert 0 < pss_bytes(grandchild_pid) <= rss_bytes(grandchild_pid)
        # its own program's high-water mark: not this (larger) test process's memory it was forked with
        assert rss_bytes(grandchild_pid) <= peak_rss_bytes(grandchild_pid) < peak_rss_bytes(os.getpid())
        process.stdin.close()


def test_a_process_that_is_gone_reads_as_nothing():
    assert child_pids(NO_SUCH_PROCESS) == []
    assert descendant_pids(NO_SUCH_PROCESS) == []
    assert command_line(NO_SUCH_PROCESS) == b""
    assert cpu_seconds(NO_SUCH_PROCESS) == 0.0
    assert tree_cpu_seconds(NO_SUCH_PROCESS) == 0.0
    assert rss_bytes(NO_SUCH_PROCESS) == 0
    assert pss_bytes(NO_SUCH_PROCESS) == 0
    assert peak_rss_bytes(NO_SUCH_PROCESS) == 0
