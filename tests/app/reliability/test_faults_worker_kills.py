"""Workers SIGKILLed again and again during a multi-job run: every job completes exactly once.

`co2ta worker --concurrency 2` runs against a real database. At most every ``KILL_INTERVAL_SECONDS``,
provided ``KILL_EVERY_SUCCESSES`` jobs have succeeded since the previous kill, one of its worker
processes (one that has started its claim loop) gets SIGKILL; the pool starts a replacement, the killed
job's lease expires and another worker takes it over. The CI runs ``CO2TA_RELIABILITY_JOBS`` jobs (default 60); the issue's full run is
``CO2TA_RELIABILITY_JOBS=200`` (figures in docs/benchmarks.md).
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import time

import pytest
from reliability_helpers import (
    ServiceProcess,
    assert_each_job_completed_exactly_once,
    jobs_by_status,
    service_environment,
    submit_demo,
)

from app.config import Settings
from app.jobs.worker import started_worker_pids

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]
KILL_INTERVAL_SECONDS = 1.0
# Kills counted in jobs, not only in seconds: on a slow machine a kill every second hit nearly every job
# (60 jobs: 50-56 kills, 190-220 s, when a fresh worker needed seconds to import its libraries); one per
# two jobs keeps the run's length proportional to the jobs'.
KILL_EVERY_SUCCESSES = 2
POLL_SECONDS = 0.2
# 40 jobs on PostgreSQL once took 6.4 s, time for one kill: the count leaves room for several.
DEFAULT_JOBS = {"sqlite": 60, "postgresql": 60}
# Attempts are bounded so that a job which kills every worker it runs on ends 'failed' instead of looping.
# Here a job may be hit by several kills and, on a loaded machine, lose a lease to a slow heartbeat: the
# bound is raised for the run. It is stored with each job when it is submitted, so the submitting side
# and the workers get the same value.
MAX_ATTEMPTS = 20
ENDED = ("succeeded", "failed")


def test_every_job_completes_exactly_once_while_workers_are_killed(database_url, session_factory, tmp_path):
    backend = "postgresql" if database_url.startswith("postgresql") else "sqlite"
    job_count = int(os.environ.get("CO2TA_RELIABILITY_JOBS", DEFAULT_JOBS[backend]))
    settings = Settings(database_url=database_url, data_dir=tmp_path, max_attempts=MAX_ATTEMPTS)
    job_ids = [submit_demo(session_factory, settings) for _ in range(job_count)]

    environment = service_environment(database_url, tmp_path, CO2TA_MAX_ATTEMPTS=str(MAX_ATTEMPTS))
    pool = ServiceProcess(["worker", "--concurrency", "2"], environment, tmp_path / "worker.log")
    kills, succeeded_at_last_kill = 0, 0
    started = last_kill = time.monotonic()
    try:
        status = jobs_by_status(session_factory, job_ids)
        # until every job has ended: a job that ends 'failed' shows in the assertion below at once
        while sum(status.get(end, 0) for end in ENDED) < job_count:
            assert pool.process.poll() is None, pool.log()
            assert time.monotonic() - started < 540, (status, pool.log())
            time.sleep(POLL_SECONDS)
            status = jobs_by_status(session_factory, job_ids)
            # Killing faster than jobs can finish (a loaded machine, a fresh worker's first job) would
            # starve the run: a job that outlives every worker given to it rightly ends 'failed' once its
            # attempts are used up. So a kill waits until jobs have succeeded since the previous one.
            if status.get("succeeded", 0) < succeeded_at_last_kill + KILL_EVERY_SUCCESSES or (
                time.monotonic() - last_kill < KILL_INTERVAL_SECONDS
            ):
                continue
            # only workers that have started their loop: killing one still importing tests nothing
            looping = started_worker_pids(pool.log_path.read_text(errors="replace"))
            if ready := sorted(set(pool.worker_processes()) & looping):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(random.choice(ready), signal.SIGKILL)
                    kills += 1
                succeeded_at_last_kill, last_kill = status.get("succeeded", 0), time.monotonic()
    finally:
        pool.stop()
    elapsed = time.monotonic() - started

    jobs = assert_each_job_completed_exactly_once(session_factory, job_ids)
    assert all(job.max_attempts == MAX_ATTEMPTS for job in jobs)
    taken_over = [job for job in jobs if job.attempts > 1]
    print(
        f"{job_count} jobs on {backend}: {kills} SIGKILLs, {len(taken_over)} jobs taken over, {elapsed:.1f} s"
    )
    assert kills >= 3 and taken_over, "the kills never hit a running job: the test proved nothing"
