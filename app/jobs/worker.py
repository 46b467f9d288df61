"""Worker processes: each claims jobs from the queue, runs the correlation and writes the result.

A worker process runs one job at a time, at a lower CPU priority than the API (``worker_niceness``):
on cores they share, the scheduler runs a submission's validation and storage before the model. While
a job runs, the worker's heartbeat thread renews its lease; the job runs under a per-job time limit
(SIGALRM interrupts a runaway simulation between Python statements).
SIGTERM (or SIGINT) stops the worker: an idle worker exits at once; a running job may finish within
``shutdown_grace_seconds``, otherwise it is released back to the queue untouched. Between jobs a worker
also delivers due EC records from the outbox.

``WorkerPool`` starts N such processes and a replacement for any that dies unexpectedly. They are
forked by the service process's fork server (``app.process.forkserver``), which imported the model's libraries
once: a worker starts in milliseconds and opens its own database connections.
"""

from __future__ import annotations

import importlib
import logging
import multiprocessing
import os
import re
import signal
import socket
import threading
import time
import traceback
from contextlib import contextmanager
from multiprocessing.connection import Connection

import httpx
from sqlalchemy import Row, bindparam, select
from sqlalchemy.exc import DBAPIError

from app.config import Settings
from app.db.models import Submission
from app.db.session import BINARY_RESULTS, background_wal_checkpoints, make_engine, make_session_factory
from app.jobs import queue
from app.observability import configure_logging, job_context
from app.process.forkserver import fork_server_context
from app.process.memory import freeze_loaded_objects
from app.process.periodic import every
from app.services.results import SUBMISSION_FACTS, record_result
from app.ta import outbox
from app.ta.signing import load_or_create_key

log = logging.getLogger("co2ta.worker")
_STARTED = "worker %s started (pid %d)"
_STARTED_PID = re.compile(r"worker \S+ started \(pid (\d+)\)")


def started_worker_pids(log_text: str) -> set[int]:
    """The processes whose start of the claim loop (an INFO line of ``Worker.run``) ``log_text`` shows."""
    return {int(pid) for pid in _STARTED_PID.findall(log_text)}


DATABASE_RETRY_SECONDS = 2.0


class JobTimeLimitExceeded(Exception):
    """The job ran past the per-job time limit."""


class ShutdownRequested(Exception):
    """The worker was asked to stop and the job did not finish within the grace period."""


