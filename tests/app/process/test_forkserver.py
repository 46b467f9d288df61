"""The fork server that forks the service's worker and submission processes: a child starts with the
model, the input layer and the one-thread BLAS settings loaded, and with those objects already frozen
out of the collector's generations (its own first collection would otherwise walk and copy them)."""

from __future__ import annotations

import gc
import os
import sys
from multiprocessing.connection import Connection

from app.process.forkserver import PRELOAD, fork_server_context


def _report_inherited_state(connection: Connection) -> None:
    connection.send(
        {
            "frozen_objects": gc.get_freeze_count(),
            "preloaded": [name for name in PRELOAD if name in sys.modules],
            "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
            "scipy": "scipy.optimize" in sys.modules,
        }
    )
    connection.close()


def test_a_child_starts_with_the_libraries_loaded_and_frozen():
    context = fork_server_context()
    receiving, sending = context.Pipe(duplex=False)
    child = context.Process(target=_report_inherited_state, args=(sending,))
    child.start()
    sending.close()
    try:
        assert receiving.poll(60), "the forked child did not report"
        state = receiving.recv()
    finally:
        child.join(30)
    assert child.exitcode == 0
    assert state["preloaded"] == PRELOAD and state["scipy"]
    assert state["blas_threads"] == "1"
    assert state["frozen_objects"] > 100_000  # the libraries' objects, frozen before the fork
