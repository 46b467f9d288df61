"""The real PostgreSQL server restarted while clients submit and workers run: the service recovers and no
accepted submission is lost.

This restarts the machine's PostgreSQL cluster (``pg_ctlcluster … restart``), so it needs root and
disturbs anything else using that server at the moment; it is marked ``disruptive``
(``-m "not disruptive"`` leaves it out). The server is started again afterwards whatever happens.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import threading
import time
from collections import Counter
from pathlib import Path

import httpx
import pytest
from helpers.databases import fresh_database
from reliability_helpers import (
    assert_each_job_completed_exactly_once,
    demo_case_json,
    jobs_by_status,
    manufacturer_headers,
    service_environment,
    start_api,
    wait_until,
)

from app.db.session import make_engine, make_session_factory

pytestmark = [pytest.mark.slow, pytest.mark.postgres, pytest.mark.disruptive, pytest.mark.timeout(300)]


def cluster_version() -> str:
    if os.geteuid() != 0 or shutil.which("pg_ctlcluster") is None or not Path("/etc/postgresql").is_dir():
        pytest.skip("restarting PostgreSQL needs root and pg_ctlcluster")
    return sorted(os.listdir("/etc/postgresql"), key=lambda v: [int(p) for p in v.split(".") if p.isdigit()])[
        -1
    ]


def pg_ctlcluster(version: str, action: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["pg_ctlcluster", "--skip-systemctl-redirect", version, "main", action],
        capture_output=True,
        text=True,
    )


def server_ready() -> bool:
    return subprocess.run(["pg_isready", "-q", "-h", "127.0.0.1", "-p", "5432"]).returncode == 0


@pytest.fixture
def restartable_postgres(tmp_path):
    version = cluster_version()
    databases = fresh_database("postgresql", tmp_path)
    url = next(databases)
    try:
        yield version, url
    finally:
        if not server_ready():
            pg_ctlcluster(version, "start")
        wait_until(server_ready, 60, "PostgreSQL to be up again")
        next(databases, None)  # drops the schema


class Submitter(threading.Thread):
    """A client that submits until stopped; a 503 or a dropped connection is retried later, as a
    client told ``Retry-After`` would. Keeps the job id of every 202 and the count of each outcome."""

    def __init__(self, url: str, headers: dict):
        super().__init__(daemon=True)
        self.url, self.headers = url, {**headers, "content-type": "application/json"}
        self.accepted: list[str] = []
        self.outcomes: Counter[str] = Counter()
        self.stopping = threading.Event()

    def run(self) -> None:
        with httpx.Client(base_url=self.url, timeout=30) as client:
            while not self.stopping.is_set():
                try:
                    response = client.post(
                        "/api/v1/submissions?mode=ta", content=demo_case_json(), headers=self.headers
                    )
                except httpx.TransportError as error:
                    self.outcomes[type(error).__name__] += 1
                    time.sleep(0.2)
                    continue
                self.outcomes[str(response.status_code)] += 1
                if response.status_code == 202:
                    self.accepted.append(response.json()["job_id"])
                time.sleep(0.2 if response.status_code == 202 else 0.5)


def test_a_postgresql_restart_mid_run_loses_no_accepted_submission(restartable_postgres, tmp_path):
    version, url = restartable_postgres
    engine = make_engine(url)
    session_factory = make_session_factory(engine)
    headers = manufacturer_headers(session_factory)
    service, base_url = start_api(service_environment(url, tmp_path), tmp_path / "serve.log", concurrency=2)
    submitter = Submitter(base_url, headers)
    try:
        submitter.start()
        wait_until(lambda: len(submitter.accepted) >= 5, 60, "the first submissions", service)
        restarted = pg_ctlcluster(version, "restart")
        assert restarted.returncode == 0, restarted.stderr
        accepted_at_restart = len(submitter.accepted)
        wait_until(
            lambda: len(submitter.accepted) >= accepted_at_restart + 5,
            90,
            "submissions after the restart",
            service,
        )
        submitter.stopping.set()
        submitter.join(60)
        job_ids = list(submitter.accepted)
        wait_until(
            lambda: jobs_by_status(session_factory, job_ids)["succeeded"] == len(job_ids),
            180,
            "every job",
            service,
        )
    finally:
        submitter.stopping.set()
        service.stop()
    print(f"outcomes across the restart: {dict(submitter.outcomes)}")
    assert set(submitter.outcomes) <= {"202", "503", "ConnectError", "RemoteProtocolError", "ReadError"}, (
        submitter.outcomes
    )
    assert_each_job_completed_exactly_once(session_factory, job_ids)
    engine.dispose()
