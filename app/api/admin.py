"""Organisations and API keys over HTTP (role admin); the same service functions as ``co2ta orgs``/``keys``."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field

from app.api.auth import Admin
from app.api.dependencies import Context
from app.services.access import (
    AccessError,
    create_key,
    create_organisation,
    list_keys,
    list_organisations,
    revoke_key,
)

router = APIRouter(prefix="/api/v1/admin", tags=["admin"])


class NewOrganisation(BaseModel):
    name: str = Field(min_length=1, max_length=200)
    kind: Literal["manufacturer", "authority", "commission"]
    wmis: list[str] = Field(default_factory=list, max_length=100, description="manufacturers: their WMIs")
    overseen_by: list[str] = Field(default_factory=list, max_length=100, description="authority names")


class NewKey(BaseModel):
    organisation: str = Field(min_length=1, max_length=200, description="organisation name")
    role: Literal["manufacturer", "authority", "auditor", "admin"]
    valid_days: float | None = Field(365, description="days until it expires; null: never")
    label: str | None = Field(None, max_length=200)


def _refused(error: AccessError) -> JSONResponse:
    return JSONResponse({"detail": str(error), "errors": [error.as_dict()]}, status_code=422)


@router.get("/organisations")
def get_organisations(context: Context, _admin: Admin) -> dict:
    return {"organisations": list_organisations(context.session_factory)}


@router.post("/organisations", status_code=201)
def post_organisation(body: NewOrganisation, context: Context, _admin: Admin):
    try:
        return create_organisation(
            context.session_factory, body.name, body.kind, tuple(body.wmis), tuple(body.overseen_by)
        )
    except AccessError as error:
        return _refused(error)


@router.get("/keys")
def get_keys(context: Context, _admin: Admin) -> dict:
    return {"keys": list_keys(context.session_factory)}


@router.post("/keys", status_code=201)
def post_key(body: NewKey, context: Context, _admin: Admin):
    """The new key is in this answer only; it is stored as a hash and cannot be shown again."""
    try:
        created = create_key(context.session_factory, body.organisation, body.role, body.valid_days, body.label)
    except AccessError as error:
        return _refused(error)
    return {
        "key_id": created.key_id,
        "key": created.key,
        "organisation": created.organisation,
        "role": created.role,
        "expires_at": created.expires_at.isoformat() if created.expires_at else None,
    }


@router.delete("/keys/{key_id}")
def delete_key(key_id: str, context: Context, _admin: Admin):
    try:
        revoked_at = revoke_key(context.session_factory, key_id)
    except AccessError as error:
        return JSONResponse({"detail": str(error)}, status_code=404)
    return {"key_id": key_id, "revoked_at": revoked_at.isoformat()}
