"""Who is calling and what they may see: API keys, roles, the tenancy scope and the submission rate limit.

Organisations are of three kinds; each kind holds keys of certain roles:

- ``manufacturer`` organisation → ``manufacturer`` keys: submit for, and read, its own data only. An
  input belongs to the manufacturer that owns the World Manufacturer Identifier (WMI, the third part of
  the family id ``IP-nn-WMI-…``); WMIs are registered to a manufacturer organisation (``co2ta orgs
  create … --wmi``). An input without a family id (declaration/engineering mode) belongs to the
  submitting manufacturer.
- ``authority`` organisation (type-approval authority or technical service) → ``authority`` keys:
  submit for, and read the data of, the manufacturers it oversees.
- ``commission`` organisation → ``auditor`` keys (read everything, statistics, exports, the access log;
  never submit) and ``admin`` keys (manage organisations and keys; read no type-approval data).

A key is ``co2ta_<key id>_<secret>``: the secret is ``secrets.token_urlsafe(32)`` (32 random bytes);
only the SHA-256 of the whole key is stored (a fast hash is enough for a 256-bit random secret: there
is nothing to brute-force). The key id is public and is what logs and the access log name.

``scope`` is the one place where the caller's organisation restricts which submissions (and so jobs,
results, reports and EC records) a query can return; ``app.services.lookup`` applies it to every
lookup by id and ``app.services.audit`` to every audit query.
"""

from __future__ import annotations

import hashlib
import secrets
import time
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import ColumnElement, Float, bindparam, case, false, select, true, update
from sqlalchemy.dialects.postgresql import insert as postgresql_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.orm import Session

from app.db.models import ApiKey, Organisation, Oversight, Submission, SubmissionBucket, utc_now

MANUFACTURER, AUTHORITY, AUDITOR, ADMIN = "manufacturer", "authority", "auditor", "admin"
ROLES = (MANUFACTURER, AUTHORITY, AUDITOR, ADMIN)
ORGANISATION_KINDS = ("manufacturer", "authority", "commission")
ROLES_BY_KIND = {"manufacturer": (MANUFACTURER,), "authority": (AUTHORITY,), "commission": (AUDITOR, ADMIN)}
KEY_PREFIX = "co2ta"
SECRET_BYTES = 32


class Unauthorized(Exception):
    """No key, or a key that is unknown, revoked or expired (HTTP 401). Never carries the key itself."""


class Forbidden(Exception):
    """The caller's role, or its organisation, may not do this (HTTP 403)."""


@dataclass(frozen=True)
class Principal:
    """The authenticated caller. ``SERVICE`` is the service itself (CLI demo, tests of the workers):
    it is never the answer to an HTTP key."""

    key_id: str
    organisation_id: str | None
    organisation_name: str
    role: str

    @property
    def is_service(self) -> bool:
        return self.role == "service"


SERVICE = Principal(key_id="service", organisation_id=None, organisation_name="co2ta service", role="service")


def new_api_key() -> tuple[str, str]:
    """A fresh key and its public id: ``(key_id, key)``."""
    key_id = secrets.token_hex(6)
    return key_id, f"{KEY_PREFIX}_{key_id}_{secrets.token_urlsafe(SECRET_BYTES)}"


def key_sha256(key: str) -> str:
    return hashlib.sha256(key.encode("utf-8")).hexdigest()


def authenticate(session: Session, presented_key: str | None, now: datetime | None = None) -> Principal:
    """The principal of a presented key; ``Unauthorized`` for none, unknown, revoked or expired keys."""
    if not presented_key:
        raise Unauthorized("an API key is required: send 'Authorization: Bearer <key>' or 'X-API-Key: <key>'")
    row = session.execute(_KEY_BY_SHA256, {"key_sha256": key_sha256(presented_key.strip())}).first()
    if row is None:
        raise Unauthorized("the API key is not valid")
    now = now or utc_now()
    if row.revoked_at is not None:
        raise Unauthorized(f"API key {row.key_id} was revoked at {row.revoked_at.isoformat()}")
    if row.expires_at is not None and row.expires_at <= now:
        raise Unauthorized(f"API key {row.key_id} expired at {row.expires_at.isoformat()}")
    return Principal(row.key_id, row.organisation_id, row.organisation_name, row.role)


# Every request is authenticated: one statement, built once (building an ORM query and loading two
# objects took longer than the query itself).
_KEY_BY_SHA256 = (
    select(
        ApiKey.key_id,
        ApiKey.role,
        ApiKey.revoked_at,
        ApiKey.expires_at,
        Organisation.id.label("organisation_id"),
        Organisation.name.label("organisation_name"),
    )
    .join(Organisation, Organisation.id == ApiKey.organisation_id)
    .where(ApiKey.key_sha256 == bindparam("key_sha256"))
)


def require_role(principal: Principal, roles: tuple[str, ...], action: str) -> None:
    if principal.role not in roles:
        raise Forbidden(
            f"a key with role {principal.role!r} may not {action}; it needs one of the roles {', '.join(roles)}"
        )


