"""The FastAPI application factory."""

from __future__ import annotations

import os

from anyio import CapacityLimiter
from fastapi import FastAPI

from app.api import health, jobs, keys, notifications, results, submissions
from app.api.dependencies import ServiceContext
from app.api.errors import install_error_handlers
from app.api.limits import BodySizeLimit
from app.api.metrics import install_metrics
from app.config import Settings
from app.db.session import ensure_migrated, make_engine, make_session_factory
from app.ta.signing import load_or_create_key


def create_app(settings: Settings | None = None) -> FastAPI:
    """Builds the app; raises ``DatabaseNotMigrated`` (the service refuses to start) on an un-migrated
    database."""
    settings = settings or Settings()
    engine = make_engine(settings.resolved_database_url, settings.sqlite_busy_timeout_seconds)
    ensure_migrated(engine)
    app = FastAPI(
        title="co2ta",
        summary="WLTP to NEDC CO2 correlation type-approval service",
        version="1",
        docs_url="/docs",
        openapi_url="/openapi.json",
    )
    app.state.context = ServiceContext(
        settings=settings,
        engine=engine,
        session_factory=make_session_factory(engine),
        key=load_or_create_key(settings.resolved_signing_key_path),
        submission_slots=CapacityLimiter(os.cpu_count() or 1),
    )
    install_error_handlers(app)
    app.add_middleware(BodySizeLimit, max_body_bytes=settings.max_body_bytes)
    for module in (submissions, jobs, results, notifications, keys, health):
        app.include_router(module.router)
    install_metrics(app, app.state.context.session_factory)
    return app
