"""GET /api/v1/notifications/{id}: the signed EC record and the state of its delivery."""

from __future__ import annotations

from fastapi import APIRouter

from app.api.auth import DataReader
from app.api.dependencies import Context
from app.services.audit import log_access
from app.services.results import notification_view

router = APIRouter(prefix="/api/v1", tags=["notifications"])


@router.get("/notifications/{notification_id}")
def get_notification(notification_id: str, context: Context, principal: DataReader) -> dict:
    view = notification_view(context.session_factory, notification_id, principal)
    log_access(context.session_factory, principal, "read", "notification", notification_id)
    return view
