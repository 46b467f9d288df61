"""Real service processes on loopback for the fault tests: `co2ta serve` / `co2ta worker` subprocesses
(``helpers.processes``, re-exported here) with fast recovery settings, a notification receiver that can
be taken down, and the shipped demo case as submissions."""

from __future__ import annotations

import json
import os
import threading
from collections import Counter
from functools import cache
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib.resources import files
from pathlib import Path

from helpers.processes import CO2TA as CO2TA
from helpers.processes import ServiceProcess as ServiceProcess
from helpers.processes import free_port
from helpers.processes import start_api as start_api
from helpers.processes import wait_until as wait_until
from sqlalchemy import select

from app.db.models import Job, NotificationRecord, Result

DEMO_INPUT = "co2mpas_conventional_ta.xlsx"
FAST_RECOVERY = {
    "CO2TA_LEASE_SECONDS": "2",
    "CO2TA_HEARTBEAT_SECONDS": "0.5",
    "CO2TA_POLL_INTERVAL_SECONDS": "0.05",
    "CO2TA_RETRY_BACKOFF_SECONDS": "0.2",
    "CO2TA_NOTIFY_BACKOFF_SECONDS": "0.2",
    "CO2TA_NOTIFY_MAX_BACKOFF_SECONDS": "1",
    "CO2TA_NOTIFY_TIMEOUT_SECONDS": "2",
}


@cache
def demo_case_json() -> bytes:
    """The shipped TA demo's vehicle H alone (a one-vehicle family) in its canonical JSON form: half the
    model time of the H + L family per job, for the same queue, lease and delivery work; no workbook
    parsing per submission."""
    from app.inputs import load_input

    data = files("app.data").joinpath(DEMO_INPUT).read_bytes()
    case = json.loads(load_input(data, filename=DEMO_INPUT, mode="ta").canonical_json())
    case["wltp_l"] = case["nedc_l"] = None
    return load_input(json.dumps(case).encode(), mode="ta").canonical_json()


def submit_demo(session_factory, settings, mode: str = "ta") -> str:
    """Queues the demo case as the service itself (no HTTP); returns the job id."""
    from app.security import SERVICE
    from app.services.submissions import submit

    return submit(session_factory, settings, demo_case_json(), mode=mode, principal=SERVICE).job_id


def manufacturer_headers(session_factory) -> dict[str, str]:
    """An organisation owning the demo's WMI and a manufacturer API key for it, as request headers."""
    from app.services.access import create_key, create_organisation
    from app.services.submissions import manufacturer_of

    wmi = manufacturer_of(json.loads(demo_case_json())["vehicle_family_id"])
    create_organisation(session_factory, "Reliability Motors", "manufacturer", wmis=(wmi,))
    key = create_key(session_factory, "Reliability Motors", "manufacturer").key
    return {"Authorization": f"Bearer {key}"}


def auditor_headers(session_factory) -> dict[str, str]:
    """A Commission organisation and an auditor API key for it (the key a metrics scraper holds), as
    request headers."""
    from app.services.access import create_key, create_organisation

    create_organisation(session_factory, "Reliability Commission", "commission")
    key = create_key(session_factory, "Reliability Commission", "auditor").key
    return {"Authorization": f"Bearer {key}"}


def service_environment(database_url: str, data_dir: Path, **overrides: str) -> dict[str, str]:
    environment = {**os.environ, **FAST_RECOVERY, "CO2TA_DATABASE_URL": database_url}
    environment["CO2TA_DATA_DIR"] = str(data_dir)
    environment.update(overrides)
    return environment


def jobs_by_status(session_factory, job_ids) -> Counter:
    with session_factory() as session:
        statuses = session.execute(select(Job.status).where(Job.id.in_(list(job_ids)))).scalars().all()
    return Counter(statuses)


def assert_each_job_completed_exactly_once(session_factory, job_ids: list[str]) -> list[Job]:
    """Every job succeeded with one result; TA results have one EC record each and the records form an
    unbroken hash chain (no record lost, duplicated or written twice under a lost lease)."""
    with session_factory() as session:
        jobs = session.scalars(select(Job).where(Job.id.in_(job_ids))).all()
        result_ids = session.scalars(select(Result.id)).all()
        records = session.scalars(select(NotificationRecord).order_by(NotificationRecord.sequence)).all()
    assert sorted(job.id for job in jobs) == sorted(job_ids)
    assert Counter(job.status for job in jobs) == {"succeeded": len(job_ids)}
    assert sorted(result_ids) == sorted(job_ids)
    assert sorted(record.result_id for record in records) == sorted(job_ids)
    assert [record.sequence for record in records] == list(range(1, len(records) + 1))
    for previous, record in zip(records, records[1:], strict=False):
        assert record.previous_sha256 == previous.record_sha256
    return jobs


class NotificationReceiver:
    """The EC's receiving end on a fixed loopback port. ``up()``/``down()`` start and stop listening
    (down: connections are refused). It answers 503 while ``refusing``; ``accepted`` counts the records
    it acknowledged with 2xx per idempotency key."""

    def __init__(self):
        self.port = free_port()
        self.accepted: Counter[str] = Counter()
        self.records: dict[str, dict] = {}
        self.refusing = False
        self._server: ThreadingHTTPServer | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/ec/records"

    def up(self) -> None:
        receiver = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):
                record = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                status = 503 if receiver.refusing else 202
                if status == 202:
                    key = self.headers["Idempotency-Key"]
                    receiver.accepted[key] += 1
                    receiver.records[key] = record
                self.send_response(status)
                self.send_header("Content-Length", "0")
                self.end_headers()

            def log_message(self, *_args):
                pass

        ThreadingHTTPServer.allow_reuse_address = True
        self._server = ThreadingHTTPServer(("127.0.0.1", self.port), Handler)
        threading.Thread(target=self._server.serve_forever, daemon=True).start()

    def down(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None
