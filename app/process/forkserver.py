"""The fork server that starts a service process's worker and submission processes.

It is ``multiprocessing``'s forkserver: a clean process, started once per service process, that imports
``PRELOAD`` once and then forks each child from that state. A child starts in milliseconds; spawned, each
imported numpy, scikit-learn and the input layer itself, 1-3 s of CPU, side by side at the
service's start and as late for the replacement of a killed one. The server holds no database
connection, thread or lock of the service's: each child opens its own connections. The children share
the libraries' memory pages with it until they write to them.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.forkserver
from multiprocessing.context import ForkServerContext

# In this order: the one-thread BLAS settings before numpy loads, the objects frozen once all are loaded.
# scikit-learn is imported by simcore only when a CVT is calibrated: here once, not in each worker.
PRELOAD = [
    "app.process.one_blas_thread",
    "app.correlation",
    "sklearn.ensemble",
    "app.jobs.worker",
    "app.services.submission_pool",
    "app.process.preloaded",
]


def fork_server_context() -> ForkServerContext:
    """The context whose ``Process`` is forked by the fork server (started at its first use)."""
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(PRELOAD)
    return context


def start_fork_server() -> None:
    """Starts the fork server now, so that its imports run beside the caller's own (on another core)
    instead of after them, when the first child is started."""
    fork_server_context()
    multiprocessing.forkserver.ensure_running()
