"""What routes take from the application: its settings, session factory and signing key, and how they submit an input."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Annotated

from anyio import CapacityLimiter, to_thread
from fastapi import Depends, Request
from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.services.submissions import AcceptedSubmission
from app.ta.signing import ServiceKey


@dataclass(frozen=True)
class ServiceContext:
    settings: Settings
    engine: Engine
    session_factory: sessionmaker[Session]
    key: ServiceKey
    # Submissions handled at once. Their work is CPU-bound: running many more at once only shares the
    # cores among them (everyone slow); the limit makes them queue in order instead (a shorter tail).
    submission_slots: CapacityLimiter
    # app.services.submissions.submit with the arguments after the session factory and the settings:
    # run in the API's submission processes (a SubmissionPool's), or in the API process itself
    submit: Callable[..., AcceptedSubmission]


async def service_context(request: Request) -> ServiceContext:
    # async: FastAPI runs a plain function dependency in a worker thread, a hop for a lookup
    return request.app.state.context


Context = Annotated[ServiceContext, Depends(service_context)]


async def submit_input(request: Request, context: ServiceContext, data: bytes, **arguments) -> AcceptedSubmission:
    """``context.submit(data, **arguments)`` off the event loop, within ``context.submission_slots``; an
    accepted submission's stage times go to the API's metrics. What the API and the portal call."""
    accepted = await to_thread.run_sync(partial(context.submit, data, **arguments), limiter=context.submission_slots)
    request.app.state.metrics.observe_submission(accepted)
    return accepted
