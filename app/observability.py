"""Structured logs and Prometheus metrics: the one logging configuration of every co2ta process.

Logs are ``key=value`` lines (logfmt), one per event, e.g.::

    ts=2026-12-13T13:10:00.123Z level=INFO logger=co2ta.worker pid=4711 job_id=3f… msg="job 3f…: succeeded"

``job_id`` is attached to every line logged while a worker holds a job (``job_context``), so
``grep job_id=<id>`` follows one job through claims, retries and its result.

Metrics are read from the database when ``/metrics`` is scraped: jobs, results and deliveries are
written by worker processes (possibly on other machines), so the database is the one place where
their counts are complete and survive restarts. The API process adds its own request counters and
latencies.
"""

from __future__ import annotations

import contextvars
import logging
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime

from prometheus_client import CollectorRegistry, Counter, Histogram
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, HistogramMetricFamily
from sqlalchemy import Float, case, cast, func, select
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import Job, OutboxDelivery
from app.services.submissions import AcceptedSubmission

_current_job_id: contextvars.ContextVar[str | None] = contextvars.ContextVar("job_id", default=None)

JOB_DURATION_BUCKETS_SECONDS = (0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0)
REQUEST_DURATION_BUCKETS_SECONDS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
JOB_STATUSES = ("queued", "running", "succeeded", "failed")
DELIVERY_STATUSES = ("pending", "delivered")


@contextmanager
def job_context(job_id: str) -> Iterator[None]:
    """Every log line of this thread (and threads it starts with a copied context) names the job."""
    token = _current_job_id.set(job_id)
    try:
        yield
    finally:
        _current_job_id.reset(token)


class LogfmtFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        moment = datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds")
        fields = {
            "ts": moment.replace("+00:00", "Z"),
            "level": record.levelname,
            "logger": record.name,
            "pid": record.process,
        }
        job_id = getattr(record, "job_id", None) or _current_job_id.get()
        if job_id:
            fields["job_id"] = job_id
        fields["msg"] = record.getMessage()
        if record.exc_info:
            fields["exc"] = self.formatException(record.exc_info)
        return " ".join(f"{key}={_logfmt_value(value)}" for key, value in fields.items())


def _logfmt_value(value: object) -> str:
    text = str(value)
    if text and not any(character in text for character in ' "=\n\t'):
        return text
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t")
    return f'"{escaped}"'


