"""The queue: the ``jobs`` table and every state change of a job, in one place.

queued ──claim──▶ running ──complete──▶ succeeded
  ▲                 │ └──fail (attempts left: back off)──▶ queued
  └──release────────┤ └──fail (permanent or last attempt)──▶ failed (error kept)
                    └──lease expired (worker died)──▶ claimable again (counts as an attempt)

A claim hands out a lease token; every later change is conditioned on that token, so a worker that
lost its lease (it stalled and another worker took over) can no longer change the job or write its
result. PostgreSQL claims with ``SELECT … FOR UPDATE SKIP LOCKED``; SQLite serialises claims because
its transactions start with ``BEGIN IMMEDIATE`` (see ``app.db.session``).
"""

from __future__ import annotations

import logging
import uuid
from dataclasses import dataclass
from datetime import datetime, timedelta

from sqlalchemy import and_, func, or_, select, update
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import Job, utc_now
from app.db.session import claim_first

QUEUED, RUNNING, SUCCEEDED, FAILED = "queued", "running", "succeeded", "failed"
log = logging.getLogger("co2ta.queue")


class LeaseLost(RuntimeError):
    """The job is no longer held under this lease (it expired and was claimed again, or it ended)."""


@dataclass(frozen=True)
class ClaimedJob:
    job_id: str
    submission_id: str
    lease_token: str
    attempt: int
    max_attempts: int


def enqueue(session: Session, submission_id: str, max_attempts: int) -> Job:
    """Adds the job to the caller's transaction: it exists exactly when the submission does."""
    job = Job(submission_id=submission_id, max_attempts=max_attempts, status=QUEUED)
    session.add(job)
    session.flush()
    return job


def claim(session_factory: sessionmaker[Session], worker_id: str, lease_seconds: float) -> ClaimedJob | None:
    """Claims the oldest claimable job for ``worker_id``, or returns None when there is none."""
    with session_factory.begin() as session:
        now = utc_now()
        while True:
            statement = (
                select(Job)
                .where(
                    or_(
                        and_(Job.status == QUEUED, Job.available_at <= now),
                        and_(Job.status == RUNNING, Job.lease_expires_at < now),
                    )
                )
                .order_by(Job.available_at)
            )
            job = claim_first(session, statement)
            if job is None:
                return None
            if job.status == RUNNING and job.attempts >= job.max_attempts:
                job.error = (
                    f"the worker running attempt {job.attempts} of {job.max_attempts} stopped renewing its "
                    f"lease ({job.lease_owner}); no attempts left"
                )
                _finish(job, FAILED, now)
                log.error("job %s: failed: %s", job.id, job.error)
                continue
            job.status = RUNNING
            job.attempts += 1
            job.lease_token = str(uuid.uuid4())
            job.lease_owner = worker_id
            job.lease_expires_at = now + timedelta(seconds=lease_seconds)
            job.heartbeat_at = now
            job.started_at = job.started_at or now
            job.stage, job.progress = "correlating", 0.0  # the worker starts at once: no write to say so
            return ClaimedJob(job.id, job.submission_id, job.lease_token, job.attempts, job.max_attempts)


def heartbeat(session_factory: sessionmaker[Session], claimed: ClaimedJob, lease_seconds: float) -> bool:
    """Renews the lease; False when the lease is lost."""
    now = utc_now()
    values = {"lease_expires_at": now + timedelta(seconds=lease_seconds), "heartbeat_at": now}
    with session_factory.begin() as session:
        return session.execute(_held(claimed).values(**values)).rowcount == 1


def complete(session: Session, claimed: ClaimedJob, model_seconds: float | None = None) -> None:
    """Marks the job succeeded inside the caller's result transaction, with the wall time its model
    computation took; raises LeaseLost if not held."""
    now = utc_now()
    values = {
        "status": SUCCEEDED,
        "finished_at": now,
        "stage": "done",
        "progress": 1.0,
        "error": None,
        "model_seconds": model_seconds,
    }
    if session.execute(_held(claimed).values(**values, **_no_lease())).rowcount != 1:
        raise LeaseLost(f"job {claimed.job_id} is no longer held by lease {claimed.lease_token}")


def fail(
    session_factory: sessionmaker[Session],
    claimed: ClaimedJob,
    error: str,
    *,
    permanent: bool,
    backoff_seconds: float,
) -> str:
    """Records a failed attempt: retried after an exponential backoff, or failed for good. Returns the
    job's new status."""
    now = utc_now()
    if permanent or claimed.attempt >= claimed.max_attempts:
        values = {"status": FAILED, "finished_at": now, "stage": "failed", "error": error}
    else:
        delay = backoff_seconds * 2 ** (claimed.attempt - 1)
        values = {
            "status": QUEUED,
            "available_at": now + timedelta(seconds=delay),
            "stage": "retry_wait",
            "error": f"attempt {claimed.attempt} of {claimed.max_attempts} failed: {error}",
        }
    with session_factory.begin() as session:
        if session.execute(_held(claimed).values(**values, **_no_lease())).rowcount != 1:
            raise LeaseLost(f"job {claimed.job_id} is no longer held by lease {claimed.lease_token}")
    return values["status"]


def release(session_factory: sessionmaker[Session], claimed: ClaimedJob) -> None:
    """Gives the job back untouched (the worker is shutting down); the attempt does not count."""
    values = {"status": QUEUED, "available_at": utc_now(), "stage": "queued", "progress": 0.0}
    with session_factory.begin() as session:
        session.execute(_held(claimed).values(**values, **_no_lease(), attempts=Job.attempts - 1))


def counts_by_status(session: Session) -> dict[str, int]:
    rows = session.execute(select(Job.status, func.count()).group_by(Job.status)).all()
    return {QUEUED: 0, RUNNING: 0, SUCCEEDED: 0, FAILED: 0} | {status: count for status, count in rows}


def _held(claimed: ClaimedJob):
    return update(Job).where(
        Job.id == claimed.job_id, Job.lease_token == claimed.lease_token, Job.status == RUNNING
    )


def _no_lease() -> dict:
    """Ends the lease; ``lease_owner`` stays, naming the worker that last held the job."""
    return {"lease_token": None, "lease_expires_at": None}


def _finish(job: Job, status: str, now: datetime) -> None:
    job.status = status
    job.finished_at = now
    job.stage = status
    job.lease_token = job.lease_expires_at = None
