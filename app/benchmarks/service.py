"""Service benchmark: submission latency with concurrent clients, and jobs per minute.

    python -m app.benchmarks.service [--url URL | --database-url URL] [--clients 50] [--submissions 300]
        [--rate R [R ...]] [--warm-up 20] [--settle 15] [--model-runs N]

Without ``--url`` it starts its own service on a fresh SQLite database in a temporary folder (or the
empty database ``--database-url`` names: PostgreSQL, say), on loopback only, in two phases. First the
API alone (``co2ta serve --concurrency 0``: no worker runs, so the cores serve only submissions) takes
the submissions, so the latency is that of validation + persistence
(HTTP, parsing, rules, canonical form, SHA-256, database insert). A few submissions warm it up first
and are not counted (a service's first requests load code and caches: 90, 50, 40 ms for 20 after):

* one client, one submission after another;
* ``--clients`` clients back to back (closed loop): the API saturated. This gives the submission
  capacity; its latency is mostly waiting in line (Little's law: clients / capacity);
* ``--clients`` concurrent clients, each on its own connection, sending the submissions of one random
  (Poisson) schedule at a total of ``--rate`` submissions/s (default: half the measured capacity;
  several rates give one phase each, each after a pause of ``--settle`` s): latency under load without
  a standing queue, counted from each submission's scheduled time.

Each phase also gives the part of its submissions' time spent in validation + persistence proper, as
the service's ``Server-Timing`` header states it (from the submission process's receipt of the input
to its commit): the rest is HTTP, the hand-over to a submission process, and waiting for a free one or
for a core.

Then ``co2ta worker`` (``--concurrency`` processes, default one per core) drains the queue, and jobs
per minute is measured from the first job's start to the last job's end. It is compared with the ideal
``workers × 60 / per-case model time``, the model time being the mean of the jobs' own
``model_seconds`` (the correlation's wall time in the worker, in the same run): a worker runs one job
at a time, so the rest of a job's time is the service's overhead (with more workers than cores their
model time includes waiting for a core). For reference, the ideal is also given with ``cores × 60 /``
the median of warm correlations of the same case measured here before, on one BLAS thread like a
worker process, alone and with one process per core at once (from a common start, so that they
overlap): a core of this kind of virtual machine is much slower when the other is busy too, and its
speed drifts by 10-30 % within minutes, so a model time measured at another moment does not judge the
service. The workers' CPU time per job is printed too.
The figures the issue sets targets for say whether they meet them: the p99 of the one-client and paced
phases (≤ 50 ms; not the saturated phase, whose latency is the length of its line), both through HTTP
and of validation + persistence alone, and jobs per minute (≥ 90 % of the in-run ideal).
With ``--url`` everything happens at once on the given service. Each submission is the shipped CO2MPAS
TA demo input in its canonical JSON form (no workbook parsing).
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import multiprocessing
import os
import random
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime
from importlib.resources import files

import httpx
import numpy as np

from app.process.cores import usable_cores
from app.process.procfs import tree_cpu_seconds

DEMO_INPUT = "co2mpas_conventional_ta.xlsx"
# A paced phase starts this long after the phase before it (``--settle``). The saturated phase leaves
# the service writing its backlog out (on SQLite the WAL checkpoints of 300 x 900 kB): a paced phase
# started at once had a p99 of 506 ms at 15/s where the same phase 15 s later, or run twice, had 83-96 ms.
SETTLE_SECONDS = 15.0
CO2TA = [sys.executable, "-m", "app.cli"]
# Issue targets: a submission's p99 with 50 concurrent clients ("for validation + persistence": judged
# both through HTTP and in the submission process), and jobs per minute within 10 % of workers x 60 /
# the per-case model time.
P99_TARGET_MS = 50.0
JOBS_TARGET_SHARE = 0.90


def demo_case_json() -> bytes:
    """The demo input's canonical JSON: what each benchmark submission sends."""
    from app.inputs import load_input

    data = files("app.data").joinpath(DEMO_INPUT).read_bytes()
    return load_input(data, filename=DEMO_INPUT, mode="declaration").canonical_json()


def warm_model_seconds(body: bytes, runs: int = 5, barrier=None) -> float:
    """Median wall time (s) of ``runs`` warm correlations of ``body`` in this process, on one BLAS thread
    as in a worker process; with ``barrier``, timed only once every process waiting on it has warmed up
    too."""
    from threadpoolctl import threadpool_limits

    from app.benchmarks.model import median_seconds
    from app.correlation import run_correlation
    from app.inputs import load_input

    validated = load_input(body, mode="declaration")
    with threadpool_limits(1):
        run_correlation(validated)
        if barrier is not None:
            barrier.wait()
        return median_seconds(lambda: run_correlation(validated), runs, warm_up=False)


