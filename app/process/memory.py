"""Long-lived processes: what they load at start is kept out of the cyclic garbage collector's reach."""

from __future__ import annotations

import gc


def freeze_loaded_objects() -> None:
    """Moves every object alive now (the loaded libraries and what start-up built) out of the collector's
    generations, after one collection of what is already garbage. A full collection then traverses only
    what the process made since: in the API process (~150 000 objects at start) full collections took
    50-200 ms, each stalling every request in flight; in a worker, ~90 ms every 20 jobs or so."""
    gc.collect()
    gc.freeze()
