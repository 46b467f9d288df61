"""Accepting a submission: validate synchronously, then store the input and queue its job together."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from sqlalchemy import bindparam, insert, select
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.db.models import Job, Submission, new_id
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
    # Where the submission's time went (wall seconds, in the process that ran ``submit``): reading and
    # checking the input and writing its canonical form; then the database (rate limit, tenancy, the
    # write transaction and its sync). None for a submission recovered from the database after the
    # process that stored it was lost, with its timings. Not part of what was accepted.
    validation_seconds: float | None = field(default=None, compare=False)
    persistence_seconds: float | None = field(default=None, compare=False)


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


def submit(
    session_factory: sessionmaker[Session],
    settings: Settings,
    data: bytes,
    *,
    mode: Mode,
    principal: Principal,
    filename: str | None = None,
    content_type: str | None = None,
    submission_id: str | None = None,
    on_validated: Callable[[], None] | None = None,
) -> AcceptedSubmission:
    """Validates ``data`` (raising ``app.inputs.errors.InputErrors`` with every problem) and, when valid,
    stores it exactly as received with its canonical form and queues its job in the same transaction,
    as submission ``submission_id`` (default: a new id). ``on_validated`` is called once the input is
    judged, valid or not, before the database is written: from then on this submission needs little
    CPU, mostly waiting for the write lock and the sync.

    The input belongs to the manufacturer that owns its WMI; ``app.security.Forbidden`` when
    ``principal`` may not submit for that manufacturer (see ``app.services.access.submission_owner``).
    Each accepted or invalid input takes a token of the caller's submission rate limit (a refusal by
    tenancy does not); a caller without one is refused (``app.security.RateLimited``) before its input
    is read, or after it when another request took the last token meanwhile. The API runs this in its
    submission processes (``app.services.submission_pool``)."""
    from app.inputs.errors import InputErrors

    started = time.perf_counter()
    limit = (
        None
        if principal.is_service
        else (principal.key_id, settings.submission_rate_per_minute, settings.submission_burst)
    )
    if limit:
        with session_factory() as session:
            check_submission_token(session, *limit)
    validation_started = time.perf_counter()
    refusal: InputErrors | None = None
    try:
        prepared = prepare_input(data, mode=mode, filename=filename, content_type=content_type)
    except InputErrors as errors:
        refusal = errors
    validated = time.perf_counter()
    if on_validated:
        on_validated()
    if refusal is not None:
        if limit:
            with session_factory.begin() as session:
                take_submission_token(session, *limit)
        raise refusal
    wmi = manufacturer_of(prepared.family_id)
    # Tenancy is read before the write transaction (on SQLite it holds the database's write lock, which
    # other submissions and the workers wait for), which then runs only prebuilt statements.
    with session_factory() as session:
        owner_org_id = submission_owner(session, principal, wmi)
    submission_id = submission_id or new_id()
    with session_factory.begin() as session:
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
        # With the submission itself (one write transaction, one sync, for an accepted input), and last:
        # the key's bucket row stays locked until the commit, and every submission of one key takes it.
        # Taken first, on PostgreSQL a submission waited for the whole 900 kB insert of another of its
        # key's, not only for its commit (50 clients of one key back to back: persistence p50 45 → 34 ms,
        # p99 76-95 → 60 ms). A refusal rolls the inserts back. SQLite has one writer at a time anyway.
        if limit:
            take_submission_token(session, *limit)
    validation_seconds = validated - validation_started
    return AcceptedSubmission(
        submission_id,
        job_id,
        mode,
        prepared.family_id,
        prepared.input_sha256,
        prepared.source_format,
        prepared.warnings,
        validation_seconds=validation_seconds,
        persistence_seconds=time.perf_counter() - started - validation_seconds,
    )


_INSERT_SUBMISSION = insert(Submission.__table__)


def stored_submission(session_factory: sessionmaker[Session], submission_id: str) -> AcceptedSubmission | None:
    """The submission ``submit`` stored as ``submission_id``, as it answered, or None when there is none:
    how a submission process that died or was stopped with an input is known to have stored it or not."""
    with session_factory() as session:
        row = session.execute(_STORED, {"submission_id": submission_id}).first()
    if row is None:
        return None
    return AcceptedSubmission(
        submission_id, row.job_id, row.mode, row.family_id, row.input_sha256, row.source_format, row.warnings
    )


_STORED = select(
    Job.id.label("job_id"),
    Submission.mode,
    Submission.family_id,
    Submission.input_sha256,
    Submission.source_format,
    Submission.warnings,
).join(Job, Job.submission_id == Submission.id).where(Submission.id == bindparam("submission_id"))


def manufacturer_of(family_id: str | None) -> str | None:
    """The manufacturer as the input identifies it: the World Manufacturer Identifier, the third part of
    the official family id (``IP-nn-WMI-…``); the organisation that owns it (``manufacturer_wmis``) is
    the submission's tenant."""
    if family_id is None:
        return None
    parts = family_id.split("-")
    return parts[2] if len(parts) >= 3 else None
