"""What routes take from the application: its settings, session factory and signing key."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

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


def service_context(request: Request) -> ServiceContext:
    return request.app.state.context


Context = Annotated[ServiceContext, Depends(service_context)]
