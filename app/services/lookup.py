"""Fetching a row by id for a caller: the single place where a missing or another tenant's object becomes
NotFound (404, never 403, so that a caller cannot learn that someone else's id exists)."""

from __future__ import annotations

import uuid
from typing import TypeVar

from sqlalchemy import Select, select
from sqlalchemy.orm import Session

from app.db.models import Job, NotificationRecord, Result, Submission
from app.security import Principal, scope

Row = TypeVar("Row")


class NotFound(LookupError):
    def __init__(self, kind: str, object_id: str):
        self.kind, self.object_id = kind, object_id
        super().__init__(f"no {kind} with id {object_id!r}")


def _owned(query: Select, model: type) -> Select:
    """``query`` joined to the submission that owns its rows (every tenant-owned table is listed here)."""
    if model is Submission:
        return query
    if model in (Job, Result):
        return query.join(Submission, Submission.id == model.submission_id)
    if model is NotificationRecord:
        return query.join(Result, Result.id == NotificationRecord.result_id).join(
            Submission, Submission.id == Result.submission_id
        )
    raise TypeError(f"{model.__name__} has no tenancy path to a submission; add it to lookup._owned")


def get_or_raise(session: Session, model: type[Row], object_id: str, kind: str, principal: Principal) -> Row:
    """The row with this id if ``principal`` may see it, else ``NotFound``. Ids are UUIDs; anything else
    cannot name an object (and never reaches the database)."""
    try:
        uuid.UUID(object_id)
    except ValueError:
        raise NotFound(kind, object_id[:100]) from None
    query = _owned(select(model).where(model.id == object_id), model).where(scope(principal))
    row = session.scalars(query).first()
    if row is None:
        raise NotFound(kind, object_id)
    return row
