"""Accepting a submission: validate synchronously, then store the input and queue its job together."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from sqlalchemy import insert
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.db.models import Submission, new_id
from app.jobs.queue import enqueue
from app.security import Principal, check_submission_token, take_submission_token
from app.services.access import submission_owner
from app.ta.signing import sha256_hex

Mode = Literal["ta", "declaration", "engineering"]
MODES: tuple[str, ...] = ("ta", "declaration", "engineering")


@dataclass(frozen=True)
class AcceptedSubmission:
    submission_id: str
    job_id: str
    mode: str
    family_id: str | None
    input_sha256: str
    source_format: str
    warnings: list[dict]


@dataclass(frozen=True)
class PreparedInput:
    """What is stored of a valid input besides its bytes: its canonical form and what validation found."""

    family_id: str | None
    source_format: str
    input_sha256: str
    canonical_json: bytes
    canonical_sha256: str
    warnings: list[dict]


def prepare_input(
    data: bytes, *, mode: Mode, filename: str | None = None, content_type: str | None = None
) -> PreparedInput:
    """Validates ``data`` in ``mode`` (``app.inputs.load_input``: raises ``InputErrors`` with every
    problem) and writes its canonical form: the CPU-bound part of a submission, with no database."""
    from app.inputs import load_input

    validated = load_input(data, filename=filename, content_type=content_type, mode=mode)
    canonical = validated.canonical_json()
    # an input sent in its canonical form is hashed once
    same_bytes = canonical == data
    return PreparedInput(
        family_id=validated.family_id,
        source_format=validated.source_format,
        input_sha256=validated.sha256(),
        canonical_json=canonical,
        canonical_sha256=validated.sha256() if same_bytes else sha256_hex(canonical),
        warnings=[warning.as_dict() for warning in validated.warnings],
    )


Prepare = Callable[..., PreparedInput]
"""``prepare_input``, or ``app.services.validation_pool.ValidationPool.prepare``: the same arguments and
outcome, the work done in another process."""


def submit(
    session_factory: sessionmaker[Session],
    settings: Settings,
    data: bytes,
    *,
    mode: Mode,
    principal: Principal,
    filename: str | None = None,
    content_type: str | None = None,
    prepare: Prepare = prepare_input,
) -> AcceptedSubmission:
    """Validates ``data`` (raising ``app.inputs.errors.InputErrors`` with every problem) and, when valid,
    stores it exactly as received with its canonical form and queues its job in the same transaction.

    The input belongs to the manufacturer that owns its WMI; ``app.security.Forbidden`` when
    ``principal`` may not submit for that manufacturer (see ``app.services.access.submission_owner``).
    Each accepted or invalid input takes a token of the caller's submission rate limit (a refusal by
    tenancy does not); a caller without one is refused (``app.security.RateLimited``) before its input
    is read, or after it when another request took the last token meanwhile. ``prepare`` validates
    (``prepare_input`` here, or a ``ValidationPool``'s in its processes)."""
    from app.inputs.errors import InputErrors

    limit = (
        None
        if principal.is_service
        else (principal.key_id, settings.submission_rate_per_minute, settings.submission_burst)
    )
    if limit:
        with session_factory() as session:
            check_submission_token(session, *limit)
    try:
        prepared = prepare(data, mode=mode, filename=filename, content_type=content_type)
    except InputErrors:
        if limit:
            with session_factory.begin() as session:
                take_submission_token(session, *limit)
        raise
    wmi = manufacturer_of(prepared.family_id)
    # Tenancy is read before the write transaction (on SQLite it holds the database's write lock, which
    # other submissions and the workers wait for), which then runs only prebuilt statements.
    with session_factory() as session:
        owner_org_id = submission_owner(session, principal, wmi)
    submission_id = new_id()
    with session_factory.begin() as session:
        if limit:  # with the submission itself: one write transaction (one sync) for an accepted input
            take_submission_token(session, *limit)
        session.execute(
            _INSERT_SUBMISSION,
            {
                "id": submission_id,
                "manufacturer_org_id": owner_org_id,
                "submitted_by_org_id": principal.organisation_id,
                "submitted_by_key_id": principal.key_id,
                "mode": mode,
                "family_id": prepared.family_id,
                "manufacturer": wmi,
                "source_format": prepared.source_format,
                "filename": filename,
                "content_type": content_type,
                "raw_input": data,
                "input_sha256": prepared.input_sha256,
                "canonical_json": prepared.canonical_json,
                "canonical_sha256": prepared.canonical_sha256,
                "warnings": prepared.warnings,
            },
        )
        job_id = enqueue(session, submission_id, settings.max_attempts)
    return AcceptedSubmission(
        submission_id,
        job_id,
        mode,
        prepared.family_id,
        prepared.input_sha256,
        prepared.source_format,
        prepared.warnings,
    )


_INSERT_SUBMISSION = insert(Submission.__table__)


def manufacturer_of(family_id: str | None) -> str | None:
    """The manufacturer as the input identifies it: the World Manufacturer Identifier, the third part of
    the official family id (``IP-nn-WMI-…``); the organisation that owns it (``manufacturer_wmis``) is
    the submission's tenant."""
    if family_id is None:
        return None
    parts = family_id.split("-")
    return parts[2] if len(parts) >= 3 else None
