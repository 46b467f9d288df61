"""Imported before numpy and scipy, first in the fork server (``app.process.forkserver``) that forks the worker
and submission processes: their numerical libraries then run on one thread each, as they read these
variables when they load.

The pool's processes are the parallelism (one per core): with a multi-threaded BLAS in every process
the cores are oversubscribed, and a correlation was measured 15 times slower (3 s instead of 0.2 s on
2 cores)."""

import os

THREAD_COUNT_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

for _variable in THREAD_COUNT_VARIABLES:
    os.environ[_variable] = "1"