class Worker:
    """One worker process's loop; ``run`` returns when the worker is asked to stop, or when its pool's
    process is gone: ``lifeline`` (from ``WorkerPool``) is the read end of a pipe whose write end only the
    pool's process holds, so it reads as EOF once that process has died, however it died."""

    def __init__(self, settings: Settings, name: str, lifeline: Connection | None = None):
        self.settings = settings
        self.name = name
        self.engine = make_engine(
            settings.resolved_database_url, settings.sqlite_busy_timeout_seconds, background_checkpoints=True
        )
        self.session_factory = make_session_factory(self.engine)
        self.key = load_or_create_key(settings.resolved_signing_key_path)
        self.stopping = False
        self._lifeline = lifeline
        self._computing = False
        self._interrupt_pending = False
        self._deadline = 0.0
        self._next_job: queue.ClaimedJob | None = None  # claimed with the last result
        self._running: queue.ClaimedJob | None = None  # the job whose lease ``keeping_leases`` renews
        self._running_lock = threading.Lock()

    def run(self) -> None:
        signal.signal(signal.SIGTERM, self._on_stop_signal)
        signal.signal(signal.SIGINT, self._on_stop_signal)
        signal.signal(signal.SIGALRM, self._on_alarm)
        # The model's modules (numpy, pydantic, the input layer) take a second to import: load them before
        # the first claim, so that a job's lease and time limit are spent on the job.
        importlib.import_module("app.correlation")
        freeze_loaded_objects()  # 4-5 ms per job on average were full collections traversing the libraries
        log.info(_STARTED, self.name, os.getpid())
        with httpx.Client() as client, background_wal_checkpoints(self.engine), self.keeping_leases():
            while not self.stopping:
                try:
                    self._step(client)
                except DBAPIError as error:  # the database is away (restart, network): wait, then carry on
                    log.warning("worker %s: database unavailable (%s); retrying", self.name, error.orig)
                    time.sleep(DATABASE_RETRY_SECONDS)
            self._release_next_job()
        self.engine.dispose()
        log.info("worker %s stopped", self.name)

    def _step(self, client: httpx.Client) -> None:
        """Runs one job, or delivers one due EC record, or waits a poll interval."""
        if self._lifeline is not None and self._lifeline.poll():  # never written to: EOF, the pool died
            log.warning("worker %s: its pool's process is gone; stopping", self.name)
            self.stopping = True
            return
        claimed = self._next_job or queue.claim(self.session_factory, self.name, self.settings.lease_seconds)
        self._next_job = None
        if claimed is not None:
            self._next_job = self.run_job(claimed, claim_next=True)
        elif not (
            self.settings.notify_url and outbox.deliver_next(self.session_factory, self.settings, client)
        ):
            time.sleep(self.settings.poll_interval_seconds)

    def _release_next_job(self) -> None:
        """Gives back the job claimed with the last result when the worker stops before starting it."""
        if self._next_job is None:
            return
        try:
            queue.release(self.session_factory, self._next_job)
            log.info("job %s: released at shutdown", self._next_job.job_id)
        except DBAPIError as error:  # its lease runs out and another worker takes it over
            log.warning("job %s: not released at shutdown (%s)", self._next_job.job_id, error.orig)
        self._next_job = None

    def run_job(self, claimed: queue.ClaimedJob, *, claim_next: bool = False) -> queue.ClaimedJob | None:
        """Runs ``claimed`` to its end; with ``claim_next`` (and the worker not stopping) the transaction
        that writes its result also claims the next job, which is returned."""
        with job_context(claimed.job_id), self._running_job(claimed):
            log.info("job %s: attempt %d claimed by %s", claimed.job_id, claimed.attempt, self.name)
            try:
                self._arm_time_limit()
                document, model_seconds, submission = self._compute(claimed)
                self._disarm_time_limit()
                recorded = record_result(
                    self.session_factory,
                    self.settings,
                    self.key,
                    claimed,
                    document,
                    model_seconds,
                    submission=submission,
                    claim_next_for=self.name if claim_next and not self.stopping else None,
                )
                log.info("job %s: succeeded", claimed.job_id)
                return recorded.next_job
            except ShutdownRequested:
                self._disarm_time_limit()
                queue.release(self.session_factory, claimed)
                log.info("job %s: released at shutdown", claimed.job_id)
            except queue.LeaseLost:
                self._disarm_time_limit()
                log.warning("job %s: lease lost; another worker owns it now, nothing written", claimed.job_id)
            except JobTimeLimitExceeded:
                self._fail(
                    claimed, f"time limit of {self.settings.job_time_limit_seconds:g} s exceeded", True
                )
            except Exception as error:  # noqa: BLE001 - any failure of one job must not stop the worker
                self._disarm_time_limit()
                from app.inputs.errors import InputErrors

                summary = "".join(traceback.format_exception_only(error)).strip()
                self._fail(claimed, summary, permanent=isinstance(error, InputErrors))
                log.error("job %s: attempt %d failed: %s", claimed.job_id, claimed.attempt, summary)
        return None

    def _compute(self, claimed: queue.ClaimedJob) -> tuple[dict, float, Row]:
        """Rebuilds the input the API validated from its stored canonical form and runs the correlation;
        returns the result document, the correlation's wall time (s) and the submission's facts that
        writing the result needs (read with its input: one query fewer per job).

        The input is not judged again: its rules and data-quality checks ran when it was accepted (that
        outcome is the stored warnings), and its canonical form, written by the input layer itself, must
        still match the SHA-256 stored with it."""
        from app.correlation import run_correlation
        from app.inputs import ValidatedInput

        with self.session_factory() as session:
            stored = session.execute(_STORED_INPUT, {"submission_id": claimed.submission_id}).one()
        validated = ValidatedInput.from_canonical(
            stored.canonical_json,
            canonical_sha256=stored.canonical_sha256,
            mode=stored.mode,
            warnings=stored.warnings,
            source_format=stored.source_format,
            raw_sha256=stored.input_sha256,
        )
        with self._interruptible():
            started = time.perf_counter()
            document = run_correlation(validated)
            return document, time.perf_counter() - started, stored

    def _fail(self, claimed: queue.ClaimedJob, error: str, permanent: bool) -> None:
        try:
            status = queue.fail(
                self.session_factory,
                claimed,
                error,
                permanent=permanent,
                backoff_seconds=self.settings.retry_backoff_seconds,
            )
            log.info("job %s: now %s", claimed.job_id, status)
        except queue.LeaseLost:
            log.warning("job %s: lease lost before its failure could be recorded", claimed.job_id)

    def keeping_leases(self):
        """While in the block, renews the lease of the job this worker runs every ``heartbeat_seconds``,
        from one thread (``run`` keeps it for the worker's life: a thread started and joined for each job
        cost 0.4 % of a job's time on PostgreSQL, waiting for a busy core to run it)."""
        return every(self.settings.heartbeat_seconds, self._renew_lease, name=f"heartbeat-{self.name}")

    @contextmanager
    def _running_job(self, claimed: queue.ClaimedJob):
        with self._running_lock:
            self._running = claimed
        try:
            yield
        finally:
            with self._running_lock:
                self._running = None

    def _renew_lease(self) -> None:
        claimed = self._running
        if claimed is None:
            return
        with job_context(claimed.job_id):
            try:
                if queue.heartbeat(self.session_factory, claimed, self.settings.lease_seconds):
                    return
            except Exception:  # noqa: BLE001 - a failed beat is retried at the next interval
                log.exception("job %s: heartbeat failed", claimed.job_id)
                return
            with self._running_lock:
                if self._running is claimed:  # not a job that ended while its lease was being renewed
                    self._running = None
                    log.warning("job %s: lease lost", claimed.job_id)

    def _arm_time_limit(self) -> None:
        self._deadline = time.monotonic() + self.settings.job_time_limit_seconds
        self._interrupt_pending = False
        signal.setitimer(signal.ITIMER_REAL, self.settings.job_time_limit_seconds)

    def _disarm_time_limit(self) -> None:
        signal.setitimer(signal.ITIMER_REAL, 0)

    @contextmanager
    def _interruptible(self):
        """The model computation: the one part of a job that the time limit and SIGTERM interrupt. A
        database call interrupted halfway would leave its pooled connection unusable, so an alarm that
        comes during one waits until the computation starts."""
        self._computing = True
        try:
            if self._interrupt_pending:
                self._interrupt_pending = False
                self._interrupt()
            if self.stopping:
                self._limit_to_grace()
            yield
        finally:
            self._computing = False

    def _on_alarm(self, _signum, _frame) -> None:
        if not self._computing:
            self._interrupt_pending = True  # raised when the computation starts (_interruptible)
            return
        self._interrupt()

    def _interrupt(self) -> None:
        self._computing = False
        if time.monotonic() >= self._deadline - 0.05:
            raise JobTimeLimitExceeded()
        raise ShutdownRequested()

    def _on_stop_signal(self, _signum, _frame) -> None:
        self.stopping = True
        if self._computing:
            self._limit_to_grace()

    def _limit_to_grace(self) -> None:
        remaining = self._deadline - time.monotonic()
        signal.setitimer(signal.ITIMER_REAL, max(0.001, min(remaining, self.settings.shutdown_grace_seconds)))


