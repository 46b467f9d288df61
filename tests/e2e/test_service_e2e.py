"""End to end on a started server: `co2ta migrate`, `co2ta serve` (uvicorn and its embedded worker) in
subprocesses on a free loopback port; the CO2MPAS TA demo workbook goes through over HTTP."""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import threading
import time
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib.resources import files
from pathlib import Path

import httpx
import openpyxl
import pytest
from helpers.processes import CO2TA, ServiceProcess, free_port, start_api, wait_until

from app.jobs.worker import started_worker_pids
from app.services.verification import published_key, verify_document

pytestmark = pytest.mark.slow
XLSX = "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet"


class NotificationReceiver(ThreadingHTTPServer):
    """The EC's receiving end on loopback: keeps every POSTed record with its idempotency key."""

    def __init__(self):
        self.received: list[tuple[str, dict]] = []
        super().__init__(("127.0.0.1", 0), _ReceiverHandler)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}/ec/records"


class _ReceiverHandler(BaseHTTPRequestHandler):
    def do_POST(self):
        record = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        self.server.received.append((self.headers["Idempotency-Key"], record))
        self.send_response(202)
        self.send_header("Content-Length", "0")
        self.end_headers()

    def log_message(self, *_args):
        pass


@pytest.fixture(scope="module")
def receiver():
    server = NotificationReceiver()
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield server
    server.shutdown()


@pytest.fixture(scope="module")
def server(tmp_path_factory, receiver):
    data_dir = tmp_path_factory.mktemp("service")
    environment = {
        **os.environ,
        "CO2TA_DATA_DIR": str(data_dir),
        "CO2TA_LEASE_SECONDS": "10",
        "CO2TA_NOTIFY_URL": receiver.url,
    }
    environment.pop("CO2TA_DATABASE_URL", None)
    environment.pop("CO2TA_VALIDATION_PROCESSES", None)  # the service's default: submission processes
    refused = subprocess.run(
        [*CO2TA, "serve", "--port", str(free_port())], env=environment, capture_output=True
    )
    assert refused.returncode != 0 and b"co2ta migrate" in refused.stderr
    subprocess.run([*CO2TA, "migrate"], env=environment, check=True, capture_output=True)
    for organisation in (
        ["TAA", "--kind", "authority"],
        ["Demo Motors", "--kind", "manufacturer", "--wmi", "AAA"],
    ):
        subprocess.run(
            [*CO2TA, "orgs", "create", *organisation], env=environment, check=True, capture_output=True
        )
    created = subprocess.run(
        [*CO2TA, "keys", "create", "--org", "Demo Motors", "--role", "manufacturer"],
        env=environment, check=True, capture_output=True, text=True,
    )  # fmt: skip
    api_key = created.stdout.strip()
    service, base_url = start_api(environment, data_dir / "serve.log", concurrency=1)
    try:
        yield Service(base_url, api_key, environment, service)
    finally:
        service.stop()


@dataclass(frozen=True)
class Service:
    url: str
    api_key: str
    environment: dict
    process: ServiceProcess

    def client(self) -> httpx.Client:
        return httpx.Client(
            base_url=self.url, timeout=60, headers={"Authorization": f"Bearer {self.api_key}"}
        )


def submit_workbook(client: httpx.Client, data: bytes, mode: str = "ta") -> httpx.Response:
    return client.post(
        "/api/v1/submissions",
        data={"mode": mode},
        files={"file": ("co2mpas_conventional_ta.xlsx", data, XLSX)},
    )


def wait_for(client: httpx.Client, job_url: str) -> dict:
    deadline = time.monotonic() + 300
    while (job := client.get(job_url).json())["status"] not in ("succeeded", "failed"):
        assert time.monotonic() < deadline, job
        time.sleep(0.3)
    return job


