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
from datetime import timedelta

from sqlalchemy import and_, bindparam, func, insert, or_, select, text, update
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import OPEN_JOBS, Job, new_id, utc_now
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


def enqueue(session: Session, submission_id: str, max_attempts: int) -> str:
    """Adds the job of a submission to the caller's transaction (it exists exactly when the submission
    does) and returns its id."""
    job_id = new_id()  # given, not the column's default, so that it is known without reading it back
    session.execute(_ENQUEUE, {"id": job_id, "submission_id": submission_id, "max_attempts": max_attempts})
    return job_id


_ENQUEUE = insert(Job.__table__).values(status=QUEUED)


# A claim is a short write transaction that every job takes: its statements are built once (building
# and hashing them again took longer than running them) and read or write only the columns it needs.
_CLAIMABLE = (
    select(Job.id, Job.submission_id, Job.status, Job.attempts, Job.max_attempts, Job.lease_owner)
    .where(
        text(OPEN_JOBS),  # implies ix_jobs_open's condition: the claim walks that index in order
        or_(
            and_(Job.status == QUEUED, Job.available_at <= bindparam("now")),
            and_(Job.status == RUNNING, Job.lease_expires_at < bindparam("now")),
        )
    )
    .order_by(Job.available_at)
)
_TAKE = (
    update(Job)
    .where(Job.id == bindparam("job_id"))
    .values(
        status=RUNNING,
        attempts=Job.attempts + 1,
        lease_token=bindparam("token"),
        lease_owner=bindparam("owner"),
        lease_expires_at=bindparam("expires_at", type_=Job.lease_expires_at.type),
        heartbeat_at=bindparam("now", type_=Job.heartbeat_at.type),
        started_at=func.coalesce(Job.started_at, bindparam("now", type_=Job.started_at.type)),
        stage="correlating",  # the worker starts at once: no write to say so
        progress=0.0,
    )
    .execution_options(synchronize_session=False)
)

# ends a lease; ``lease_owner`` stays, naming the worker that last held the job
_NO_LEASE = {"lease_token": None, "lease_expires_at": None}

# no session holds a job's row as an object to bring up to date: the ORM need not look for one
_HELD = (
    update(Job)
    .where(Job.id == bindparam("job_id"), Job.lease_token == bindparam("held_token"), Job.status == RUNNING)
    .execution_options(synchronize_session=False)
)
_COMPLETE = _HELD.values(
    status=SUCCEEDED,
    finished_at=bindparam("now", type_=Job.finished_at.type),
    stage="done",
    progress=1.0,
    error=None,
    model_seconds=bindparam("model_seconds", type_=Job.model_seconds.type),
    **_NO_LEASE,
)


def claim(session_factory: sessionmaker[Session], worker_id: str, lease_seconds: float) -> ClaimedJob | None:
    """Claims the oldest claimable job for ``worker_id``, or returns None when there is none."""
    with session_factory.begin() as session:
        return claim_in(session, worker_id, lease_seconds)


def claim_in(session: Session, worker_id: str, lease_seconds: float) -> ClaimedJob | None:
    """``claim`` in the caller's write transaction: a worker claims its next job in the transaction that
    writes its last result (one transaction, one sync to disk, fewer per job)."""
    now = utc_now()
    while True:
        job = claim_first(session, _CLAIMABLE, {"now": now})
        if job is None:
            return None
        if job.status == RUNNING and job.attempts >= job.max_attempts:
            error = (
                f"the worker running attempt {job.attempts} of {job.max_attempts} stopped renewing its "
                f"lease ({job.lease_owner}); no attempts left"
            )
            session.execute(
                update(Job)
                .where(Job.id == job.id)
                .values(status=FAILED, finished_at=now, stage=FAILED, error=error, **_NO_LEASE)
                .execution_options(synchronize_session=False)
            )
            log.error("job %s: failed: %s", job.id, error)
            continue
        token = str(uuid.uuid4())
        expires_at = now + timedelta(seconds=lease_seconds)
        session.execute(
            _TAKE, {"job_id": job.id, "token": token, "owner": worker_id, "expires_at": expires_at, "now": now}
        )
        return ClaimedJob(job.id, job.submission_id, token, job.attempts + 1, job.max_attempts)


def heartbeat(session_factory: sessionmaker[Session], claimed: ClaimedJob, lease_seconds: float) -> bool:
    """Renews the lease; False when the lease is lost."""
    now = utc_now()
    values = {"lease_expires_at": now + timedelta(seconds=lease_seconds), "heartbeat_at": now}
    with session_factory.begin() as session:
        return session.execute(_HELD.values(**values), _held(claimed)).rowcount == 1


def complete(session: Session, claimed: ClaimedJob, model_seconds: float | None = None) -> None:
    """Marks the job succeeded inside the caller's result transaction, with the wall time its model
    computation took; raises LeaseLost if not held."""
    parameters = {**_held(claimed), "now": utc_now(), "model_seconds": model_seconds}
    if session.execute(_COMPLETE, parameters).rowcount != 1:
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
        if session.execute(_HELD.values(**values, **_NO_LEASE), _held(claimed)).rowcount != 1:
            raise LeaseLost(f"job {claimed.job_id} is no longer held by lease {claimed.lease_token}")
    return values["status"]


def release(session_factory: sessionmaker[Session], claimed: ClaimedJob) -> None:
    """Gives the job back untouched (the worker is shutting down); the attempt does not count."""
    values = {"status": QUEUED, "available_at": utc_now(), "stage": "queued", "progress": 0.0}
    with session_factory.begin() as session:
        session.execute(_HELD.values(**values, **_NO_LEASE, attempts=Job.attempts - 1), _held(claimed))


def counts_by_status(session: Session) -> dict[str, int]:
    rows = session.execute(select(Job.status, func.count()).group_by(Job.status)).all()
    return {QUEUED: 0, RUNNING: 0, SUCCEEDED: 0, FAILED: 0} | {status: count for status, count in rows}


def _held(claimed: ClaimedJob) -> dict:
    """The parameters of ``_HELD``: the job as long as ``claimed``'s lease holds it."""
    return {"job_id": claimed.job_id, "held_token": claimed.lease_token}

