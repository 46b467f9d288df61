"""What Linux's ``/proc`` tells about a process tree: children, command lines, CPU time and resident
memory, whole or proportional. The benchmarks use it to measure the service's processes and the tests
to find its worker processes. A process that has ended reads as having no children, no command line,
no CPU time and no memory."""

from __future__ import annotations

import os
from pathlib import Path


def child_pids(pid: int) -> list[int]:
    """The child processes of ``pid``, started by any of its threads."""
    children = []
    for listing in Path(f"/proc/{pid}/task").glob("*/children"):
        try:
            children += [int(child) for child in listing.read_text().split()]
        except FileNotFoundError:  # the thread ended
            continue
    return children


def descendant_pids(pid: int) -> list[int]:
    """The children of ``pid``, their children, and so on."""
    return [pid for child in child_pids(pid) for pid in (child, *descendant_pids(child))]


def command_line(pid: int) -> bytes:
    """The command line of ``pid``, its arguments separated by NUL bytes."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except (FileNotFoundError, ProcessLookupError):
        return b""


def cpu_seconds(pid: int) -> float:
    """CPU time (user + system, s) of ``pid`` so far."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def tree_cpu_seconds(pid: int) -> float:
    """CPU time (user + system, s) of ``pid`` and its descendants alive now."""
    return cpu_seconds(pid) + sum(cpu_seconds(descendant) for descendant in descendant_pids(pid))


def _kib_field(path: str, field: str) -> int:
    try:
        for line in Path(path).read_text().splitlines():
            if line.startswith(field):
                return int(line.split()[1]) * 1024
    except (FileNotFoundError, ProcessLookupError):
        pass
    return 0


def rss_bytes(pid: int) -> int:
    """Resident memory of ``pid`` now, each page it shares with other processes counted whole."""
    return _kib_field(f"/proc/{pid}/status", "VmRSS:")


def peak_rss_bytes(pid: int) -> int:
    """The most resident memory of ``pid`` since it last executed a program (the kernel's high-water mark).

    Unlike ``getrusage``'s ``ru_maxrss``, which a forked process starts with its parent's, this counts only
    the program ``pid`` runs now."""
    return _kib_field(f"/proc/{pid}/status", "VmHWM:")


def pss_bytes(pid: int) -> int:
    """Proportional resident memory of ``pid`` now: each page it shares divided by the number of processes
    sharing it, so that the figures of a process tree add up to the memory it occupies (processes forked
    from one fork server share the libraries it loaded)."""
    return _kib_field(f"/proc/{pid}/smaps_rollup", "Pss:")
