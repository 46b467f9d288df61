"""GET /api/v1/jobs/{id}: queued / running / succeeded / failed, progress, times, attempts, error."""

from __future__ import annotations

from fastapi import APIRouter

from app.api.auth import DataReader
from app.api.dependencies import Context
from app.services.results import job_view

router = APIRouter(prefix="/api/v1", tags=["jobs"])


@router.get("/jobs/{job_id}")
def get_job(job_id: str, context: Context, principal: DataReader) -> dict:
    return job_view(context.session_factory, job_id, principal)
