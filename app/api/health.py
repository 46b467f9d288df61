"""/healthz (the process answers) and /readyz (the database answers and is migrated)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from app.api.dependencies import Context
from app.db.session import ensure_migrated
from app.jobs.queue import counts_by_status

router = APIRouter(tags=["health"])


@router.get("/healthz")
def healthz() -> dict:
    return {"status": "ok"}


@router.get("/readyz")
def readyz(context: Context) -> JSONResponse:
    ensure_migrated(context.engine)
    with context.session_factory() as session:
        jobs = counts_by_status(session)
    return JSONResponse({"status": "ready", "jobs": jobs})
