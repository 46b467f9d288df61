"""Faults around a started service (`co2ta serve` in a subprocess, loopback only): the API process dies
with jobs queued, the notification receiver is down, the SQLite database is locked or its disk is full."""

from __future__ import annotations

import contextlib
import os
import shutil
import sqlite3
import subprocess
import time
from pathlib import Path

import httpx
import pytest
from reliability_helpers import (
    NotificationReceiver,
    assert_each_job_completed_exactly_once,
    auditor_headers,
    demo_case_json,
    jobs_by_status,
    manufacturer_headers,
    service_environment,
    start_api,
    wait_until,
)
from sqlalchemy import select

from app.db.models import Job, NotificationRecord, OutboxDelivery, Submission
from app.db.session import make_engine, make_session_factory, upgrade

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]
JSON = {"content-type": "application/json"}


def post_demo(client: httpx.Client, headers: dict) -> httpx.Response:
    return client.post("/api/v1/submissions?mode=ta", content=demo_case_json(), headers={**headers, **JSON})


def accepted_job_ids(client: httpx.Client, headers: dict, count: int) -> list[str]:
    job_ids = []
    for _ in range(count):
        response = post_demo(client, headers)
        assert response.status_code == 202, response.text
        job_ids.append(response.json()["job_id"])
    return job_ids


def test_jobs_queued_when_the_api_host_dies_run_after_it_restarts(database_url, session_factory, tmp_path):
    headers = manufacturer_headers(session_factory)
    environment = service_environment(database_url, tmp_path)
    service, url = start_api(environment, tmp_path / "serve-1.log", concurrency=1)
    try:
        with httpx.Client(base_url=url, timeout=60) as client:
            job_ids = accepted_job_ids(client, headers, 6)
    finally:
        service.kill_group()  # API and its embedded worker, mid-run
    unfinished = sum(
        count for status, count in jobs_by_status(session_factory, job_ids).items() if status != "succeeded"
    )
    assert unfinished > 0, "every job finished before the kill: the test proved nothing"

    service, url = start_api(environment, tmp_path / "serve-2.log", concurrency=1)
    try:
        wait_until(
            lambda: jobs_by_status(session_factory, job_ids)["succeeded"] == len(job_ids),
            120,
            "the jobs",
            service,
        )
    finally:
        service.stop()
    assert_each_job_completed_exactly_once(session_factory, job_ids)
    killed, restarted = ((tmp_path / name).read_text().splitlines() for name in ("serve-1.log", "serve-2.log"))
    for job_id in job_ids:  # one logfmt line per event; the job id is a field of the API's and the worker's
        lines = [line for line in killed + restarted if f"job_id={job_id}" in line]
        assert any("logger=co2ta.api" in line and "queued" in line for line in lines), job_id
        assert any("logger=co2ta.worker" in line and "claimed" in line for line in lines), job_id
        # The kill may land between a result's commit and its log line: a job the killed service finished may
        # lack its line; every job the restarted service ran (at least one: ``unfinished``) has it.
        if any(f"job_id={job_id}" in line for line in restarted):
            assert any("logger=co2ta.worker" in line and "succeeded" in line for line in lines), job_id


def test_records_reach_a_receiver_that_was_down_later_once_per_idempotency_key(
    session_factory, database_url, tmp_path
):
    receiver = NotificationReceiver()  # not listening yet: connections are refused
    headers = manufacturer_headers(session_factory)
    environment = service_environment(database_url, tmp_path, CO2TA_NOTIFY_URL=receiver.url)
    service, url = start_api(environment, tmp_path / "serve.log", concurrency=1)

    def delivery_attempts() -> list[int]:
        with session_factory() as session:
            return session.scalars(select(OutboxDelivery.attempts).order_by(OutboxDelivery.id)).all()

    def delivery_statuses() -> list[str]:
        with session_factory() as session:
            return session.scalars(select(OutboxDelivery.status)).all()

    try:
        with httpx.Client(base_url=url, timeout=60) as client:
            job_ids = accepted_job_ids(client, headers, 3)
        wait_until(
            lambda: jobs_by_status(session_factory, job_ids)["succeeded"] == 3, 120, "the jobs", service
        )
        wait_until(lambda: min(delivery_attempts()) >= 2, 60, "refused deliveries to be retried", service)
        receiver.refusing = True
        receiver.up()  # listening, but answering 503 for a while
        refused_until = [attempts + 1 for attempts in delivery_attempts()]
        wait_until(
            lambda: all(
                now >= wanted for now, wanted in zip(delivery_attempts(), refused_until, strict=True)
            ),
            60,
            "deliveries answered 503",
            service,
        )
        assert not receiver.accepted
        receiver.refusing = False
        wait_until(lambda: delivery_statuses() == ["delivered"] * 3, 60, "the deliveries", service)
    finally:
        service.stop()
        receiver.down()
    with session_factory() as session:
        records = {record.id: record.record for record in session.scalars(select(NotificationRecord))}
    assert dict(receiver.accepted) == {record_id: 1 for record_id in records}
    assert receiver.records == records


