"""Worker processes on SQLite and PostgreSQL with the real input layer and the real correlation:
no job runs twice, a SIGKILLed worker's job completes on another worker exactly once, SIGTERM releases,
the time limit stops a job."""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from importlib.resources import files

import pytest
from sqlalchemy import func, select

from app.db.models import Job, Result
from app.jobs.worker import worker_process_main
from app.services.submissions import submit
from app.services.waiting import XLSX_MEDIA_TYPE

pytestmark = pytest.mark.slow
DEMO_INPUT = "co2mpas_conventional_ta.xlsx"


@pytest.fixture(scope="module")
def demo_workbook() -> bytes:
    return files("app.data").joinpath(DEMO_INPUT).read_bytes()


def submit_demo(session_factory, settings, data: bytes, mode="declaration") -> str:
    return submit(
        session_factory, settings, data, mode=mode, filename=DEMO_INPUT, content_type=XLSX_MEDIA_TYPE
    ).job_id


def start_worker(settings, name: str) -> multiprocessing.Process:
    process = multiprocessing.get_context("spawn").Process(
        target=worker_process_main, args=(settings.model_dump_json(), name), name=name
    )
    process.start()
    return process


def wait_until(condition, timeout_seconds: float, what: str):
    deadline = time.monotonic() + timeout_seconds
    while time.monotonic() < deadline:
        if value := condition():
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_seconds} s waiting for {what}")


def job(session_factory, job_id) -> Job:
    with session_factory() as session:
        return session.get(Job, job_id)


def stop(processes) -> None:
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(30)


def test_two_workers_share_the_queue_and_never_run_one_job(session_factory, settings, demo_workbook):
    job_ids = [submit_demo(session_factory, settings, demo_workbook) for _ in range(6)]
    workers = [start_worker(settings, f"worker-{name}") for name in "ab"]
    try:
        wait_until(
            lambda: all(job(session_factory, job_id).status == "succeeded" for job_id in job_ids),
            180,
            "all jobs",
        )
    finally:
        stop(workers)
    jobs = [job(session_factory, job_id) for job_id in job_ids]
    assert [one.attempts for one in jobs] == [1] * len(jobs)
    assert {one.lease_owner for one in jobs} == {"worker-a", "worker-b"}
    with session_factory() as session:
        assert sorted(session.scalars(select(Result.id)).all()) == sorted(job_ids)


def test_a_job_of_a_killed_worker_completes_on_another_worker_exactly_once(
    session_factory, settings, demo_workbook
):
    job_id = submit_demo(session_factory, settings, demo_workbook, mode="ta")
    first = start_worker(settings, "worker-first")
    try:
        wait_until(lambda: job(session_factory, job_id).stage == "correlating", 60, "the job to run")
        os.kill(first.pid, signal.SIGKILL)
        first.join()
        second = start_worker(settings, "worker-second")
        try:
            done = wait_until(
                lambda: (j := job(session_factory, job_id)).status == "succeeded" and j,
                120,
                "the job to complete",
            )
        finally:
            stop([second])
    finally:
        stop([first])
    assert (done.attempts, done.lease_owner) == (2, "worker-second")
    with session_factory() as session:
        assert session.scalar(select(func.count()).select_from(Result)) == 1


def test_sigterm_releases_a_running_job_without_using_an_attempt(session_factory, settings, demo_workbook):
    settings = settings.model_copy(update={"shutdown_grace_seconds": 0.0})
    job_id = submit_demo(session_factory, settings, demo_workbook)
    worker = start_worker(settings, "worker-stopping")
    try:
        wait_until(lambda: job(session_factory, job_id).stage == "correlating", 60, "the job to run")
        worker.terminate()
        worker.join(30)
        assert worker.exitcode == 0
    finally:
        stop([worker])
    released = job(session_factory, job_id)
    assert (released.status, released.attempts, released.lease_token) == ("queued", 0, None)


def test_a_job_past_its_time_limit_fails_permanently(session_factory, settings, demo_workbook):
    settings = settings.model_copy(update={"job_time_limit_seconds": 0.05})
    job_id = submit_demo(session_factory, settings, demo_workbook)
    worker = start_worker(settings, "worker-limited")
    try:
        failed = wait_until(
            lambda: (j := job(session_factory, job_id)).status == "failed" and j, 60, "the failure"
        )
    finally:
        stop([worker])
    assert failed.attempts == 1 and "time limit of 0.05 s exceeded" in failed.error
