"""Background work that repeats while a block runs (a job's lease heartbeat, WAL checkpoints)."""

from __future__ import annotations

import contextvars
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager


@contextmanager
def every(interval_seconds: float, action: Callable[[], bool | None], name: str) -> Iterator[None]:
    """Calls ``action`` every ``interval_seconds`` in a daemon thread while in the block, until it returns
    ``False``; the block's end stops it and waits for a call under way. The thread runs in a copy of the
    caller's context variables (a job id in the log lines, say)."""
    stop = threading.Event()

    def repeat() -> None:
        while not stop.wait(interval_seconds):
            if action() is False:
                return

    thread = threading.Thread(target=contextvars.copy_context().run, args=(repeat,), name=name, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
