"""Submissions validated and stored in the API's submission processes: the same outcome as in process,
refusals included, through HTTP too; a process that dies or overruns is replaced, and an input is
stored once or not at all, whatever happens to its process."""

from __future__ import annotations

import os
import signal
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from importlib.resources import files

import pytest
from access_helpers import bearer, organisation_key
from fastapi.testclient import TestClient
from helpers.metrics import samples
from pydantic import ValidationError
from sqlalchemy import func, select, text

from app.api.submissions import server_timing
from app.benchmarks.service import server_timing_seconds
from app.config import Settings
from app.db.models import Job, Submission
from app.inputs.errors import InputErrors
from app.main import create_app
from app.media import XLSX_MEDIA_TYPE
from app.security import SERVICE, Forbidden, RateLimited, authenticate
from app.services.submission_pool import SubmissionFailed, SubmissionPool
from app.services.submissions import AcceptedSubmission, prepare_input, stored_submission, submit

DEMO_INPUT = "co2mpas_conventional_ta.xlsx"


@pytest.fixture
def pool(settings, session_factory):
    submissions = SubmissionPool(settings, session_factory, 1)
    submissions.start()
    yield submissions
    submissions.close()


@pytest.fixture(scope="module")
def demo_workbook() -> bytes:
    return files("app.data").joinpath(DEMO_INPUT).read_bytes()


def _stored(session_factory) -> tuple[int, int]:
    with session_factory() as session:
        return (
            session.scalar(select(func.count()).select_from(Submission)),
            session.scalar(select(func.count()).select_from(Job)),
        )


def test_a_submission_process_stores_what_submit_stores_in_process(pool, session_factory, settings, demo_workbook):
    arguments = {"mode": "ta", "filename": DEMO_INPUT, "content_type": XLSX_MEDIA_TYPE, "principal": SERVICE}
    accepted = pool.submit(demo_workbook, **arguments)
    in_process = submit(session_factory, settings, demo_workbook, **arguments)
    assert accepted.submission_id != in_process.submission_id and accepted.job_id != in_process.job_id
    assert (accepted.family_id, accepted.input_sha256, accepted.source_format, accepted.warnings) == (
        in_process.family_id, in_process.input_sha256, in_process.source_format, in_process.warnings,
    )  # fmt: skip
    assert stored_submission(session_factory, accepted.submission_id) == accepted
    prepared = prepare_input(demo_workbook, mode="ta", filename=DEMO_INPUT, content_type=XLSX_MEDIA_TYPE)
    with session_factory() as session:
        stored = session.get(Submission, accepted.submission_id)
        assert stored.raw_input == demo_workbook and stored.canonical_json == prepared.canonical_json
    assert _stored(session_factory) == (2, 2)


def test_refusals_come_back_as_submit_raises_them_and_nothing_is_stored(pool, session_factory, settings):
    body = b'{"vehicle_family_id": 7, "wltp_h": {}}'
    with pytest.raises(InputErrors) as in_process:
        submit(session_factory, settings, body, mode="ta", principal=SERVICE)
    with pytest.raises(InputErrors) as in_pool:
        pool.submit(body, mode="ta", principal=SERVICE)
    assert in_pool.value.as_list() == in_process.value.as_list() and len(in_pool.value.errors) > 1

    key = organisation_key(session_factory, "Other Motors", "manufacturer", "manufacturer", wmis=["ZZZ"])
    with session_factory() as session:
        other_manufacturer = authenticate(session, key)
    demo = files("app.data").joinpath(DEMO_INPUT).read_bytes()  # family IP-…-AAA-…: not theirs
    with pytest.raises(Forbidden, match="AAA"):
        pool.submit(demo, mode="ta", principal=other_manufacturer, filename=DEMO_INPUT)
    assert _stored(session_factory) == (0, 0)


