"""Fetching a row by id, the single place where a missing (or, later, foreign) object becomes NotFound."""

from __future__ import annotations

import uuid
from typing import TypeVar

from sqlalchemy.orm import Session

Row = TypeVar("Row")


class NotFound(LookupError):
    def __init__(self, kind: str, object_id: str):
        self.kind, self.object_id = kind, object_id
        super().__init__(f"no {kind} with id {object_id!r}")


def get_or_raise(session: Session, model: type[Row], object_id: str, kind: str) -> Row:
    """Ids are UUIDs; anything else cannot name an object (and never reaches the database)."""
    try:
        uuid.UUID(object_id)
    except ValueError:
        raise NotFound(kind, object_id[:100]) from None
    row = session.get(model, object_id)
    if row is None:
        raise NotFound(kind, object_id)
    return row
