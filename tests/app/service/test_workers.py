"""Worker processes on SQLite and PostgreSQL with the real input layer and the real correlation:
no job runs twice, a SIGKILLed worker's job completes on another worker exactly once, SIGTERM releases,
the time limit stops a job."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import re
import signal
import time
from importlib.resources import files

import httpx
import pytest
from helpers.processes import wait_until
from sqlalchemy import select

from app.db.models import Job, Result, Submission
from app.jobs.worker import JobTimeLimitExceeded, ShutdownRequested, Worker, worker_process_main
from app.media import XLSX_MEDIA_TYPE
from app.security import SERVICE
from app.services.submissions import submit

pytestmark = pytest.mark.slow
DEMO_INPUT = "co2mpas_conventional_ta.xlsx"


@pytest.fixture(scope="module")
def demo_workbook() -> bytes:
    return files("app.data").joinpath(DEMO_INPUT).read_bytes()


def submit_demo(session_factory, settings, data: bytes, mode="declaration") -> str:
    return submit(
        session_factory,
        settings,
        data,
        mode=mode,
        principal=SERVICE,
        filename=DEMO_INPUT,
        content_type=XLSX_MEDIA_TYPE,
    ).job_id


def start_worker(settings, name: str) -> multiprocessing.Process:
    process = multiprocessing.get_context("spawn").Process(
        target=worker_process_main, args=(settings.model_dump_json(), name), name=name
    )
    process.start()
    return process


def job(session_factory, job_id) -> Job:
    with session_factory() as session:
        return session.get(Job, job_id)


def wait_until_all_succeeded(session_factory, job_ids, timeout_seconds: float) -> None:
    wait_until(
        lambda: all(job(session_factory, job_id).status == "succeeded" for job_id in job_ids),
        timeout_seconds,
        "all jobs",
    )


def run_until_failed(session_factory, settings, job_id: str, worker_name: str) -> Job:
    """Runs one worker until the job has failed; returns the failed job."""
    worker = start_worker(settings, worker_name)
    try:
        return wait_until(
            lambda: (j := job(session_factory, job_id)).status == "failed" and j, 60, "the failure"
        )
    finally:
        stop([worker])


def stop(processes) -> None:
    """SIGTERM, and SIGKILL for what has not stopped 30 s later. A worker a failed test left frozen
    (``freeze_mid_job``) is resumed first: a stopped process never acts on SIGTERM, and pytest would wait
    for it at exit."""
    for process in processes:
        if process.is_alive():
            os.kill(process.pid, signal.SIGCONT)
            process.terminate()
    for process in processes:
        process.join(30)
        if process.is_alive():
            process.kill()
            process.join()


def test_two_workers_share_the_queue_and_never_run_one_job(session_factory, settings, demo_workbook):
    job_ids = [submit_demo(session_factory, settings, demo_workbook) for _ in range(6)]
    workers = [start_worker(settings, f"worker-{name}") for name in "ab"]
    try:
        wait_until_all_succeeded(session_factory, job_ids, 180)
    finally:
        stop(workers)
    jobs = [job(session_factory, job_id) for job_id in job_ids]
    assert [one.attempts for one in jobs] == [1] * len(jobs)
    assert {one.lease_owner for one in jobs} == {"worker-a", "worker-b"}
    for one in jobs:  # the model's share of the job's time in its worker
        assert 0 < one.model_seconds < (one.finished_at - one.started_at).total_seconds()
    with session_factory() as session:
        assert sorted(session.scalars(select(Result.id)).all()) == sorted(job_ids)


def test_a_worker_renews_the_lease_of_each_job_it_runs(session_factory, settings, demo_workbook):
    """One heartbeat thread for the worker's life renews the lease of whichever job runs: the second job
    here was claimed with the first one's result. A claim stamps ``heartbeat_at`` with ``started_at``;
    only a renewal moves it on, and none comes once the job has ended, while the worker idles on. (A
    renewal may still commit between the moment the completion takes as ``finished_at`` and its
    UPDATE, so ``heartbeat_at`` can be a few ms after ``finished_at``.)"""
    settings = settings.model_copy(update={"heartbeat_seconds": 0.02})
    job_ids = [submit_demo(session_factory, settings, demo_workbook) for _ in range(2)]
    worker = start_worker(settings, "worker-renewing")
    try:
        wait_until_all_succeeded(session_factory, job_ids, 120)
        ended = [job(session_factory, job_id) for job_id in job_ids]
        time.sleep(10 * settings.heartbeat_seconds)
        assert [job(session_factory, job_id).heartbeat_at for job_id in job_ids] == [
            one.heartbeat_at for one in ended
        ]
    finally:
        stop([worker])
    for one in ended:
        assert one.started_at < one.heartbeat_at


def test_the_worker_computes_from_the_stored_canonical_form_what_the_raw_input_gives(
    session_factory, settings, demo_workbook
):
    """The worker trusts the submission's validation and reads only its canonical form: the result is
    the one the raw workbook gives, warnings included."""
    from app.correlation import run_correlation
    from app.inputs import load_input
    from app.services.results import plain_json

    job_id = submit_demo(session_factory, settings, demo_workbook, mode="ta")
    worker = start_worker(settings, "worker-canonical")
    try:
        wait_until(lambda: job(session_factory, job_id).status == "succeeded", 120, "the job")
    finally:
        stop([worker])
    with session_factory() as session:
        stored = session.get(Result, job_id).document
    validated = load_input(demo_workbook, filename=DEMO_INPUT, content_type=XLSX_MEDIA_TYPE, mode="ta")
    assert stored == plain_json(run_correlation(validated))
    assert stored["input_sha256"] == validated.sha256() and stored["warnings"]


def test_a_stored_input_changed_after_acceptance_fails_its_job_permanently(
    session_factory, settings, demo_workbook
):
    job_id = submit_demo(session_factory, settings, demo_workbook)
    with session_factory.begin() as session:
        submission = session.get(Submission, job(session_factory, job_id).submission_id)
        submission.canonical_json = submission.canonical_json.replace(
            b'"capacity_cc":', b'"capacity_cc": ', 1
        )
    failed = run_until_failed(session_factory, settings, job_id, "worker-tampered")
    assert (
        failed.attempts == 1 and "not the" in failed.error and "recorded when it was accepted" in failed.error
    )
    with session_factory() as session:
        assert session.get(Result, job_id) is None


def freeze_mid_job(session_factory, process, timeout_seconds=60.0) -> str:
    """Stops (SIGSTOP) ``process`` while it holds a job it has not completed; returns that job's id.

    A correlation takes a fraction of a second, so the worker is frozen first and the job checked
    afterwards; if it completed in between, the worker resumes and the next job is tried."""
    deadline = time.monotonic() + timeout_seconds
    while time.monotonic() < deadline:
        with session_factory() as session:
            running = session.scalars(
                select(Job).where(Job.status == "running", Job.lease_owner == process.name)
            ).first()
        if running is None:
            time.sleep(0.01)
            continue
        os.kill(process.pid, signal.SIGSTOP)
        still = job(session_factory, running.id)
        if still.status == "running" and still.lease_token == running.lease_token:
            return running.id
        os.kill(process.pid, signal.SIGCONT)
    raise AssertionError(f"{process.name} was never caught holding a job")


def test_a_job_of_a_killed_worker_completes_on_another_worker_exactly_once(
    session_factory, settings, demo_workbook
):
    job_ids = [submit_demo(session_factory, settings, demo_workbook, mode="ta") for _ in range(4)]
    first = start_worker(settings, "worker-first")
    try:
        killed_job_id = freeze_mid_job(session_factory, first)
        os.kill(first.pid, signal.SIGKILL)
        first.join()
        second = start_worker(settings, "worker-second")
        try:
            wait_until_all_succeeded(session_factory, job_ids, 120)
        finally:
            stop([second])
    finally:
        stop([first])
    killed = job(session_factory, killed_job_id)
    assert (killed.attempts, killed.lease_owner) == (2, "worker-second")
    with session_factory() as session:
        assert sorted(session.scalars(select(Result.id)).all()) == sorted(job_ids)


def test_sigterm_lets_a_job_finish_within_the_grace_period(session_factory, settings, demo_workbook):
    settings = settings.model_copy(update={"shutdown_grace_seconds": 30.0})
    submit_demo(session_factory, settings, demo_workbook)
    worker = start_worker(settings, "worker-finishing")
    try:
        job_id = freeze_mid_job(session_factory, worker)
        worker.terminate()
        os.kill(worker.pid, signal.SIGCONT)
        worker.join(30)
        assert worker.exitcode == 0
    finally:
        stop([worker])
    finished = job(session_factory, job_id)
    assert (finished.status, finished.attempts) == ("succeeded", 1)


def test_sigterm_without_grace_releases_a_running_job_without_using_an_attempt(
    session_factory, settings, demo_workbook
):
    """With no grace period a job interrupted while computing goes back to the queue untouched; one
    caught while writing its result (a few milliseconds) is finished. Both are correct; the test
    repeats until it has seen a release."""
    settings = settings.model_copy(update={"shutdown_grace_seconds": 0.0})
    for attempt in range(8):
        job_id = submit_demo(session_factory, settings, demo_workbook)
        worker = start_worker(settings, f"worker-stopping-{attempt}")
        try:
            assert freeze_mid_job(session_factory, worker) == job_id
            worker.terminate()
            os.kill(worker.pid, signal.SIGCONT)
            worker.join(30)
            assert worker.exitcode == 0
        finally:
            stop([worker])
        outcome = job(session_factory, job_id)
        assert outcome.lease_token is None
        if outcome.status == "queued":
            assert outcome.attempts == 0 and outcome.stage == "queued"
            return
        assert (outcome.status, outcome.attempts) == ("succeeded", 1)
    raise AssertionError("eight SIGTERMs never caught a job while it was computing")


def test_a_worker_runs_the_job_claimed_with_its_last_result_or_gives_it_back_when_it_stops(
    session_factory, settings, demo_workbook
):
    first, second, third = (submit_demo(session_factory, settings, demo_workbook) for _ in range(3))
    worker = Worker(settings, "worker-chaining")
    try:
        with httpx.Client() as client:
            worker._step(client)  # runs the first job and claims the second with its result
            assert job(session_factory, first).status == "succeeded"
            held = job(session_factory, second)
            assert (held.status, held.attempts, held.lease_owner) == ("running", 1, "worker-chaining")
            worker._step(client)  # runs the second without another claim, and claims the third
            assert job(session_factory, second).status == "succeeded"
        worker.stopping = True
        worker._release_next_job()
    finally:
        worker.engine.dispose()
    released = job(session_factory, third)
    assert (released.status, released.attempts, released.lease_token) == ("queued", 0, None)


def test_a_job_past_its_time_limit_fails_permanently(session_factory, settings, demo_workbook):
    settings = settings.model_copy(update={"job_time_limit_seconds": 0.05})
    job_id = submit_demo(session_factory, settings, demo_workbook)
    failed = run_until_failed(session_factory, settings, job_id, "worker-limited")
    assert failed.attempts == 1 and "time limit of 0.05 s exceeded" in failed.error


def test_workers_stop_when_their_pool_process_is_killed(settings, tmp_path):
    """A SIGKILLed `co2ta worker` (or `co2ta serve`) leaves no orphan workers behind."""
    import subprocess
    import sys

    environment = {
        **os.environ,
        "CO2TA_DATABASE_URL": settings.resolved_database_url,
        "CO2TA_DATA_DIR": str(tmp_path / "data"),
    }
    pool = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "worker", "--concurrency", "2"],
        env=environment,
        stderr=subprocess.PIPE,
        text=True,
    )
    started = []
    try:
        for line in pool.stderr:
            if match := re.search(r"started \(pid (\d+)\)", line):
                started.append(int(match.group(1)))
            if len(started) == 2:
                break
    finally:
        pool.kill()
        pool.wait()
    assert len(started) == 2, "the pool did not log two started workers"

    def all_gone() -> bool:
        for pid in started:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                continue
            return False
        return True

    try:
        wait_until(all_gone, 15, "the orphaned workers to stop")
    finally:
        for pid in started:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def test_an_alarm_during_database_work_interrupts_the_job_only_when_its_computation_starts(settings):
    """SIGTERM's grace timer or the time limit firing while the worker talks to the database must not
    break that call (its pooled connection would be left mid-command): the interrupt waits."""
    worker = Worker(settings, "worker-alarmed")
    try:
        for deadline_passed, expected in ((False, ShutdownRequested), (True, JobTimeLimitExceeded)):
            worker._arm_time_limit()
            if deadline_passed:
                worker._deadline = time.monotonic() - 1.0
            worker._on_alarm(signal.SIGALRM, None)  # not computing: nothing is raised here
            with pytest.raises(expected), worker._interruptible():
                raise AssertionError("the computation must not start")
            worker._disarm_time_limit()
        worker._arm_time_limit()
        with worker._interruptible():
            pass  # no alarm came: the computation runs
    finally:
        worker._disarm_time_limit()
        worker.engine.dispose()