def test_a_caller_out_of_tokens_is_refused_with_the_time_to_wait(settings, session_factory, demo_workbook):
    settings = settings.model_copy(update={"submission_burst": 1, "submission_rate_per_minute": 1.0})
    key = organisation_key(session_factory, "Demo Motors", "manufacturer", "manufacturer", wmis=["AAA"])
    with session_factory() as session:
        manufacturer = authenticate(session, key)
    pool = SubmissionPool(settings, session_factory, 1)
    pool.start()
    try:
        assert pool.submit(demo_workbook, mode="ta", principal=manufacturer, filename=DEMO_INPUT).job_id
        with pytest.raises(RateLimited) as limited:
            pool.submit(demo_workbook, mode="ta", principal=manufacturer, filename=DEMO_INPUT)
        assert 50 < limited.value.retry_after_seconds <= 60
    finally:
        pool.close()
    assert _stored(session_factory) == (1, 1)


def test_a_bug_is_reported_with_its_traceback_and_the_process_serves_on(pool, demo_workbook):
    with pytest.raises(SubmissionFailed, match="AttributeError"):
        pool.submit(b"PK", mode="ta", principal=SERVICE, filename=123)  # not a name: what a bug in the API could pass
    assert pool.submit(demo_workbook, mode="declaration", principal=SERVICE).source_format == "xlsx"


def test_an_input_past_the_time_limit_is_refused_its_process_replaced_and_nothing_stored(
    settings, session_factory, demo_workbook
):
    pool = SubmissionPool(settings.model_copy(update={"validation_time_limit_seconds": 0.01}), session_factory, 1)
    pool.start()  # the workbook takes ~0.25 s
    try:
        (slow_pid,) = pool.pids
        with pytest.raises(InputErrors) as refused:
            pool.submit(demo_workbook, mode="ta", principal=SERVICE, filename=DEMO_INPUT)
        (error,) = refused.value.as_list()
        assert error["rule"] == "validation_time_limit" and error["value"] == len(demo_workbook)
        assert pool.pids and pool.pids != [slow_pid]
        assert _stored(session_factory) == (0, 0)
        pool.time_limit_seconds = 60
        assert pool.submit(demo_workbook, mode="ta", principal=SERVICE, filename=DEMO_INPUT).family_id
    finally:
        pool.close()


def test_a_killed_process_is_replaced_and_the_input_stored_once(pool, session_factory, demo_workbook):
    for pid in pool.pids:
        os.kill(pid, signal.SIGKILL)
    accepted = pool.submit(demo_workbook, mode="declaration", principal=SERVICE, filename=DEMO_INPUT)
    assert accepted.input_sha256 == prepare_input(demo_workbook, mode="declaration").input_sha256
    # the lost attempt gave its validation slot back: the pool's one slot serves the next input
    assert pool.submit(demo_workbook, mode="declaration", principal=SERVICE, filename=DEMO_INPUT).job_id
    assert _stored(session_factory) == (2, 2)


@contextmanager
def submissions_locked_by_another_connection(session_factory):
    """While in the block no submission can be written: this connection holds the write lock (SQLite)
    or an exclusive lock on the submissions table (PostgreSQL; reads go on)."""
    with session_factory.begin() as session:  # on SQLite a write transaction: it holds the lock
        if session.bind.dialect.name == "postgresql":
            session.execute(text("LOCK TABLE submissions IN EXCLUSIVE MODE"))
        yield


def test_an_input_is_judged_while_validated_ones_wait_for_the_database(settings, session_factory, demo_workbook):
    pool = SubmissionPool(settings, session_factory, 3, validating_at_once=1)
    pool.start()
    try:
        with ThreadPoolExecutor(3) as threads, submissions_locked_by_another_connection(session_factory):
            waiting = [
                threads.submit(pool.submit, demo_workbook, mode="ta", principal=SERVICE, filename=DEMO_INPUT)
                for _ in range(2)
            ]
            # The one validation slot is handed on by each input once judged: an invalid input is
            # answered while both valid ones wait for the lock (without that it would wait behind them).
            invalid = threads.submit(pool.submit, b'{"vehicle_family_id": 7}', mode="ta", principal=SERVICE)
            with pytest.raises(InputErrors):
                invalid.result(timeout=60)
            assert not any(submission.done() for submission in waiting)
        assert len({submission.result(timeout=60).submission_id for submission in waiting}) == 2
    finally:
        pool.close()
    assert _stored(session_factory) == (2, 2)