def _report_warm_model_seconds(body: bytes, runs: int, barrier, results) -> None:
    results.put(warm_model_seconds(body, runs, barrier))


def parallel_model_seconds(body: bytes, processes: int, runs: int = 15) -> float:
    """Per-case model time with ``processes`` processes correlating at once, one per core (the median of
    their medians), timed from a barrier that all pass once warm so that the runs overlap: what a core
    gives a correlation while the other cores work too. On this kind of virtual machine a core is slower
    then than when it runs alone, whatever the program."""
    context = multiprocessing.get_context("spawn")
    barrier, results = context.Barrier(processes), context.SimpleQueue()
    workers = [
        context.Process(target=_report_warm_model_seconds, args=(body, runs, barrier, results))
        for _ in range(processes)
    ]
    for worker in workers:
        worker.start()
    medians = [results.get() for _ in workers]
    for worker in workers:
        worker.join()
    return float(np.median(medians))


def model_cpu_seconds_per_case(body: bytes, runs: int = 5) -> float:
    """Median CPU time (s) of one warm correlation of ``body`` on one BLAS thread: what a job cannot do
    without, whatever else runs on the machine."""
    from threadpoolctl import threadpool_limits

    from app.correlation import run_correlation
    from app.inputs import load_input

    validated = load_input(body, mode="declaration")
    timings = []
    with threadpool_limits(1):
        run_correlation(validated)
        for _ in range(runs):
            started = time.process_time()
            run_correlation(validated)
            timings.append(time.process_time() - started)
    return float(np.median(timings))


@contextmanager
def own_service(database_url: str | None = None):
    """An API without workers on a fresh database (``database_url``, which must be empty, or a SQLite file
    in a temporary folder); yields its URL, a function that starts workers and an API key."""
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
        if database_url:
            environment["CO2TA_DATABASE_URL"] = database_url
        subprocess.run([*CO2TA, "migrate"], env=environment, check=True, capture_output=True)
        api_key = _bench_key(environment)
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        processes = [_quiet([*CO2TA, "serve", "--port", str(port), "--concurrency", "0"], environment)]
        url = f"http://127.0.0.1:{port}"

        def start_workers(concurrency: int) -> int:
            processes.append(_quiet([*CO2TA, "worker", "--concurrency", str(concurrency)], environment))
            return processes[-1].pid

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
        [*CO2TA, "orgs", "create", "bench", "--kind", "manufacturer", "--wmi", "AAA"],
        env=environment,
        check=True,
        capture_output=True,
    )
    created = subprocess.run(
        [*CO2TA, "keys", "create", "--org", "bench", "--role", "manufacturer"],
        env=environment, check=True, capture_output=True, text=True,
    )  # fmt: skip
    return created.stdout.strip()


