"""Service benchmark: submission latency with concurrent clients, and jobs per minute.

    python -m app.bench_service [--url URL] [--clients 50] [--submissions 300]

Without ``--url`` it starts its own service on a fresh SQLite database in a temporary folder (loopback
only) in two phases: first the API alone (``co2ta serve --concurrency 0``) takes the submissions, so
the latency is that of validation + persistence; then ``co2ta worker`` (one process per core) drains
the queue, and jobs per minute is measured from the first job's start to the last job's end. It is
compared with the ideal ``cores × 60 / per-case model time`` (model time measured here on one case).
With ``--url`` both happen at once on the given service. Each submission is the shipped CO2MPAS TA
demo input in its canonical JSON form (no workbook parsing).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from datetime import datetime
from importlib.resources import files

import httpx
import numpy as np

DEMO_INPUT = "co2mpas_conventional_ta.xlsx"
CO2TA = [sys.executable, "-m", "app.cli"]


def demo_case_json() -> tuple[bytes, float]:
    """The demo input's canonical JSON and the time (s) one correlation of it takes here."""
    from app.correlation import run_correlation
    from app.inputs import load_input

    validated = load_input(
        files("app.data").joinpath(DEMO_INPUT).read_bytes(), filename=DEMO_INPUT, mode="declaration"
    )
    started = time.perf_counter()
    run_correlation(validated)
    return validated.canonical_json(), time.perf_counter() - started


@contextmanager
def own_service():
    """An API without workers on a fresh database; yields its URL and a function that starts workers."""
    with tempfile.TemporaryDirectory(prefix="co2ta-bench-") as data_dir:
        environment = {
            **os.environ,
            "CO2TA_DATA_DIR": data_dir,
            "CO2TA_LOG_LEVEL": "WARNING",
            # the benchmark's one key submits far more than a client should: no rate limit here
            "CO2TA_SUBMISSION_RATE_PER_MINUTE": "1e9",
            "CO2TA_SUBMISSION_BURST": "1000000",
        }
        environment.pop("CO2TA_DATABASE_URL", None)
        subprocess.run([*CO2TA, "migrate"], env=environment, check=True, capture_output=True)
        api_key = _bench_key(environment)
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        processes = [_quiet([*CO2TA, "serve", "--port", str(port), "--concurrency", "0"], environment)]
        url = f"http://127.0.0.1:{port}"

        def start_workers(concurrency: int) -> None:
            processes.append(_quiet([*CO2TA, "worker", "--concurrency", str(concurrency)], environment))

        try:
            for _ in range(300):
                try:
                    if httpx.get(f"{url}/readyz").status_code == 200:
                        break
                except httpx.TransportError:
                    time.sleep(0.2)
            yield url, start_workers, api_key
        finally:
            for process in processes:
                process.terminate()
            for process in processes:
                process.wait(60)


def _bench_key(environment: dict) -> str:
    """A manufacturer key of a benchmark organisation owning the demo's WMI, made with the CLI."""
    subprocess.run(
        [*CO2TA, "orgs", "create", "bench", "--kind", "manufacturer", "--wmi", "AAA"], env=environment, check=True, capture_output=True
    )
    created = subprocess.run(
        [*CO2TA, "keys", "create", "--org", "bench", "--role", "manufacturer"],
        env=environment, check=True, capture_output=True, text=True,
    )  # fmt: skip
    return created.stdout.strip()


def _quiet(command: list[str], environment: dict) -> subprocess.Popen:
    return subprocess.Popen(command, env=environment, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


async def submit_all(
    url: str, body: bytes, clients: int, submissions: int, api_key: str
) -> tuple[list[float], list[str], int]:
    latencies_s: list[float] = []
    job_ids: list[str] = []
    failures = 0
    remaining = iter(range(submissions))
    limits = httpx.Limits(max_connections=clients)
    headers = {"Authorization": f"Bearer {api_key}"}
    async with httpx.AsyncClient(base_url=url, timeout=120, limits=limits, headers=headers) as client:

        async def one_client() -> None:
            nonlocal failures
            for _ in remaining:
                started = time.perf_counter()
                response = await client.post(
                    "/api/v1/submissions?mode=declaration",
                    content=body,
                    headers={"content-type": "application/json"},
                )
                latencies_s.append(time.perf_counter() - started)
                if response.status_code == 202:
                    job_ids.append(response.json()["job_id"])
                else:
                    failures += 1

        await asyncio.gather(*(one_client() for _ in range(clients)))
    return latencies_s, job_ids, failures


def wait_for_jobs(url: str, job_ids: list[str], timeout_seconds: float, api_key: str) -> list[dict]:
    """Waits until the queue is empty (one light request per poll, so that polling does not compete with
    the workers for the cores), then reads each job once."""
    deadline = time.monotonic() + timeout_seconds
    with httpx.Client(base_url=url, timeout=60, headers={"Authorization": f"Bearer {api_key}"}) as client:
        while time.monotonic() < deadline:
            counts = client.get("/readyz").json()["jobs"]
            if counts["queued"] == counts["running"] == 0:
                break
            time.sleep(1)
        return [client.get(f"/api/v1/jobs/{job_id}").json() for job_id in job_ids]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", help="a running service; default: start one")
    parser.add_argument("--key", default=os.environ.get("CO2TA_API_KEY"), help="API key for --url [CO2TA_API_KEY]")
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--submissions", type=int, default=300)
    parser.add_argument(
        "--concurrency", type=int, default=os.cpu_count() or 1, help="workers of the own service"
    )
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds to wait for the jobs")
    options = parser.parse_args(argv)

    body, model_seconds = demo_case_json()
    print(
        f"input: {DEMO_INPUT} as canonical JSON ({len(body)} bytes); one correlation here: {model_seconds:.2f} s"
    )
    if options.url is not None and not options.key:
        parser.error("--url needs an API key (--key or CO2TA_API_KEY)")
    service = own_service() if options.url is None else _existing(options.url, options.key)
    with service as (url, start_workers, api_key):
        job_ids: list[str] = []
        for clients in (1, options.clients):
            count = options.submissions if clients > 1 else min(options.submissions, 50)
            latencies_s, new_job_ids, failures = asyncio.run(submit_all(url, body, clients, count, api_key))
            latencies_ms = np.array(latencies_s) * 1000
            print(
                f"submissions: {len(latencies_s)} with {clients} concurrent client(s), {failures} refused; latency "
                f"p50 {np.percentile(latencies_ms, 50):.1f} ms, p99 {np.percentile(latencies_ms, 99):.1f} ms"
            )
            job_ids += new_job_ids
        start_workers(options.concurrency)
        jobs = wait_for_jobs(url, job_ids, options.timeout, api_key)
    done = [job for job in jobs if job["status"] == "succeeded"]
    if not done:
        print("no job succeeded")
        return
    first_start = min(datetime.fromisoformat(job["started_at"]) for job in done)
    last_end = max(datetime.fromisoformat(job["finished_at"]) for job in done)
    minutes = (last_end - first_start).total_seconds() / 60
    ideal = options.concurrency * 60 / model_seconds
    print(
        f"jobs: {len(done)} succeeded, {len(jobs) - len(done)} not; {len(done) / minutes:.1f} jobs/min with "
        f"{options.concurrency} workers (ideal {ideal:.1f} = {options.concurrency} x 60 / {model_seconds:.2f} s)"
    )


@contextmanager
def _existing(url: str, api_key: str):
    yield url, lambda _concurrency: None, api_key


if __name__ == "__main__":
    main()
