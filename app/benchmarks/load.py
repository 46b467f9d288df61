"""Load test: N concurrent clients for a fixed time against a started service, on loopback.

    python -m app.benchmarks.load [--clients 50] [--duration 120] [--url URL --key KEY] [--json]

Each client is a closed loop, as a manufacturer's system would be: submit the shipped TA demo case (its
canonical JSON), poll its job every ``--poll`` seconds until it ends, submit the next. When the time is
up no new submission starts; the jobs already accepted are waited for and checked (``lost`` counts
accepted jobs that did not succeed). Reported: submission latency, jobs per minute (jobs finished
inside the window), submit-to-result latency, the error rate over every request, and the peak memory
of the worker processes and the API (sampled each second from /proc).
Submission latency is given apart for each client's first submission, which all clients send at the
same moment: that burst waits in one line (with 50 clients, about a second). For every later one it
is given with its parts as the service's ``Server-Timing`` header states them: the request's time in
the API, and of that the submission process's validation + persistence.

Without ``--url`` it starts its own service on a fresh SQLite database (or ``--database-url``):
``co2ta serve --concurrency 0`` for the API and ``co2ta worker`` with one process per core, each
client with its own API key (so that the per-key rate limit does not shape the load).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path

import httpx
import numpy as np

from app.benchmarks.service import demo_case_json, server_timing_seconds
from app.jobs.worker import started_worker_pids
from app.process.cores import usable_cores
from app.process.procfs import descendant_pids, pss_bytes, rss_bytes

CO2TA = [sys.executable, "-m", "app.cli"]
FINISHED = ("succeeded", "failed")


@dataclass
class ClientTally:
    submit_seconds: list[float] = field(default_factory=list)
    # of each accepted submission, as its Server-Timing header states: the request's time in the API,
    # and the part of it spent in validation + persistence
    in_api_seconds: list[float] = field(default_factory=list)
    in_service_seconds: list[float] = field(default_factory=list)
    job_ids: list[str] = field(default_factory=list)
    end_to_end_seconds: list[float] = field(default_factory=list)
    requests: int = 0
    errors: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class LoadReport:
    clients: int
    duration_seconds: float
    workers: int | None
    submissions: int
    # each client's first submission: all sent at once, they wait in one line
    opening_p50_ms: float
    opening_max_ms: float
    # every later submission
    submission_p50_ms: float
    submission_p99_ms: float
    submission_max_ms: float
    in_api_p50_ms: float
    in_api_p99_ms: float
    in_service_p50_ms: float
    in_service_p99_ms: float
    jobs_succeeded_in_window: int
    jobs_per_minute: float
    result_p50_seconds: float
    result_p99_seconds: float
    requests: int
    failed_requests: int
    error_rate_pct: float
    lost: int
    worker_peak_rss_mib: float | None
    worker_peak_rss_total_mib: float | None
    api_peak_rss_mib: float | None
    api_peak_rss_total_mib: float | None  # with its fork server, submission processes and resource tracker
    worker_peak_pss_total_mib: float | None  # the same sums, each shared page counted once in all
    api_peak_pss_total_mib: float | None
    first_errors: list[str]

    def lines(self) -> list[str]:
        memory = (
            f"worker memory: peak {self.worker_peak_rss_mib:.0f} MiB per process, "
            f"{self.worker_peak_rss_total_mib:.0f} MiB summed over the pool's processes (its {self.workers} "
            "workers, their fork server and resource tracker; the pages they share counted in each); "
            f"API {self.api_peak_rss_mib:.0f} MiB, {self.api_peak_rss_total_mib:.0f} MiB with its fork server "
            "and submission processes; each shared page counted once (PSS), the pool "
            f"{self.worker_peak_pss_total_mib:.0f} MiB and the API with its processes "
            f"{self.api_peak_pss_total_mib:.0f} MiB"
            if self.worker_peak_rss_mib is not None
            else "worker memory: not measured (service not started here)"
        )
        return [
            f"{self.clients} clients for {self.duration_seconds:.0f} s",
            f"submissions: {self.submissions}; the clients' first, sent at once: latency p50 "
            f"{self.opening_p50_ms:.0f} ms, max {self.opening_max_ms:.0f} ms; every later one: latency p50 "
            f"{self.submission_p50_ms:.0f} ms, p99 {self.submission_p99_ms:.0f} ms, max "
            f"{self.submission_max_ms:.0f} ms, of which in the API "
            f"p50 {self.in_api_p50_ms:.0f} / p99 {self.in_api_p99_ms:.0f} ms, and validation + persistence "
            f"p50 {self.in_service_p50_ms:.0f} / p99 {self.in_service_p99_ms:.0f} ms",
            f"jobs: {self.jobs_succeeded_in_window} finished in the window = {self.jobs_per_minute:.1f} jobs/min; "
            f"submit to result p50 {self.result_p50_seconds:.1f} s, p99 {self.result_p99_seconds:.1f} s",
            f"requests: {self.requests}, failed {self.failed_requests} ({self.error_rate_pct:.2f} %); lost jobs: {self.lost}",
            memory,
        ]


async def _client(
    client: httpx.AsyncClient, headers: dict, body: bytes, deadline: float, poll_seconds: float
) -> ClientTally:
    tally = ClientTally()
    submit_headers = {**headers, "content-type": "application/json"}
    while time.monotonic() < deadline:
        started = time.perf_counter()
        tally.requests += 1
        try:
            response = await client.post("/api/v1/submissions?mode=ta", content=body, headers=submit_headers)
        except httpx.HTTPError as error:
            tally.errors.append(f"submit: {type(error).__name__}: {error}")
            continue
        tally.submit_seconds.append(time.perf_counter() - started)
        if response.status_code != 202:
            tally.errors.append(f"submit: HTTP {response.status_code} {response.text[:200]}")
            await asyncio.sleep(poll_seconds)
            continue
        job_id = response.json()["job_id"]
        stages = server_timing_seconds(response.headers.get("server-timing", ""))
        tally.in_api_seconds.append(stages["total"])
        tally.in_service_seconds.append(stages["validation"] + stages["persistence"])
        tally.job_ids.append(job_id)
        while True:  # the job is followed to its end even past the deadline
            await asyncio.sleep(poll_seconds)
            tally.requests += 1
            try:
                polled = await client.get(f"/api/v1/jobs/{job_id}", headers=headers)
            except httpx.HTTPError as error:
                tally.errors.append(f"poll: {type(error).__name__}: {error}")
                continue
            if polled.status_code != 200:
                tally.errors.append(f"poll: HTTP {polled.status_code} {polled.text[:200]}")
                continue
            if polled.json()["status"] in FINISHED:
                tally.end_to_end_seconds.append(time.perf_counter() - started)
                break
    return tally


async def _run_clients(
    url: str, keys: list[str], body: bytes, duration_seconds: float, poll_seconds: float
) -> list[ClientTally]:
    deadline = time.monotonic() + duration_seconds
    limits = httpx.Limits(max_connections=len(keys) * 2)
    async with httpx.AsyncClient(base_url=url, timeout=120, limits=limits) as client:
        return await asyncio.gather(
            *(
                _client(client, {"Authorization": f"Bearer {key}"}, body, deadline, poll_seconds)
                for key in keys
            )
        )


def _final_jobs(url: str, headers: list[dict], tallies: list[ClientTally]) -> list[dict]:
    with httpx.Client(base_url=url, timeout=60) as client:
        return [
            client.get(f"/api/v1/jobs/{job_id}", headers=key_headers).json()
            for key_headers, tally in zip(headers, tallies, strict=True)
            for job_id in tally.job_ids
        ]


class MemorySampler(threading.Thread):
    """Peak resident memory of process trees, sampled once a second from /proc."""

    def __init__(self, worker_root: int, api_pid: int):
        super().__init__(daemon=True)
        self.worker_root, self.api_pid = worker_root, api_pid
        self.worker_peak = self.worker_total_peak = self.api_peak = self.api_total_peak = 0
        self.worker_pss_peak = self.api_pss_peak = 0
        self.stopping = threading.Event()

    def run(self) -> None:
        while not self.stopping.wait(1.0):
            worker_pids = descendant_pids(self.worker_root)
            workers = [rss_bytes(pid) for pid in worker_pids]
            self.worker_peak = max(self.worker_peak, *workers, 0)
            self.worker_total_peak = max(self.worker_total_peak, sum(workers))
            self.worker_pss_peak = max(self.worker_pss_peak, sum(pss_bytes(pid) for pid in worker_pids))
            api_tree = [self.api_pid, *descendant_pids(self.api_pid)]
            api = [rss_bytes(pid) for pid in api_tree]
            self.api_peak = max(self.api_peak, api[0])
            self.api_total_peak = max(self.api_total_peak, sum(api))
            self.api_pss_peak = max(self.api_pss_peak, sum(pss_bytes(pid) for pid in api_tree))


@contextmanager
def own_service(clients: int, workers: int, database_url: str | None, body: bytes):
    """API and worker processes on a fresh database; yields (url, keys, sampler)."""
    from app.db.session import make_engine, make_session_factory, upgrade
    from app.services.access import create_key, create_organisation
    from app.services.submissions import manufacturer_of

    with tempfile.TemporaryDirectory(prefix="co2ta-load-") as data_dir:
        url = database_url or f"sqlite:///{Path(data_dir) / 'co2ta.sqlite3'}"
        upgrade(url)
        engine = make_engine(url)
        session_factory = make_session_factory(engine)
        wmi = manufacturer_of(json.loads(body)["vehicle_family_id"])
        create_organisation(session_factory, "Load Test Motors", "manufacturer", wmis=(wmi,))
        keys = [create_key(session_factory, "Load Test Motors", "manufacturer").key for _ in range(clients)]
        engine.dispose()
        environment = {
            **os.environ,
            "CO2TA_DATA_DIR": data_dir,
            "CO2TA_DATABASE_URL": url,
            "CO2TA_LOG_LEVEL": "WARNING",
        }
        port = _free_port()
        log = open(Path(data_dir) / "service.log", "wb")  # noqa: SIM115 - closed with the folder below
        api = subprocess.Popen(
            [*CO2TA, "serve", "--port", str(port), "--concurrency", "0"],
            env=environment,
            stdout=log,
            stderr=log,
        )
        # the workers log their start (INFO), which the window waits for: on a loaded machine their imports
        # took most of a 10 s window, which then measured start-up instead of work
        pool = subprocess.Popen(
            [*CO2TA, "worker", "--concurrency", str(workers)],
            env={**environment, "CO2TA_LOG_LEVEL": "INFO"},
            stdout=log,
            stderr=log,
        )
        base_url = f"http://127.0.0.1:{port}"
        sampler = MemorySampler(pool.pid, api.pid)
        try:
            _wait_ready(base_url, api)
            _wait_workers_started(Path(data_dir) / "service.log", workers, pool)
            sampler.start()
            yield base_url, keys, sampler
        finally:
            sampler.stopping.set()
            for process in (api, pool):
                process.terminate()
            for process in (api, pool):
                process.wait(60)
            log.close()


def _free_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _wait_ready(url: str, api: subprocess.Popen) -> None:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if api.poll() is not None:
            raise RuntimeError(f"the API exited with code {api.returncode}")
        try:
            if httpx.get(f"{url}/readyz", timeout=5).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    raise RuntimeError(f"the API at {url} was not ready within 60 s")


def _wait_workers_started(log_path: Path, workers: int, pool: subprocess.Popen) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if pool.poll() is not None:
            raise RuntimeError(f"the worker pool exited with code {pool.returncode}")
        if len(started_worker_pids(log_path.read_text(errors="replace"))) >= workers:
            return
        time.sleep(0.2)
    raise RuntimeError(f"{workers} workers did not start within 120 s")


def run_load(
    clients: int = 50,
    duration_seconds: float = 120.0,
    poll_seconds: float = 1.0,
    workers: int | None = None,
    url: str | None = None,
    key: str | None = None,
    database_url: str | None = None,
) -> LoadReport:
    workers = workers or usable_cores()
    body = demo_case_json()
    if url is None:
        with own_service(clients, workers, database_url, body) as (base_url, keys, sampler):
            return _measure(base_url, keys, body, duration_seconds, poll_seconds, workers, sampler)
    if key is None:
        raise ValueError("a running service needs --key (an API key allowed to submit the demo's WMI)")
    return _measure(url, [key] * clients, body, duration_seconds, poll_seconds, None, None)


def _measure(
    url, keys, body, duration_seconds, poll_seconds, workers, sampler: MemorySampler | None
) -> LoadReport:
    window_start = datetime.now().astimezone()
    tallies = asyncio.run(_run_clients(url, keys, body, duration_seconds, poll_seconds))
    headers = [{"Authorization": f"Bearer {key}"} for key in keys]
    jobs = _final_jobs(url, headers, tallies)
    if sampler is not None:
        sampler.stopping.set()
    in_window = [
        job
        for job in jobs
        if job.get("status") == "succeeded"
        and (datetime.fromisoformat(job["finished_at"]) - window_start).total_seconds() <= duration_seconds
    ]
    opening_ms = _milliseconds(tallies, "submit_seconds", opening=True)
    submit_ms = _milliseconds(tallies, "submit_seconds")
    in_api_ms = _milliseconds(tallies, "in_api_seconds")
    in_service_ms = _milliseconds(tallies, "in_service_seconds")
    end_to_end = np.array([s for tally in tallies for s in tally.end_to_end_seconds] or [0.0])
    errors = [error for tally in tallies for error in tally.errors]
    requests = sum(tally.requests for tally in tallies)
    mib = 2**20
    return LoadReport(
        clients=len(keys),
        duration_seconds=duration_seconds,
        workers=workers,
        submissions=sum(len(tally.job_ids) for tally in tallies),
        opening_p50_ms=float(np.percentile(opening_ms, 50)),
        opening_max_ms=float(opening_ms.max()),
        submission_p50_ms=float(np.percentile(submit_ms, 50)),
        submission_p99_ms=float(np.percentile(submit_ms, 99)),
        submission_max_ms=float(submit_ms.max()),
        in_api_p50_ms=float(np.percentile(in_api_ms, 50)),
        in_api_p99_ms=float(np.percentile(in_api_ms, 99)),
        in_service_p50_ms=float(np.percentile(in_service_ms, 50)),
        in_service_p99_ms=float(np.percentile(in_service_ms, 99)),
        jobs_succeeded_in_window=len(in_window),
        jobs_per_minute=len(in_window) / (duration_seconds / 60),
        result_p50_seconds=float(np.percentile(end_to_end, 50)),
        result_p99_seconds=float(np.percentile(end_to_end, 99)),
        requests=requests,
        failed_requests=len(errors),
        error_rate_pct=100 * len(errors) / max(requests, 1),
        lost=sum(1 for job in jobs if job.get("status") != "succeeded"),
        worker_peak_rss_mib=sampler.worker_peak / mib if sampler else None,
        worker_peak_rss_total_mib=sampler.worker_total_peak / mib if sampler else None,
        api_peak_rss_mib=sampler.api_peak / mib if sampler else None,
        api_peak_rss_total_mib=sampler.api_total_peak / mib if sampler else None,
        worker_peak_pss_total_mib=sampler.worker_pss_peak / mib if sampler else None,
        api_peak_pss_total_mib=sampler.api_pss_peak / mib if sampler else None,
        first_errors=errors[:5],
    )


def _milliseconds(tallies: list[ClientTally], durations: str, opening: bool = False) -> np.ndarray:
    """The ``durations`` of every client's first submission (``opening``), or of all the later ones."""
    chosen = slice(0, 1) if opening else slice(1, None)
    return np.array([s for tally in tallies for s in getattr(tally, durations)[chosen]] or [0.0]) * 1000


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--duration", type=float, default=120.0, help="seconds of submitting")
    parser.add_argument("--poll", type=float, default=1.0, help="seconds between a client's job polls")
    parser.add_argument("--workers", type=int, help="worker processes of the own service [one per core]")
    parser.add_argument("--database-url", help="database of the own service [fresh SQLite]; must be empty")
    parser.add_argument("--url", help="a running service instead of an own one")
    parser.add_argument("--key", help="API key for --url")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    options = parser.parse_args(argv)
    report = run_load(
        options.clients,
        options.duration,
        options.poll,
        options.workers,
        options.url,
        options.key,
        options.database_url,
    )
    print(json.dumps(asdict(report)) if options.json else "\n".join(report.lines() + report.first_errors))


if __name__ == "__main__":
    main()