def test_a_ta_submission_over_http_gives_result_report_and_a_verifiable_record(server, receiver, tmp_path):
    workbook = files("app.data").joinpath("co2mpas_conventional_ta.xlsx").read_bytes()
    with server.client() as client:
        accepted = submit_workbook(client, workbook)
        assert accepted.status_code == 202, accepted.text
        job = wait_for(client, accepted.json()["job_url"])
        assert job["status"] == "succeeded", job
        assert job["model_seconds"] > 0 and job["attempts"] == 1
        result = client.get(job["result_url"]).json()
        verdict = result["verdict"]
        for cycle in ("nedc_h", "nedc_l"):
            values = verdict["cycles"][cycle]
            expected = (values["predicted_g_km"] / values["declared_g_km"] - 1) * 100
            assert values["deviation_pct"] == pytest.approx(expected)
        assert verdict["overall"] in ("confirmed", "not_confirmed", "model_quality_failed")
        assert result["sampling"]["drawn"] and result["sampling"]["reused"] is False

        report = client.get(result["report_url"])
        assert report.status_code == 200 and report.headers["content-type"] == XLSX
        assert openpyxl.load_workbook(io.BytesIO(report.content)).sheetnames

        notification = client.get(result["notification_url"]).json()
        record = notification["record"]
        assert record["family_id"] == result["family_id"] and record["input_sha256"] == result["input_sha256"]
        assert record["cycles"]["nedc_h"]["deviation_pct"] == verdict["cycles"]["nedc_h"]["deviation_pct"]
        key = published_key(server.url, record["key_id"])
        assert verify_document(notification, key)[0] == []
        record_file = tmp_path / "record.json"
        record_file.write_text(json.dumps(record))
        verified = subprocess.run(
            [*CO2TA, "verify", str(record_file), "--url", server.url], capture_output=True, text=True
        )
        assert verified.returncode == 0 and "valid" in verified.stdout, verified.stderr
        record["draw"]["draw"] = (record["draw"]["draw"] + 1) % 100
        record_file.write_text(json.dumps(record))
        tampered = subprocess.run(
            [*CO2TA, "verify", str(record_file), "--url", server.url], capture_output=True, text=True
        )
        assert tampered.returncode != 0

        again = submit_workbook(client, workbook)
        second = client.get(wait_for(client, again.json()["job_url"])["result_url"]).json()
        assert second["sampling"]["reused"] is True
        assert second["sampling"]["draw"] == result["sampling"]["draw"]
        assert second["sampling"]["draw_result_id"] == result["result_id"]
        second_record = client.get(second["notification_url"]).json()["record"]
        assert second_record["previous_record_sha256"] == notification["record_sha256"]

        deadline = time.monotonic() + 30
        while client.get(second["notification_url"]).json()["delivery"]["status"] != "delivered":
            assert time.monotonic() < deadline, client.get(second["notification_url"]).json()["delivery"]
            time.sleep(0.2)
        delivered = dict(receiver.received)
        assert len(delivered) == len(receiver.received)  # once per idempotency key
        assert delivered[notification["notification_id"]]["signature"] == notification["record"]["signature"]
        assert delivered[second_record["record_id"]] == second_record
    ledger = subprocess.run(
        [*CO2TA, "audit", "verify"], env=server.environment, capture_output=True, text=True
    )
    assert ledger.returncode == 0 and "ledger verified" in ledger.stdout, ledger.stderr
    server_log = (Path(server.environment["CO2TA_DATA_DIR"]) / "serve.log").read_text()
    assert "/api/v1/submissions" in server_log  # uvicorn's access log is there, without the key
    assert server.api_key.split("_", 2)[2] not in server_log


def test_a_family_of_vehicle_l_alone_goes_through_the_started_service(server, tmp_path):
    """The JRC demo-2 workbook (input version 2.2.6, vehicle L only) as given: result and EC record."""
    shared = Path(__file__).resolve().parents[3] / "shared"
    workbook = (shared / "data" / "co2mpas-physics-cases" / "jrc-demo-2" / "case.xlsx").read_bytes()
    with server.client() as client:
        accepted = submit_workbook(client, workbook)
        assert accepted.status_code == 202, accepted.text
        job = wait_for(client, accepted.json()["job_url"])
        assert job["status"] == "succeeded", job
        result = client.get(job["result_url"]).json()
        assert result["document"]["nedc_h"] is None and result["deviation_pct"]["nedc_h"] is None
        assert result["verdict"]["vehicles"] == ["L"]
        record = client.get(result["notification_url"]).json()["record"]
    assert record["cycles"]["nedc_h"] is None
    assert record["cycles"]["nedc_l"]["deviation_pct"] == result["deviation_pct"]["nedc_l"]
    record_file = tmp_path / "record.json"
    record_file.write_text(json.dumps(record))
    verified = subprocess.run(
        [*CO2TA, "verify", str(record_file), "--url", server.url], capture_output=True, text=True
    )
    assert verified.returncode == 0 and "valid" in verified.stdout, verified.stderr


def test_invalid_input_is_a_422_with_every_error_and_nothing_is_queued(server):
    with server.client() as client:
        before = client.get("/readyz").json()["jobs"]
        refused = client.post(
            "/api/v1/submissions?mode=ta",
            content=b'{"vehicle_family_id": 7}',
            headers={"content-type": "application/json"},
        )
        assert refused.status_code == 422
        errors = refused.json()["errors"]
        assert len(errors) > 1 and all(set(error) == {"loc", "value", "rule", "message"} for error in errors)
        broken = submit_workbook(client, b"PK\x03\x04 not really a workbook")
        assert broken.status_code == 422 and broken.json()["errors"]
        assert client.get("/readyz").json()["jobs"] == before


def test_the_cli_submits_and_prints_the_summary(server):
    workbook = Path(str(files("app.data").joinpath("co2mpas_conventional_ta.xlsx")))
    done = subprocess.run(
        [*CO2TA, "submit", str(workbook), "--url", server.url, "--mode", "engineering"],
        capture_output=True,
        text=True,
        env={**os.environ, "CO2TA_API_KEY": server.api_key},
    )
    assert done.returncode == 0, done.stderr
    assert "NEDC-H: predicted" in done.stdout and "engineering runs never draw" in done.stdout
    assert re.search(r"NEDC-L: predicted [\d.]+ g/km \(95 % interval [\d.]+-[\d.]+\)", done.stdout), done.stdout


def test_the_embedded_worker_runs_at_a_lower_cpu_priority_than_the_api(server):
    """CO2TA_WORKER_NICENESS (default 10) is added to the worker's nice value only: the API process and
    its submission processes, forked by the same fork server, keep the service's."""
    api_niceness = os.getpriority(os.PRIO_PROCESS, server.process.process.pid)
    workers = wait_until(
        lambda: started_worker_pids(server.process.log_path.read_text(errors="replace")), 60, "the worker's start"
    )
    forked = set(server.process.worker_processes())  # the worker and the submission processes
    assert len(workers) == 1 and workers < forked
    assert [os.getpriority(os.PRIO_PROCESS, pid) for pid in workers] == [min(api_niceness + 10, 19)]
    assert {os.getpriority(os.PRIO_PROCESS, pid) for pid in forked - workers} == {api_niceness}
