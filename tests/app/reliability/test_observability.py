"""Structured logs name the job; /metrics reports the queue, job durations, failures and deliveries from
the database (SQLite and PostgreSQL) and the API's own requests."""

from __future__ import annotations

import io
import logging

import pytest
from fastapi.testclient import TestClient
from helpers.metrics import samples
from reliability_helpers import auditor_headers, manufacturer_headers, submit_demo

from app.config import Settings
from app.jobs import queue
from app.jobs.worker import Worker
from app.main import create_app
from app.observability import LogfmtFormatter, job_context

pytestmark = pytest.mark.slow


def test_logfmt_lines_carry_the_job_id_and_quote_what_needs_quoting():
    stream = io.StringIO()
    handler = logging.StreamHandler(stream)
    handler.setFormatter(LogfmtFormatter())
    logger = logging.getLogger("co2ta.test.logfmt")
    logger.addHandler(handler)
    logger.propagate = False
    try:
        with job_context("job-42"):
            logger.warning('said "hello"\nand left')
        logger.warning("plain")
    finally:
        logger.removeHandler(handler)
    first, second = stream.getvalue().splitlines()
    assert "level=WARNING logger=co2ta.test.logfmt" in first
    assert first.endswith('job_id=job-42 msg="said \\"hello\\"\\nand left"')
    assert "job_id=" not in second and second.endswith("msg=plain")


def test_metrics_and_worker_logs_follow_jobs_through_the_queue(database_url, session_factory, tmp_path):
    settings = Settings(database_url=database_url, data_dir=tmp_path, lease_seconds=30)
    succeeded, failed, waiting = (submit_demo(session_factory, settings) for _ in range(3))
    worker = Worker(settings, "worker-under-test")
    stream = io.StringIO()
    handler = logging.StreamHandler(stream)
    handler.setFormatter(LogfmtFormatter())
    worker_logger = logging.getLogger("co2ta.worker")
    worker_logger.addHandler(handler)
    worker_logger.setLevel(logging.INFO)
    try:
        worker.run_job(queue.claim(session_factory, "worker-under-test", 30))
    finally:
        worker_logger.removeHandler(handler)
        worker_logger.setLevel(logging.NOTSET)
        worker.engine.dispose()
    claimed = queue.claim(session_factory, "worker-under-test", 30)
    assert claimed.job_id == failed
    queue.fail(session_factory, claimed, "broken on purpose", permanent=True, backoff_seconds=0)

    job_lines = [line for line in stream.getvalue().splitlines() if succeeded in line]
    assert job_lines and all(f"job_id={succeeded}" in line for line in job_lines)
    assert any("succeeded" in line for line in job_lines)

    with TestClient(create_app(settings)) as client:
        headers = manufacturer_headers(client.app.state.context.session_factory)
        # the answer depends on tenancy (the job was queued before its WMI had an owner); only its timing counts
        client.get(f"/api/v1/jobs/{waiting}", headers=headers)
        scraped = client.get("/metrics", headers=auditor_headers(client.app.state.context.session_factory))
        assert scraped.status_code == 200
        text = scraped.text
    values = samples(text)
    assert values[("co2ta_jobs", (("status", "succeeded"),))] == 1
    assert values[("co2ta_jobs", (("status", "failed"),))] == 1
    assert values[("co2ta_jobs", (("status", "queued"),))] == 1
    assert values[("co2ta_queue_depth", ())] == 1
    assert values[("co2ta_job_failures_total", (("kind", "failed_job"),))] == 1
    assert values[("co2ta_job_duration_seconds_count", ())] == 2
    assert 0 < values[("co2ta_job_duration_seconds_sum", ())] < 300
    assert values[("co2ta_job_duration_seconds_bucket", (("le", "+Inf"),))] == 2
    assert values[("co2ta_deliveries", (("status", "pending"),))] == 1  # the TA result's EC record
    request_labels = (("method", "GET"), ("route", "/api/v1/jobs/{job_id}"))
    assert values[("co2ta_http_request_duration_seconds_count", request_labels)] == 1