def test_a_locked_sqlite_database_is_a_503_with_retry_after_and_nothing_is_lost(tmp_path):
    url = f"sqlite:///{tmp_path / 'co2ta.sqlite3'}"
    upgrade(url)
    engine = make_engine(url)
    session_factory = make_session_factory(engine)
    headers, scraper = manufacturer_headers(session_factory), auditor_headers(session_factory)
    environment = service_environment(url, tmp_path, CO2TA_SQLITE_BUSY_TIMEOUT_SECONDS="1")
    service, base_url = start_api(environment, tmp_path / "serve.log", concurrency=0)
    try:
        with httpx.Client(base_url=base_url, timeout=60) as client:
            before = accepted_job_ids(client, headers, 2)
            lock = sqlite3.connect(tmp_path / "co2ta.sqlite3", isolation_level=None)
            lock.execute("BEGIN EXCLUSIVE")  # another program holds the write lock
            try:
                refused = post_demo(client, headers)
                assert refused.status_code == 503, refused.text
                assert int(refused.headers["Retry-After"]) > 0 and "database" in refused.json()["detail"]
                # reads need no lock in WAL mode, but requests that also write (the access log) wait for it
                assert client.get(f"/api/v1/jobs/{before[0]}", headers=headers).status_code in (200, 503)
            finally:
                lock.execute("ROLLBACK")
                lock.close()
            after = accepted_job_ids(client, headers, 1)
            metrics = client.get("/metrics", headers=scraper).text
    finally:
        service.stop()
    with session_factory() as session:
        stored = session.scalars(select(Submission.id)).all()
    assert len(stored) == len(before + after) == 3
    assert unavailable_count(metrics) >= 1
    engine.dispose()


def unavailable_count(metrics: str) -> float:
    line = next(line for line in metrics.splitlines() if line.startswith("co2ta_database_unavailable_total "))
    return float(line.split()[1])


@pytest.fixture
def small_filesystem(tmp_path):
    """A 16 MiB tmpfs of our own, so that the disk can really be filled (needs root)."""
    mount_point = tmp_path / "small-disk"
    mount_point.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("filling a disk needs root to mount a small tmpfs")
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(mount_point)], capture_output=True
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        yield mount_point
    finally:
        subprocess.run(["umount", "-l", str(mount_point)], check=False)


def fill(directory: Path) -> Path:
    """Writes a file until the filesystem has no space left. Unbuffered: a buffered file keeps what the
    last write could not store and fails again when it is closed (seen once in CI, while the service's
    WAL checkpoints wrote to the same filesystem)."""
    filler = directory / "filler"
    with filler.open("wb", buffering=0) as out, contextlib.suppress(OSError):
        while True:
            out.write(b"\0" * 65536)
    return filler


def test_a_full_disk_is_a_503_with_retry_after_and_nothing_is_lost(small_filesystem, tmp_path):
    url = f"sqlite:///{small_filesystem / 'co2ta.sqlite3'}"
    upgrade(url)
    engine = make_engine(url)
    session_factory = make_session_factory(engine)
    headers = manufacturer_headers(session_factory)
    environment = service_environment(url, tmp_path)
    service, base_url = start_api(environment, tmp_path / "serve.log", concurrency=0)
    try:
        with httpx.Client(base_url=base_url, timeout=60) as client:
            before = accepted_job_ids(client, headers, 2)
            filler = fill(small_filesystem)
            while_full = [post_demo(client, headers) for _ in range(8)]
            statuses = [response.status_code for response in while_full]
            # A commit may still overwrite the part of the WAL that its last checkpoint copied out (synced
            # like any other: accepted); once that is used, every write needs space the disk lacks.
            assert statuses == sorted(statuses) and set(statuses) <= {202, 503}, statuses
            refusals = [response for response in while_full if response.status_code == 503]
            assert len(refusals) >= 3 and all(int(response.headers["Retry-After"]) > 0 for response in refusals)
            accepted_while_full = [response.json()["job_id"] for response in while_full if response.status_code == 202]
            filler.unlink()
            time.sleep(0.1)
            after = accepted_job_ids(client, headers, 1)
            assert client.get("/readyz").status_code == 200
    finally:
        service.stop()
    with session_factory() as session:
        stored = session.scalars(select(Job.id)).all()
    assert sorted(stored) == sorted(before + accepted_while_full + after)
    engine.dispose()
