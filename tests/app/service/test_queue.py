"""Queue semantics on SQLite and PostgreSQL: one transaction with the submission, leases, retries."""

from __future__ import annotations

import json
import re
import threading
import time
from collections import Counter

import pytest
from psycopg.sql import Literal
from sqlalchemy import func, select, text, update

from app.db.models import Job, Submission, utc_now
from app.jobs import queue


def an_empty_submission(mode: str) -> Submission:
    return Submission(
        mode=mode,
        source_format="json",
        raw_input=b"{}",
        canonical_sha256="0" * 64,
        canonical_json=b"{}",
        input_sha256="0" * 64,
        warnings=[],
    )


def add_submission_with_job(session_factory, max_attempts=3) -> str:
    with session_factory.begin() as session:
        submission = an_empty_submission("declaration")
        session.add(submission)
        session.flush()
        return queue.enqueue(session, submission.id, max_attempts)


def job_row(session_factory, job_id) -> Job:
    with session_factory() as session:
        return session.get(Job, job_id)


def test_job_exists_exactly_when_its_submission_does(session_factory):
    with pytest.raises(RuntimeError), session_factory.begin() as session:
        submission = an_empty_submission("ta")
        session.add(submission)
        session.flush()
        queue.enqueue(session, submission.id, 3)
        raise RuntimeError("the request failed after the job was added")
    with session_factory() as session:
        assert session.scalar(select(func.count()).select_from(Job)) == 0
        assert session.scalar(select(func.count()).select_from(Submission)) == 0
    job_id = add_submission_with_job(session_factory)
    assert job_row(session_factory, job_id).status == "queued"


def test_a_held_lease_keeps_the_job_from_other_workers_until_it_expires(session_factory):
    job_id = add_submission_with_job(session_factory)
    first = queue.claim(session_factory, "worker-a", lease_seconds=0.5)
    assert first.job_id == job_id and first.attempt == 1
    assert queue.claim(session_factory, "worker-b", lease_seconds=0.5) is None
    time.sleep(0.6)
    second = queue.claim(session_factory, "worker-b", lease_seconds=30)
    assert second.job_id == job_id and second.attempt == 2 and second.lease_token != first.lease_token
    with pytest.raises(queue.LeaseLost), session_factory.begin() as session:
        queue.complete(session, first)
    assert not queue.heartbeat(session_factory, first, 30)
    with session_factory.begin() as session:
        queue.complete(session, second)
    job = job_row(session_factory, job_id)
    assert (job.status, job.attempts, job.lease_token) == ("succeeded", 2, None)


def test_heartbeat_renews_the_lease(session_factory):
    add_submission_with_job(session_factory)
    claimed = queue.claim(session_factory, "worker-a", lease_seconds=0.4)
    for _ in range(4):
        time.sleep(0.2)
        assert queue.heartbeat(session_factory, claimed, 0.4)
    assert queue.claim(session_factory, "worker-b", lease_seconds=0.4) is None
    assert job_row(session_factory, claimed.job_id).stage == "correlating"  # from the claim on


def test_failed_attempts_back_off_and_the_last_failure_is_kept(session_factory):
    job_id = add_submission_with_job(session_factory, max_attempts=2)
    claimed = queue.claim(session_factory, "worker-a", 30)
    assert queue.fail(session_factory, claimed, "boom 1", permanent=False, backoff_seconds=0.3) == "queued"
    assert queue.claim(session_factory, "worker-a", 30) is None  # still backing off
    time.sleep(0.35)
    claimed = queue.claim(session_factory, "worker-a", 30)
    assert claimed.attempt == 2
    assert queue.fail(session_factory, claimed, "boom 2", permanent=False, backoff_seconds=0.3) == "failed"
    job = job_row(session_factory, job_id)
    assert (job.status, job.error, job.attempts) == ("failed", "boom 2", 2)
    assert queue.claim(session_factory, "worker-a", 30) is None


def test_a_permanent_failure_is_not_retried(session_factory):
    job_id = add_submission_with_job(session_factory, max_attempts=3)
    claimed = queue.claim(session_factory, "worker-a", 30)
    assert (
        queue.fail(session_factory, claimed, "time limit exceeded", permanent=True, backoff_seconds=0)
        == "failed"
    )
    assert job_row(session_factory, job_id).error == "time limit exceeded"


def test_an_expired_lease_on_the_last_attempt_fails_the_job(session_factory):
    job_id = add_submission_with_job(session_factory, max_attempts=1)
    queue.claim(session_factory, "worker-a", lease_seconds=0.2)
    time.sleep(0.3)
    assert queue.claim(session_factory, "worker-b", 30) is None
    job = job_row(session_factory, job_id)
    assert job.status == "failed" and "worker-a" in job.error


def test_release_gives_the_job_back_without_using_an_attempt(session_factory):
    job_id = add_submission_with_job(session_factory)
    queue.release(session_factory, queue.claim(session_factory, "worker-a", 30))
    again = queue.claim(session_factory, "worker-b", 30)
    assert again.job_id == job_id and again.attempt == 1


def test_concurrent_claimers_never_share_a_job(session_factory):
    job_ids = {add_submission_with_job(session_factory) for _ in range(40)}
    claims: list[str] = []
    lock = threading.Lock()

    def drain(name: str) -> None:
        while (claimed := queue.claim(session_factory, name, 30)) is not None:
            with lock:
                claims.append(claimed.job_id)

    threads = [threading.Thread(target=drain, args=(f"worker-{index}",)) for index in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert Counter(claims) == Counter(job_ids)


def test_a_claim_on_postgresql_walks_the_index_of_open_jobs(session_factory, database_url):
    """With 1 000 jobs run and 1 000 waiting, the plan PostgreSQL makes for a prepared claim for any
    parameters (the one it may keep once psycopg has prepared the statement, after 5 runs) walks
    ``ix_jobs_open`` to the oldest claimable job; and the claim takes that job."""
    if not database_url.startswith("postgresql"):
        pytest.skip("a PostgreSQL plan (SQLite has no index of open jobs)")
    with session_factory.begin() as session:
        submissions = [an_empty_submission("declaration") for _ in range(2000)]
        session.add_all(submissions)
        session.flush()
        job_ids = [queue.enqueue(session, submission.id, 3) for submission in submissions]
    with session_factory.begin() as session:
        session.execute(update(Job).where(Job.id.in_(job_ids[:1000])).values(status=queue.SUCCEEDED))
    with session_factory() as session:
        session.execute(text("ANALYZE jobs"))
        session.commit()
        claim = queue._CLAIMABLE.limit(1).with_for_update(skip_locked=True)
        compiled = claim.compile(dialect=session.bind.dialect)
        parameters = {**compiled.params, "now": utc_now()}
        names = list(dict.fromkeys(re.findall(r"%\((\w+)\)s", str(compiled))))
        positional = re.sub(r"%\((\w+)\)s", lambda name: f"${names.index(name[1]) + 1}", str(compiled))
        connection = session.connection()
        connection.exec_driver_sql("SET plan_cache_mode = force_generic_plan")
        connection.exec_driver_sql(f"PREPARE claim AS {positional}")
        driver = connection.connection.driver_connection
        values = ", ".join(Literal(parameters[name]).as_string(driver) for name in names)
        plan = connection.exec_driver_sql(f"EXPLAIN (FORMAT JSON) EXECUTE claim({values})").scalar()
    assert "ix_jobs_open" in json.dumps(plan)
    assert queue.claim(session_factory, "worker-a", 30).job_id == job_ids[1000]