# a job's stored input and what writing its result reads of its submission, in one query
_STORED_INPUT = (
    select(
        Submission.canonical_json,
        Submission.canonical_sha256,
        Submission.warnings,
        Submission.source_format,
        *SUBMISSION_FACTS,
    )
    .where(Submission.id == bindparam("submission_id"))
    .execution_options(**BINARY_RESULTS)
)


def worker_process_main(settings_json: str, name: str, lifeline: Connection | None = None) -> None:
    """Entry point of a worker process (forked by the pool's fork server, which loaded its libraries
    with one BLAS thread: ``app.process.one_blas_thread``)."""
    importlib.import_module("app.process.one_blas_thread")  # a no-op after the preload; first if it failed
    settings = Settings.model_validate_json(settings_json)
    os.nice(settings.worker_niceness)
    configure_logging(settings.log_level)
    Worker(settings, name, lifeline).run()


class WorkerPool:
    """N worker processes on this machine; a process that dies unexpectedly is replaced."""

    def __init__(self, settings: Settings, concurrency: int | None = None):
        self.settings = settings
        self.concurrency = concurrency or settings.worker_concurrency
        self._context = fork_server_context()
        # The workers' parent is the fork server, which outlives the pool: each worker watches the read
        # end of this pipe instead, whose write end is held here only and never written to.
        self._lifeline_read, self._lifeline_write = self._context.Pipe(duplex=False)
        self._processes: dict[str, multiprocessing.process.BaseProcess] = {}
        self._stopping = threading.Event()
        self._monitor: threading.Thread | None = None

    def start(self) -> None:
        for index in range(self.concurrency):
            self._start_process(f"{socket.gethostname()}:{os.getpid()}:worker-{index}")
        self._monitor = threading.Thread(target=self._replace_dead, name="worker-pool-monitor", daemon=True)
        self._monitor.start()

    def stop(self, timeout_seconds: float | None = None) -> None:
        """Sends SIGTERM to every worker and waits for them to finish or release their jobs."""
        self._stopping.set()
        if self._monitor is not None:
            self._monitor.join()
        for process in self._processes.values():
            if process.is_alive():
                process.terminate()
        wait = timeout_seconds if timeout_seconds is not None else self.settings.shutdown_grace_seconds + 10
        for process in self._processes.values():
            process.join(wait)
            if process.is_alive():
                process.kill()
                process.join()

    def _start_process(self, name: str) -> None:
        process = self._context.Process(
            target=worker_process_main,
            args=(self.settings.model_dump_json(), name, self._lifeline_read),
            name=name,
            daemon=False,
        )
        process.start()
        self._processes[name] = process

    def _replace_dead(self) -> None:
        while not self._stopping.wait(1.0):
            for name, process in list(self._processes.items()):
                # exit code 0 is a worker that was asked to stop (e.g. SIGTERM to the whole group)
                if not process.is_alive() and process.exitcode != 0 and not self._stopping.is_set():
                    log.warning(
                        "worker %s exited with code %s; starting a replacement", name, process.exitcode
                    )
                    self._start_process(name)

    def __enter__(self) -> WorkerPool:
        self.start()
        return self

    def __exit__(self, *_exc) -> None:
        self.stop()