def scope(principal: Principal) -> ColumnElement[bool]:
    """The condition on ``Submission`` rows the principal may see: the tenancy rule, in one place."""
    if principal.is_service or principal.role == AUDITOR:
        return true()
    if principal.role == MANUFACTURER:
        return Submission.manufacturer_org_id == principal.organisation_id
    if principal.role == AUTHORITY:
        return Submission.manufacturer_org_id.in_(overseen_manufacturers(principal.organisation_id))
    return false()


def overseen_manufacturers(authority_id: str):
    return select(Oversight.manufacturer_id).where(Oversight.authority_id == authority_id)


class RateLimited(Exception):
    """The key has used up its submissions for now (HTTP 429)."""

    def __init__(self, retry_after_seconds: float):
        super().__init__(retry_after_seconds)  # the exception's one argument: it pickles (submission processes)
        self.retry_after_seconds = retry_after_seconds

    def __str__(self) -> str:
        return f"retry in {self.retry_after_seconds:.1f} s"


def check_submission_token(
    session: Session, key_id: str, per_minute: float, burst: int, now_s: float | None = None
) -> None:
    """Raises ``RateLimited`` when the key's bucket has no token now; reads only (takes no lock), so
    that a key out of tokens is refused before its input is read. ``take_submission_token`` takes it."""
    bucket = session.execute(_BUCKET, {"key_id": key_id}).first()
    if bucket is not None:
        _tokens_or_raise(bucket, per_minute, burst, time.time() if now_s is None else now_s)


_BUCKET = select(SubmissionBucket.tokens, SubmissionBucket.refilled_at_s).where(
    SubmissionBucket.key_id == bindparam("key_id")
)


def take_submission_token(
    session: Session, key_id: str, per_minute: float, burst: int, now_s: float | None = None
) -> None:
    """Takes one token of the key's bucket (``burst`` submissions at once, refilled at ``per_minute``)
    in the caller's write transaction, or raises ``RateLimited`` with the seconds until one is free
    (and changes nothing).

    The bucket is a database row (locked for the transaction), so that every API process of a
    deployment enforces one limit and a restart does not refill it. Time is the wall clock (seconds
    since the epoch, which the processes share); a clock stepping back refills nothing."""
    now_s = time.time() if now_s is None else now_s
    taken = session.execute(
        _TAKE_TOKEN,
        {"bucket_key_id": key_id, "now_s": now_s, "per_minute": per_minute, "burst": float(burst)},
    )
    if taken.rowcount == 1:
        return
    # no bucket yet, or no token in it: created here, or refused with the time until one is free
    bucket = _locked_bucket(session, key_id, float(burst), now_s)
    tokens = _tokens_or_raise(bucket, per_minute, burst, now_s)
    bucket.tokens, bucket.refilled_at_s = tokens - 1.0, max(now_s, bucket.refilled_at_s)


def _take_token_statement():
    """An UPDATE that takes one token from the bucket of ``:bucket_key_id`` refilled up to ``:now_s``
    with the float arithmetic of ``_tokens_or_raise``; it changes no row when the bucket is missing or
    empty."""
    buckets = SubmissionBucket.__table__.c
    now_s, burst = bindparam("now_s", type_=Float), bindparam("burst", type_=Float)
    elapsed_s = case((now_s > buckets.refilled_at_s, now_s - buckets.refilled_at_s), else_=0.0)
    available = buckets.tokens + elapsed_s * bindparam("per_minute", type_=Float) / 60.0
    tokens = case((available > burst, burst), else_=available)
    return (
        update(SubmissionBucket.__table__)
        .where(buckets.key_id == bindparam("bucket_key_id"), tokens >= 1.0)
        .values(
            tokens=tokens - 1.0,
            refilled_at_s=case((now_s > buckets.refilled_at_s, now_s), else_=buckets.refilled_at_s),
        )
    )


# One statement takes a token from a bucket that has one (a submission's write transaction, which on
# SQLite holds the database's write lock, runs it): built once.
_TAKE_TOKEN = _take_token_statement()


def _tokens_or_raise(bucket, per_minute: float, burst: int, now_s: float) -> float:
    """The tokens in ``bucket`` (anything with ``tokens`` and ``refilled_at_s``) at ``now_s``, or
    ``RateLimited`` when there is not one."""
    elapsed_s = max(0.0, now_s - bucket.refilled_at_s)
    tokens = min(float(burst), bucket.tokens + elapsed_s * per_minute / 60.0)
    if tokens < 1.0:
        raise RateLimited((1.0 - tokens) * 60.0 / per_minute)
    return tokens


def _locked_bucket(session: Session, key_id: str, full: float, now_s: float) -> SubmissionBucket:
    """The key's bucket row, locked (``FOR UPDATE``; SQLite's write transaction holds the whole
    database), created full when the key has none; two processes creating it at once do not clash."""
    insert = sqlite_insert if session.bind.dialect.name == "sqlite" else postgresql_insert
    session.execute(
        insert(SubmissionBucket)
        .values(key_id=key_id, tokens=full, refilled_at_s=now_s)
        .on_conflict_do_nothing(index_elements=["key_id"])
    )
    return session.scalars(
        select(SubmissionBucket)
        .where(SubmissionBucket.key_id == key_id)
        .with_for_update()
        .execution_options(populate_existing=True)  # a token taken by _TAKE_TOKEN in this session is seen
    ).one()
