"""GET /api/v1/keys: the public key that verifies the service's draws and EC records."""

from __future__ import annotations

from fastapi import APIRouter

from app.api.dependencies import Context

router = APIRouter(prefix="/api/v1", tags=["keys"])


@router.get("/keys")
def get_keys(context: Context) -> dict:
    return {"keys": [context.key.public_description()]}