def configure_logging(level: str) -> None:
    """One handler on the root logger, writing logfmt lines to stderr; uvicorn's loggers propagate to it."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(LogfmtFormatter())
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access"):
        uvicorn_logger = logging.getLogger(name)
        uvicorn_logger.handlers[:] = []
        uvicorn_logger.propagate = True


class ServiceMetrics:
    """The API process's registry: request metrics kept in memory, queue and delivery state from the
    database at scrape time."""

    def __init__(self, session_factory: sessionmaker[Session]):
        self.registry = CollectorRegistry()
        self.requests = Counter(
            "co2ta_http_requests",
            "HTTP requests answered by this API process",
            ["method", "route", "status"],
            registry=self.registry,
        )
        self.request_seconds = Histogram(
            "co2ta_http_request_duration_seconds",
            "time to answer an HTTP request in this API process",
            ["method", "route"],
            buckets=REQUEST_DURATION_BUCKETS_SECONDS,
            registry=self.registry,
        )
        self.submission_stage_seconds = Histogram(
            "co2ta_submission_stage_seconds",
            "time of an accepted submission's stages in the submission process: validation (reading and "
            "checking the input, its canonical form) and persistence (the database write and its sync)",
            ["stage"],
            buckets=REQUEST_DURATION_BUCKETS_SECONDS,
            registry=self.registry,
        )
        self.database_unavailable = Counter(
            "co2ta_database_unavailable",
            "requests answered 503 because the database was locked, full or unreachable",
            registry=self.registry,
        )
        self.registry.register(_DatabaseCollector(session_factory))

    def observe_request(self, method: str, route: str, status: int, seconds: float) -> None:
        self.requests.labels(method, route, str(status)).inc()
        self.request_seconds.labels(method, route).observe(seconds)

    def observe_submission(self, accepted: AcceptedSubmission) -> None:
        for stage, seconds in submission_stages(accepted).items():
            self.submission_stage_seconds.labels(stage).observe(seconds)


def submission_stages(accepted: AcceptedSubmission) -> dict[str, float]:
    """The timed stages of an accepted submission (seconds): none for one recovered from the database."""
    stages = {"validation": accepted.validation_seconds, "persistence": accepted.persistence_seconds}
    return {stage: seconds for stage, seconds in stages.items() if seconds is not None}


class _DatabaseCollector:
    def __init__(self, session_factory: sessionmaker[Session]):
        self.session_factory = session_factory

    def describe(self):
        return []  # collected per scrape; nothing to check at registration

    def collect(self):
        with self.session_factory() as session:
            yield from _queue_metrics(session)
            yield _job_duration_histogram(session)
            yield from _delivery_metrics(session)


def _queue_metrics(session: Session):
    rows = dict(session.execute(select(Job.status, func.count()).group_by(Job.status)).all())
    jobs = GaugeMetricFamily(
        "co2ta_jobs", "jobs by status (queued + running is the queue depth)", labels=["status"]
    )
    for status in JOB_STATUSES:
        jobs.add_metric([status], rows.get(status, 0))
    yield jobs
    yield GaugeMetricFamily(
        "co2ta_queue_depth", "jobs queued or running", value=rows.get("queued", 0) + rows.get("running", 0)
    )
    failures = CounterMetricFamily("co2ta_job_failures", "failed job attempts", labels=["kind"])
    (retried,) = session.execute(
        select(func.coalesce(func.sum(case((Job.attempts > 1, Job.attempts - 1), else_=0)), 0))
    ).one()
    failures.add_metric(["retried_attempt"], float(retried))
    failures.add_metric(["failed_job"], float(rows.get("failed", 0)))
    yield failures


def _job_duration_histogram(session: Session) -> HistogramMetricFamily:
    """Seconds from a job's first claim to its end, for finished jobs."""
    seconds = _seconds_between(session, Job.started_at, Job.finished_at)
    bucket_columns = [
        func.sum(case((seconds <= bound, 1), else_=0)) for bound in JOB_DURATION_BUCKETS_SECONDS
    ]
    finished = (
        Job.status.in_(("succeeded", "failed")),
        Job.started_at.is_not(None),
        Job.finished_at.is_not(None),
    )
    row = session.execute(
        select(func.count(), func.coalesce(func.sum(seconds), 0.0), *bucket_columns).where(*finished)
    ).one()
    count, total, *cumulative = row
    buckets = [
        (f"{bound:g}", float(value or 0))
        for bound, value in zip(JOB_DURATION_BUCKETS_SECONDS, cumulative, strict=True)
    ]
    buckets.append(("+Inf", float(count)))
    return HistogramMetricFamily(
        "co2ta_job_duration_seconds",
        "first claim to end of finished jobs",
        buckets=buckets,
        sum_value=float(total),
    )


def _seconds_between(session: Session, start, end):
    if session.bind.dialect.name == "postgresql":
        return func.extract("epoch", end - start)
    return cast((func.julianday(end) - func.julianday(start)) * 86400.0, Float)


def _delivery_metrics(session: Session):
    rows = dict(
        session.execute(select(OutboxDelivery.status, func.count()).group_by(OutboxDelivery.status)).all()
    )
    deliveries = GaugeMetricFamily("co2ta_deliveries", "EC record deliveries by status", labels=["status"])
    for status in DELIVERY_STATUSES:
        deliveries.add_metric([status], rows.get(status, 0))
    yield deliveries
    (attempts,) = session.execute(select(func.coalesce(func.sum(OutboxDelivery.attempts), 0))).one()
    yield CounterMetricFamily(
        "co2ta_delivery_attempts", "POSTs of EC records to the receiver", value=float(attempts)
    )


class RequestMetricsMiddleware:
    """ASGI middleware timing every HTTP request by route template (not raw path: ids would explode the
    label set)."""

    def __init__(self, app, metrics: ServiceMetrics):
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        status = 500

        async def recording_send(message):
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, recording_send)
        finally:
            route = scope.get("route")
            template = getattr(route, "path", None) or "unmatched"
            self.metrics.observe_request(scope["method"], template, status, time.perf_counter() - started)
            if status == 503:
                self.metrics.database_unavailable.inc()