def test_a_process_lost_after_it_stored_the_input_answers_with_that_submission(
    pool, session_factory, settings, demo_workbook
):
    # what the pool asks when a process dies or overruns with an input: did it store it before?
    stored = submit(session_factory, settings, demo_workbook, mode="ta", principal=SERVICE, filename=DEMO_INPUT)
    assert pool._stored_or(stored.submission_id, None) == stored
    assert pool._stored_or("never-sent", "not stored") == "not stored"


def test_the_api_sizes_its_pool_from_the_settings(settings):
    app = create_app(settings.model_copy(update={"validation_processes": 3, "validating_at_once": 2}))
    pool = app.state.context.submit.__self__  # made, not started: the app's lifespan starts it
    assert (pool.processes, pool.validating_at_once) == (3, 2)
    with pytest.raises(ValidationError, match="validating_at_once"):
        Settings(validating_at_once=0)


def test_the_api_submits_in_its_processes(settings, session_factory, demo_workbook):
    key = organisation_key(session_factory, "Demo Motors", "manufacturer", "manufacturer", wmis=["AAA"])
    app = create_app(settings.model_copy(update={"validation_processes": 1}))
    assert app.state.context.submit.__self__.processes == 1
    with TestClient(app, headers=bearer(key)) as client:
        (process_pid,) = app.state.context.submit.__self__.pids
        assert process_pid != os.getpid()
        accepted = client.post(
            "/api/v1/submissions?mode=ta", files={"file": (DEMO_INPUT, demo_workbook, XLSX_MEDIA_TYPE)}
        )
        assert accepted.status_code == 202, accepted.text
        assert accepted.json()["source_format"] == "xlsx" and accepted.json()["warnings"]
        # where its time went, as the submission process timed it, and the whole request in the API
        stages = server_timing_seconds(accepted.headers["server-timing"])
        assert list(stages) == ["validation", "persistence", "total"]
        assert all(seconds > 0 for seconds in stages.values())
        assert stages["validation"] + stages["persistence"] < stages["total"] < 60
        refused = client.post(
            "/api/v1/submissions?mode=ta",
            content=b'{"vehicle_family_id": 7}',
            headers={"content-type": "application/json"},
        )
        assert refused.status_code == 422 and refused.json()["errors"]
        assert "server-timing" not in refused.headers
        assert client.get("/readyz").json()["jobs"]["queued"] == 1
        scraped = client.get("/metrics", headers=bearer(organisation_key(session_factory, "EC", "commission", "auditor")))
    metrics = samples(scraped.text)
    for stage in ("validation", "persistence"):  # the accepted submission's, not the refused one's
        assert metrics[("co2ta_submission_stage_seconds_count", (("stage", stage),))] == 1
        assert metrics[("co2ta_submission_stage_seconds_sum", (("stage", stage),))] == pytest.approx(
            stages[stage], abs=1e-5
        )


def test_the_timing_header_of_a_submission_recovered_after_its_process_was_lost_has_only_the_total():
    recovered = AcceptedSubmission("submission", "job", "ta", None, "0" * 64, "json", [])
    assert server_timing(recovered, 0.0123) == "total;dur=12.30"
    timed = AcceptedSubmission(
        "submission", "job", "ta", None, "0" * 64, "json", [], validation_seconds=0.004, persistence_seconds=0.002
    )
    assert server_timing(timed, 0.0075) == "validation;dur=4.00, persistence;dur=2.00, total;dur=7.50"
    # the timings are not part of what was accepted: the recovered submission equals the answered one
    assert AcceptedSubmission("s", "j", "ta", None, "", "json", [], 1.0, 2.0) == AcceptedSubmission(
        "s", "j", "ta", None, "", "json", []
    )
