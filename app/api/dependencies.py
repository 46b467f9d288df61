"""What routes take from the application: its settings, session factory and signing key."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from anyio import CapacityLimiter
from fastapi import Depends, Request
from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.ta.signing import ServiceKey


@dataclass(frozen=True)
class ServiceContext:
    settings: Settings
    engine: Engine
    session_factory: sessionmaker[Session]
    key: ServiceKey
    # Validation is CPU-bound: running more submissions at once than there are cores only shares the
    # cores among them (everyone slow); a limit makes them queue in order instead (a shorter tail).
    submission_slots: CapacityLimiter


def service_context(request: Request) -> ServiceContext:
    return request.app.state.context


Context = Annotated[ServiceContext, Depends(service_context)]
