"""How many cores this process may really use: the default number of worker, submission and validation
processes. ``os.cpu_count()`` counts the machine's cores, also those a CPU affinity (taskset, a cpuset
cgroup) or a CPU quota (a container's ``--cpus``, cgroup v2 ``cpu.max``) keeps this process from:
processes beyond those only share them."""

from __future__ import annotations

import math
import os
from pathlib import Path

CGROUP_ROOT = Path("/sys/fs/cgroup")


def usable_cores(cgroup_root: Path = CGROUP_ROOT) -> int:
    """The cores of this process's CPU affinity, fewer where its cgroup's CPU quota allows less (rounded
    up: a quota of 1.5 cores keeps two processes busy); at least 1."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    quota = cgroup_cpu_quota(cgroup_root)
    return max(1, min(cores, math.ceil(quota)) if quota is not None else cores)


def own_cgroup() -> str | None:
    """This process's cgroup v2 (its path below the hierarchy's root), or ``None`` without cgroup v2."""
    try:
        lines = Path("/proc/self/cgroup").read_text().splitlines()
    except OSError:
        return None
    return next((line.removeprefix("0::") for line in lines if line.startswith("0::")), None)


def cgroup_cpu_quota(cgroup_root: Path = CGROUP_ROOT, cgroup: str | None = None) -> float | None:
    """Cores' worth of CPU time ``cgroup`` (this process's by default), or one of its parents, may use
    (the smallest ``cpu.max`` quota on the way to the root), or ``None`` without a quota or cgroup v2."""
    cgroup = own_cgroup() if cgroup is None else cgroup
    if cgroup is None:
        return None
    folder = cgroup_root / cgroup.lstrip("/")
    quotas = []
    for level in (folder, *folder.parents):
        if not level.is_relative_to(cgroup_root):
            break
        try:
            limit, period = (level / "cpu.max").read_text().split()
        except (OSError, ValueError):
            continue
        if limit != "max":
            quotas.append(int(limit) / int(period))
    return min(quotas, default=None)
