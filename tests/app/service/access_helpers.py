"""Organisations and API keys made through the real service functions (imported by name: this folder is on
the path)."""

from __future__ import annotations

from app.services.access import create_key, create_organisation


def organisation_key(
    session_factory, name: str, kind: str, role: str, wmis=(), overseen_by=(), valid_days: float | None = 365
) -> str:
    """Creates the organisation ``name`` (with WMIs and overseeing authorities) and returns a new key of it."""
    create_organisation(session_factory, name, kind, tuple(wmis), tuple(overseen_by))
    return create_key(session_factory, name, role, valid_days).key


def bearer(key: str) -> dict:
    return {"Authorization": f"Bearer {key}"}