def _quiet(command: list[str], environment: dict) -> subprocess.Popen:
    return subprocess.Popen(command, env=environment, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


class _KeepAliveConnection:
    """One HTTP/1.1 keep-alive connection of a benchmark client, on asyncio streams. The load generator
    runs on the cores it measures: httpx spent 3.8-5 ms of CPU on each 450 kB submission there, this
    about a tenth of that, so that the figures are the service's."""

    def __init__(self, url: str, headers: dict[str, str]):
        parsed = httpx.URL(url)
        self.host, self.port = parsed.host, parsed.port or 80
        self.headers = "".join(f"{name}: {value}\r\n" for name, value in {"Host": parsed.netloc.decode(), **headers}.items())
        self.streams: tuple[asyncio.StreamReader, asyncio.StreamWriter] | None = None

    async def post(self, path: str, body: bytes) -> tuple[int, bytes, dict[str, str]]:
        """The status, body and header fields (lower-case names) of the answer; ``OSError`` (or
        ``asyncio.IncompleteReadError``) when the connection fails, after which the next call opens a
        new one."""
        if self.streams is None:
            self.streams = await asyncio.open_connection(self.host, self.port)
        reader, writer = self.streams
        try:
            writer.write(
                f"POST {path} HTTP/1.1\r\n{self.headers}Content-Length: {len(body)}\r\n\r\n".encode() + body
            )
            await writer.drain()
            head = (await reader.readuntil(b"\r\n\r\n")).decode("latin-1").split("\r\n")
            fields = dict(line.split(":", 1) for line in head[1:] if ":" in line)
            fields = {name.strip().lower(): value.strip() for name, value in fields.items()}
            answer = await reader.readexactly(int(fields.get("content-length", "0")))
        except (OSError, asyncio.IncompleteReadError, ValueError):
            await self.close()
            raise
        if fields.get("connection", "").lower() == "close":
            await self.close()
        return int(head[0].split()[1]), answer, fields

    async def close(self) -> None:
        if self.streams is not None:
            self.streams[1].close()
            self.streams = None


@dataclass
class PhaseOutcome:
    """What one phase of submissions measured."""

    latencies_s: list[float] = field(default_factory=list)
    # validation + persistence of each accepted submission, and validation alone, as the service timed
    # them (Server-Timing)
    in_service_s: list[float] = field(default_factory=list)
    validation_s: list[float] = field(default_factory=list)
    job_ids: list[str] = field(default_factory=list)
    failures: int = 0  # refusals and connection errors
    wall_seconds: float = 0.0


def server_timing_seconds(header: str) -> dict[str, float]:
    """The durations of a ``Server-Timing`` header, in seconds by metric name."""
    durations = {}
    for metric in header.split(","):
        name, *parameters = (part.strip() for part in metric.split(";"))
        for parameter in parameters:
            if parameter.startswith("dur="):
                durations[name] = float(parameter[len("dur=") :]) / 1000
    return durations


async def submit_all(
    url: str, body: bytes, clients: int, submissions: int, api_key: str, rate_per_second: float | None = None
) -> PhaseOutcome:
    """``submissions`` submissions by ``clients`` concurrent clients, each on its own connection: back
    to back, or when ``rate_per_second`` is given at the random (Poisson) times of one schedule at that
    total rate, each sent by the next free client. A submission's latency is counted from its scheduled
    time, so that one kept waiting for a free client counts that wait too."""
    outcome = PhaseOutcome()
    headers = {"Authorization": f"Bearer {api_key}", "Content-Type": "application/json"}
    if rate_per_second is None:
        schedule = itertools.repeat(None, submissions)
    else:
        randomness = random.Random(1)
        schedule = itertools.accumulate(randomness.expovariate(rate_per_second) for _ in range(submissions))
    phase_started = time.perf_counter()

    async def one_client() -> None:
        connection = _KeepAliveConnection(url, headers)
        try:
            for offset_s in schedule:
                if offset_s is None:
                    started = time.perf_counter()
                else:
                    started = phase_started + offset_s
                    await asyncio.sleep(max(0.0, started - time.perf_counter()))
                try:
                    status, answer, fields = await connection.post("/api/v1/submissions?mode=declaration", body)
                except (OSError, asyncio.IncompleteReadError, ValueError):  # counted: the run still reports
                    outcome.failures += 1
                    continue
                outcome.latencies_s.append(time.perf_counter() - started)
                if status == 202:
                    outcome.job_ids.append(json.loads(answer)["job_id"])
                    stages = server_timing_seconds(fields.get("server-timing", ""))
                    outcome.in_service_s.append(stages["validation"] + stages["persistence"])
                    outcome.validation_s.append(stages["validation"])
                else:
                    outcome.failures += 1
        finally:
            await connection.close()

    await asyncio.gather(*(one_client() for _ in range(clients)))
    outcome.wall_seconds = time.perf_counter() - phase_started
    return outcome


def _latency_line(what: str, outcome: PhaseOutcome, judged: bool) -> str:
    """The phase's figures; ``judged`` adds whether its p99 meets ``P99_TARGET_MS`` (not for a saturated
    phase, whose latency is waiting in line)."""
    latencies_ms = np.array(outcome.latencies_s) * 1000
    p99_ms = np.percentile(latencies_ms, 99)
    line = (
        f"{what}: {len(latencies_ms)} submissions answered, {outcome.failures} refused or failed, "
        f"{len(latencies_ms) / outcome.wall_seconds:.1f}/s; "
        f"latency p50 {np.percentile(latencies_ms, 50):.1f} ms, p99 {p99_ms:.1f} ms"
    )
    if judged:
        line += _p99_verdict(p99_ms)
    if outcome.in_service_s:
        in_service_ms = np.array(outcome.in_service_s) * 1000
        in_service_p99_ms = np.percentile(in_service_ms, 99)
        line += (
            f"; of which validation + persistence in the submission process p50 "
            f"{np.percentile(in_service_ms, 50):.1f} ms, p99 {in_service_p99_ms:.1f} ms"
        )
        if judged:  # the words: "p99 ≤ 50 ms for validation + persistence"
            line += _p99_verdict(in_service_p99_ms)
        validation_ms = np.array(outcome.validation_s) * 1000
        persistence_ms = in_service_ms - validation_ms
        line += f": validation {_p50_p99(validation_ms)}, persistence {_p50_p99(persistence_ms)}"
    return line


def _p50_p99(durations_ms: np.ndarray) -> str:
    return f"p50 {np.percentile(durations_ms, 50):.1f} / p99 {np.percentile(durations_ms, 99):.1f} ms"


def wait_for_jobs(
    url: str,
    job_ids: list[str],
    timeout_seconds: float,
    api_key: str,
    workers_pid: int | None = None,
    workers: int = 1,
) -> tuple[list[dict], float | None]:
    """Waits until the queue is empty (one light request per poll, so that polling does not compete with
    the workers for the cores), then reads each job once. With ``workers_pid`` (the worker pool's
    process) also the workers' CPU seconds per job in steady state: from the poll at which every worker
    has finished a job (their imports and warm-up are behind them) to the end."""
    deadline = time.monotonic() + timeout_seconds
    first: tuple[int, float] | None = None
    cpu_per_job = None
    with httpx.Client(base_url=url, timeout=60, headers={"Authorization": f"Bearer {api_key}"}) as client:
        while time.monotonic() < deadline:
            counts = client.get("/readyz").json()["jobs"]
            if workers_pid is not None:
                finished = counts.get("succeeded", 0) + counts.get("failed", 0)
                if first is None and finished >= 2 * workers:
                    first = finished, tree_cpu_seconds(workers_pid)
                elif first is not None and finished > first[0]:
                    cpu_per_job = (tree_cpu_seconds(workers_pid) - first[1]) / (finished - first[0])
            if counts["queued"] == counts["running"] == 0:
                break
            time.sleep(1)
        return [client.get(f"/api/v1/jobs/{job_id}").json() for job_id in job_ids], cpu_per_job


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", help="a running service; default: start one")
    parser.add_argument(
        "--key", default=os.environ.get("CO2TA_API_KEY"), help="API key for --url [CO2TA_API_KEY]"
    )
    parser.add_argument(
        "--database-url", help="database of the own service [fresh SQLite]; must be empty"
    )
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--submissions", type=int, default=300, help="per concurrent phase")
    parser.add_argument(
        "--rate", type=float, nargs="+", help="submissions/s of the paced phases [half the capacity]"
    )
    parser.add_argument("--warm-up", type=int, default=20, help="submissions not counted, before the phases")
    parser.add_argument(
        "--settle", type=float, default=SETTLE_SECONDS, help="seconds of pause before each paced phase"
    )
    parser.add_argument(
        "--concurrency", type=int, default=usable_cores(), help="workers of the own service [one per core]"
    )
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds to wait for the jobs")
    parser.add_argument(
        "--model-runs",
        type=int,
        help="warm correlations timed for each reference model time [5 alone and for the CPU, 15 at once]",
    )
    options = parser.parse_args(argv)

    body = demo_case_json()
    model_seconds = warm_model_seconds(body, options.model_runs or 5)
    model_cpu_seconds = model_cpu_seconds_per_case(body, options.model_runs or 5)
    cores = min(options.concurrency, usable_cores())
    busy_model_seconds = parallel_model_seconds(body, cores, options.model_runs or 15)
    print(
        f"input: {DEMO_INPUT} as canonical JSON ({len(body)} bytes); one correlation here "
        f"(median of warm runs, one BLAS thread): {model_seconds:.3f} s alone, {busy_model_seconds:.3f} s with "
        f"{cores} at once; load average {os.getloadavg()[0]:.2f}"
    )
    if options.url is not None and not options.key:
        parser.error("--url needs an API key (--key or CO2TA_API_KEY)")
    if options.url is None:
        service = own_service(options.database_url)
    else:
        service = _existing(options.url, options.key)
    with service as (url, start_workers, api_key):
        print(
            "submission latency = validation + persistence through HTTP"
            + (" (API alone: no worker runs meanwhile)" if options.url is None else " (workers running)")
        )
        job_ids: list[str] = []
        if options.warm_up:
            job_ids += asyncio.run(submit_all(url, body, 1, options.warm_up, api_key)).job_ids
            print(f"warm-up: {options.warm_up} submissions from one client, not counted")
        phases = [("1 client, back to back", 1, min(options.submissions, 100), None)]
        phases.append(
            (
                f"{options.clients} clients, back to back (saturated)",
                options.clients,
                options.submissions,
                None,
            )
        )
        capacity = None
        for what, clients, count, rate in phases:
            if rate is not None:
                time.sleep(options.settle)
            outcome = asyncio.run(submit_all(url, body, clients, count, api_key, rate))
            print(_latency_line(what, outcome, judged=clients == 1 or rate is not None))
            job_ids += outcome.job_ids
            if capacity is None and clients == options.clients:  # the paced phases run at shares of this
                capacity = len(outcome.latencies_s) / outcome.wall_seconds
                phases += [
                    (
                        f"{options.clients} concurrent clients at {rate:.1f}/s in all ({rate / capacity:.0%} of the "
                        "saturated rate)",
                        options.clients,
                        options.submissions,
                        rate,
                    )
                    for rate in options.rate or [capacity / 2]
                ]
        workers_pid = start_workers(options.concurrency)
        jobs, cpu_per_job = wait_for_jobs(
            url, job_ids, options.timeout, api_key, workers_pid, options.concurrency
        )
    done = [job for job in jobs if job["status"] == "succeeded"]
    if not done:
        print("no job succeeded")
        return
    first_start = min(datetime.fromisoformat(job["started_at"]) for job in done)
    last_end = max(datetime.fromisoformat(job["finished_at"]) for job in done)
    minutes = (last_end - first_start).total_seconds() / 60
    rate = len(done) / minutes
    # the mean, not the median: the total model time is what bounds the rate
    in_run_model_seconds = float(np.mean([job["model_seconds"] for job in done]))
    job_seconds = np.median([_seconds_between(job["started_at"], job["finished_at"]) for job in done])
    # each worker runs one job at a time: doing nothing but the model, it would finish one per model time
    in_run_ideal = _ideal(options.concurrency, in_run_model_seconds)
    busy_ideal, alone_ideal = _ideal(cores, busy_model_seconds), _ideal(cores, model_seconds)
    print(
        f"jobs: {len(done)} succeeded, {len(jobs) - len(done)} not; {rate:.1f} jobs/min with "
        f"{options.concurrency} workers = {rate / in_run_ideal:.0%} of the ideal {in_run_ideal:.1f} "
        f"({options.concurrency} workers x 60 / {in_run_model_seconds:.3f} s, the mean model time in the "
        f"workers during the run; target ≥ {JOBS_TARGET_SHARE:.0%}: {_verdict(rate >= JOBS_TARGET_SHARE * in_run_ideal)}); "
        f"{rate / busy_ideal:.0%} of {busy_ideal:.1f} with the "
        f"model time of {cores} correlations at once before ({busy_model_seconds:.3f} s), "
        f"{rate / alone_ideal:.0%} of {alone_ideal:.1f} with one alone "
        f"({model_seconds:.3f} s); a job's median wall time in its worker {job_seconds * 1000:.0f} ms; "
        f"load average {os.getloadavg()[0]:.2f}"
    )

    if cpu_per_job is not None:
        print(
            f"CPU per job in the workers (steady state, load-independent): {cpu_per_job * 1000:.0f} ms for "
            f"{model_cpu_seconds * 1000:.0f} ms of model CPU: the workers' CPU would give "
            f"{cores * 60 / cpu_per_job:.0f} jobs/min on {cores} free cores = "
            f"{model_cpu_seconds / cpu_per_job:.0%} of {cores} x 60 / model CPU"
        )


def _verdict(met: bool) -> str:
    return "met" if met else "missed"


def _p99_verdict(p99_ms: float) -> str:
    return f" (target p99 ≤ {P99_TARGET_MS:g} ms: {_verdict(p99_ms <= P99_TARGET_MS)})"


def _ideal(processes: int, model_seconds: float) -> float:
    """Jobs per minute of ``processes`` processes doing nothing but the model."""
    return processes * 60 / model_seconds


def _seconds_between(start: str, end: str) -> float:
    return (datetime.fromisoformat(end) - datetime.fromisoformat(start)).total_seconds()


@contextmanager
def _existing(url: str, api_key: str):
    yield url, lambda _concurrency: None, api_key


if __name__ == "__main__":
    main()
