"""The load script in its short form: concurrent closed-loop clients for 10 s against a started service
(API and worker processes, loopback); no request fails and no accepted job is lost. The full run (50
clients, 2 minutes) is ``python -m app.benchmarks.load``; its figures are in docs/benchmarks.md."""

from __future__ import annotations

import os

import pytest

from app.benchmarks.load import run_load

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]


def test_a_short_load_run_fails_no_request_and_loses_no_job(monkeypatch):
    monkeypatch.delenv("CO2TA_VALIDATION_PROCESSES", raising=False)  # the service's own submission processes
    report = run_load(
        clients=int(os.environ.get("CO2TA_LOAD_CLIENTS", "10")),
        duration_seconds=float(os.environ.get("CO2TA_LOAD_SECONDS", "10")),
    )
    print("\n".join(report.lines()))
    assert report.failed_requests == 0, report.first_errors
    assert report.lost == 0
    assert report.submissions >= report.clients and report.jobs_succeeded_in_window > 0
    assert report.worker_peak_rss_mib and report.worker_peak_rss_mib > 50
    assert report.api_peak_rss_mib and report.api_peak_rss_total_mib > report.api_peak_rss_mib + 50
    # forked from one fork server, the processes share its libraries' pages: counted once, they add up to less
    assert 50 < report.worker_peak_pss_total_mib < report.worker_peak_rss_total_mib
    assert report.api_peak_rss_mib < report.api_peak_pss_total_mib < report.api_peak_rss_total_mib
