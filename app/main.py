"""The FastAPI application factory."""

from __future__ import annotations

from contextlib import asynccontextmanager
from functools import partial

from anyio import CapacityLimiter, to_thread
from fastapi import Depends, FastAPI

from app.api import admin, audit, cases, health, jobs, keys, notifications, results, submissions
from app.api.auth import authenticated, install_access_control
from app.api.dependencies import ServiceContext
from app.api.errors import install_error_handlers
from app.api.limits import BodySizeLimit
from app.api.metrics import install_metrics
from app.config import Settings
from app.db.session import background_wal_checkpoints, ensure_migrated, make_engine, make_session_factory
from app.portal.api_docs import install_api_docs
from app.portal.routes import install_portal
from app.services.submission_pool import SubmissionPool
from app.services.submissions import submit
from app.ta.signing import load_or_create_key


def create_app(settings: Settings | None = None) -> FastAPI:
    """Builds the app; raises ``DatabaseNotMigrated`` (the service refuses to start) on an un-migrated
    database."""
    settings = settings or Settings()
    engine = make_engine(
        settings.resolved_database_url, settings.sqlite_busy_timeout_seconds, background_checkpoints=True
    )
    ensure_migrated(engine)

    session_factory = make_session_factory(engine)
    submission_pool = (
        SubmissionPool(
            settings,
            session_factory,
            settings.validation_processes,
            validating_at_once=settings.validating_at_once,
        )
        if settings.validation_processes
        else None
    )

    @asynccontextmanager
    async def lifespan(_app: FastAPI):
        try:
            if submission_pool is not None:
                await to_thread.run_sync(submission_pool.start)
            with background_wal_checkpoints(engine):
                yield
        finally:
            if submission_pool is not None:
                submission_pool.close()

    app = FastAPI(
        lifespan=lifespan,
        title="co2ta",
        summary="WLTP to NEDC CO2 correlation type-approval service",
        version="1",
        # served by install_api_docs, for callers with a key or a portal session
        openapi_url=None,
        docs_url=None,
        redoc_url=None,
    )
    app.state.context = ServiceContext(
        settings=settings,
        engine=engine,
        session_factory=session_factory,
        key=load_or_create_key(settings.resolved_signing_key_path),
        # one submission at a time per process; in the API process itself, one validated while another
        # is written to the database
        submission_slots=CapacityLimiter(submission_pool.processes if submission_pool else 2),
        submit=submission_pool.submit if submission_pool else partial(submit, session_factory, settings),
    )
    install_error_handlers(app)
    install_access_control(app)
    app.add_middleware(BodySizeLimit, max_body_bytes=settings.max_body_bytes)
    for module in (submissions, jobs, results, notifications, cases, audit, admin):  # every route needs a key
        app.include_router(module.router, dependencies=[Depends(authenticated)])
    for module in (keys, health):  # public: the service's public key, health and readiness
        app.include_router(module.router)
    install_metrics(app, app.state.context.session_factory)  # admin and auditor keys
    install_portal(app, settings, app.state.context.key)
    install_api_docs(app)  # any key, or a portal session
    _document_case_schema(app)
    return app


def _document_case_schema(app: FastAPI) -> None:
    """Adds the JSON input format's schema to the OpenAPI components the submissions body refers to."""
    generate = app.openapi

    def openapi_with_case_schema() -> dict:
        if app.openapi_schema is None:
            schema = generate()
            schema.setdefault("components", {}).setdefault("schemas", {}).update(
                submissions.case_schema_components()
            )
        return app.openapi_schema

    app.openapi = openapi_with_case_schema
