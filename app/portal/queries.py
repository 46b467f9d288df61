"""What the portal lists that the API answers one id at a time: the caller's recent jobs, within its
tenancy scope (``app.security.scope``, the one tenancy rule)."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import Job, Result, Submission
from app.security import Principal, scope

RECENT_JOBS = 50
ACTIVE_STATES = ("queued", "running")


def recent_jobs(
    session_factory: sessionmaker[Session],
    principal: Principal,
    limit: int = RECENT_JOBS,
    job_id: str | None = None,
) -> list[dict]:
    """The newest jobs the caller may see (only ``job_id`` when given), newest first, with their verdict
    once there is a result."""
    query = (
        select(Job, Submission.filename, Submission.family_id, Submission.mode, Result.verdict)
        .join(Submission, Submission.id == Job.submission_id)
        .outerjoin(Result, Result.id == Job.id)
        .where(scope(principal))
        .order_by(Job.created_at.desc(), Job.id)
        .limit(limit)
    )
    if job_id is not None:
        query = query.where(Job.id == job_id)
    with session_factory() as session:
        return [
            {
                "job_id": job.id,
                "status": job.status,
                "stage": job.stage,
                "progress_pct": round(100 * (job.progress or 0.0)),
                "attempts": job.attempts,
                "error": job.error,
                "created_at": job.created_at.isoformat(timespec="seconds"),
                "filename": filename,
                "family_id": family_id,
                "mode": mode,
                "verdict": verdict["overall"] if verdict else None,
                "active": job.status in ACTIVE_STATES,
            }
            for job, filename, family_id, mode, verdict in session.execute(query).all()
        ]
