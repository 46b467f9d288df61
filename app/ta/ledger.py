"""The tamper-evident ledger: a signed hash chain over every result, family draw and EC record.

Each entry (schema below) names one stored object by kind and id and holds the SHA-256 of that
object's content (canonical JSON of its stored columns, see ``CONTENT``), the previous entry's hash and
an Ed25519 signature of the service key over the entry. ``verify`` recomputes everything from the rows
as they are now: a changed result, draw or record (even by SQL, bypassing the service) no longer
matches its entry; a changed or removed entry breaks the chain or its signature; a row with no entry is
reported too. A correction never updates an entry: it is a new entry for the same object carrying the
corrected content's hash, the entry it corrects and a reason; the object must then match the newest
entry that names it.

Entry fields signed (canonical JSON): ``sequence`` (1, 2, …), ``kind`` (result | draw | record |
case_record | physical_test: a family case's life-cycle records and its physical tests),
``object_id``, ``content_sha256``, ``corrects_entry_id``, ``reason``, ``previous_entry_sha256``
(``null`` for the first), ``created_at`` (ISO 8601 UTC), ``key_id`` and, from form 2 on,
``content_form``; ``entry_sha256`` is the SHA-256 of the canonical JSON of those fields plus
``signature``. ``content_form`` says how the content was written before hashing (``CONTENT_FORMS``):
1 with ``app.canonical.canonical_json`` (entries written before migration 0004, which verify as they
were), 2 with ``app.canonical.large_canonical_json`` (every new entry: a result's ~300 kB document is
hashed in a third of the time).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey
from sqlalchemy import Row, select, text
from sqlalchemy.orm import Session

from app.canonical import canonical_json, large_canonical_json
from app.db.models import (
    AuditFact,
    CaseRecord,
    FamilyDraw,
    LedgerEntry,
    NotificationRecord,
    PhysicalTest,
    Result,
    new_id,
    utc_now,
)
from app.db.session import insert_row
from app.ta.signing import ServiceKey, sha256_hex, verify_signature

# PostgreSQL advisory lock id serialising appends to the chain across processes (SQLite: BEGIN IMMEDIATE).
_CHAIN_LOCK_ID = 0x0C02_7B


def _iso(moment) -> str | None:
    return moment.isoformat() if moment is not None else None


def _result_content(session: Session, result: Result, facts: AuditFact | None = None) -> dict:
    """``facts``: the result's audit row when the caller is writing it (else it is read)."""
    facts = facts or session.get(AuditFact, result.id)
    return {
        "id": result.id,
        "submission_id": result.submission_id,
        "family_id": result.family_id,
        "created_at": _iso(result.created_at),
        "document": result.document,
        "verdict": result.verdict,
        "policy_version": result.policy_version,
        "draw_id": result.draw_id,
        "draw_reused": result.draw_reused,
        "audit_facts": None
        if facts is None
        else {
            column.name: _iso(getattr(facts, column.name))
            if column.name == "created_at"
            else getattr(facts, column.name)
            for column in AuditFact.__table__.columns
        },
    }


def _draw_content(_session: Session, draw: FamilyDraw) -> dict:
    return {
        "id": draw.id,
        "family_id": draw.family_id,
        "result_id": draw.result_id,
        "created_at": _iso(draw.created_at),
        "record": draw.record,
        "signature": draw.signature,
        "draw": draw.draw,
        "sampled": draw.sampled,
    }


def _record_content(_session: Session, record: NotificationRecord) -> dict:
    return {
        "id": record.id,
        "sequence": record.sequence,
        "result_id": record.result_id,
        "created_at": _iso(record.created_at),
        "record": record.record,
        "record_sha256": record.record_sha256,
        "previous_sha256": record.previous_sha256,
    }


def _case_record_content(_session: Session, record: CaseRecord) -> dict:
    return {
        "id": record.id,
        "family_id": record.family_id,
        "sequence": record.sequence,
        "step": record.step,
        "state": record.state,
        "result_id": record.result_id,
        "created_at": _iso(record.created_at),
        "actor_org_id": record.actor_org_id,
        "actor_key_id": record.actor_key_id,
        "record": record.record,
        "record_sha256": record.record_sha256,
        "previous_sha256": record.previous_sha256,
    }


def _physical_test_content(_session: Session, test: PhysicalTest) -> dict:
    """Every column, the report file by the SHA-256 of its stored bytes (a changed file no longer matches)."""
    content = {
        column.name: getattr(test, column.name) for column in PhysicalTest.__table__.columns if column.name != "report"
    }
    return content | {"created_at": _iso(test.created_at), "report_sha256": sha256_hex(test.report)}


CONTENT: dict[str, tuple[type, Callable[[Session, object], dict]]] = {
    "result": (Result, _result_content),
    "draw": (FamilyDraw, _draw_content),
    "record": (NotificationRecord, _record_content),
    "case_record": (CaseRecord, _case_record_content),
    "physical_test": (PhysicalTest, _physical_test_content),
}


CONTENT_FORMS: dict[int, Callable[[object], bytes]] = {1: canonical_json, 2: large_canonical_json}
CONTENT_FORM = 2  # of new entries


def content_sha256(session: Session, kind: str, row: object, form: int = CONTENT_FORM, **known) -> str:
    """``known``: rows of the content that the caller is writing (a result's ``facts``)."""
    return sha256_hex(CONTENT_FORMS[form](CONTENT[kind][1](session, row, **known)))


def _signed_fields(entry: LedgerEntry) -> dict:
    form = {} if entry.content_form == 1 else {"content_form": entry.content_form}
    return form | {
        "sequence": entry.sequence,
        "kind": entry.kind,
        "object_id": entry.object_id,
        "content_sha256": entry.content_sha256,
        "corrects_entry_id": entry.corrects_entry_id,
        "reason": entry.reason,
        "previous_entry_sha256": entry.previous_entry_sha256,
        "created_at": _iso(entry.created_at),
        "key_id": entry.key_id,
    }


def _entry_sha256(entry: LedgerEntry) -> str:
    return sha256_hex(canonical_json({**_signed_fields(entry), "signature": entry.signature}))


def append(
    session: Session,
    key: ServiceKey,
    kind: str,
    row: object,
    corrects: LedgerEntry | None = None,
    reason: str | None = None,
) -> LedgerEntry:
    """Appends an entry for ``row`` (already flushed) in the caller's transaction."""
    return _append(session, key, kind, row, _newest_entry(session), corrects, reason)


def _newest_entry(session: Session):
    """The chain's newest entry (its ``sequence`` and ``entry_sha256``), the chain locked until the
    transaction ends."""
    if session.bind.dialect.name == "postgresql":
        session.execute(text("SELECT pg_advisory_xact_lock(:lock_id)"), {"lock_id": _CHAIN_LOCK_ID})
    session.flush()
    return session.execute(_NEWEST_ENTRY).first()


_NEWEST_ENTRY = (
    select(LedgerEntry.sequence, LedgerEntry.entry_sha256).order_by(LedgerEntry.sequence.desc()).limit(1)
)


def _append(
    session: Session,
    key: ServiceKey,
    kind: str,
    row: object,
    previous: LedgerEntry | Row | None,
    corrects: LedgerEntry | None = None,
    reason: str | None = None,
    **known,
) -> LedgerEntry:
    entry = LedgerEntry(
        id=new_id(),
        sequence=previous.sequence + 1 if previous else 1,
        created_at=utc_now(),
        kind=kind,
        object_id=row.id,
        content_form=CONTENT_FORM,
        content_sha256=content_sha256(session, kind, row, **known),
        corrects_entry_id=corrects.id if corrects else None,
        reason=reason,
        previous_entry_sha256=previous.entry_sha256 if previous else None,
        key_id=key.key_id,
    )
    entry.signature = key.sign(canonical_json(_signed_fields(entry)))
    entry.entry_sha256 = _entry_sha256(entry)
    insert_row(session, entry)
    return entry


def append_entries(
    session: Session, key: ServiceKey, rows: list[tuple[str, object]], result_facts: AuditFact | None = None
) -> None:
    """Entries for ``rows`` (kind, row), chained in that order: a freshly written result, its new draw,
    its EC record. ``result_facts``: the result's audit row, written with it (not read back)."""
    previous = _newest_entry(session)
    for kind, row in rows:
        known = {"facts": result_facts} if kind == "result" and result_facts is not None else {}
        previous = _append(session, key, kind, row, previous, **known)


class NotInLedger(LookupError):
    """A correction names an object that no entry covers."""


def append_correction(session: Session, key: ServiceKey, kind: str, object_id: str, reason: str) -> LedgerEntry:
    """Records that the ``kind`` row ``object_id`` was corrected (its content now is the corrected one)."""
    if kind not in CONTENT:
        raise ValueError(f"kind must be one of {', '.join(CONTENT)}, got {kind!r}")
    if not reason.strip():
        raise ValueError("a correction needs a reason")
    latest = session.scalars(
        select(LedgerEntry)
        .where(LedgerEntry.kind == kind, LedgerEntry.object_id == object_id)
        .order_by(LedgerEntry.sequence.desc())
        .limit(1)
    ).first()
    row = session.get(CONTENT[kind][0], object_id)
    if latest is None or row is None:
        raise NotInLedger(f"no {kind} {object_id!r} in the ledger")
    return append(session, key, kind, row, corrects=latest, reason=reason)


@dataclass(frozen=True)
class Problem:
    """One mismatch; ``entry_id`` is None for a stored row that no entry covers."""

    entry_id: str | None
    sequence: int | None
    kind: str
    object_id: str | None
    message: str

    def __str__(self) -> str:
        where = f"entry {self.entry_id} (sequence {self.sequence})" if self.entry_id else "no entry"
        return f"{where}, {self.kind} {self.object_id}: {self.message}"


@dataclass(frozen=True)
class Verification:
    entries: int
    problems: list[Problem]

    @property
    def first(self) -> Problem | None:
        return self.problems[0] if self.problems else None


def verify(session: Session, public_key: Ed25519PublicKey, key_id: str) -> Verification:
    """Recomputes the chain, every signature and every object's content; problems in chain order."""
    entries = session.scalars(select(LedgerEntry).order_by(LedgerEntry.sequence)).all()
    problems: list[Problem] = []
    newest_by_object: dict[tuple[str, str], LedgerEntry] = {}
    previous: LedgerEntry | None = None
    for position, entry in enumerate(entries, start=1):

        def problem(message: str, entry=entry) -> None:
            problems.append(Problem(entry.id, entry.sequence, entry.kind, entry.object_id, message))

        if entry.sequence != position:
            problem(f"sequence {entry.sequence} where {position} was expected (an entry is missing)")
        expected_previous = previous.entry_sha256 if previous else None
        if entry.previous_entry_sha256 != expected_previous:
            problem("does not link to the previous entry's hash")
        if _entry_sha256(entry) != entry.entry_sha256:
            problem("the entry's own hash does not match its fields")
        if entry.key_id != key_id or not verify_signature(
            public_key, canonical_json(_signed_fields(entry)), entry.signature
        ):
            problem(f"the signature does not verify with key {key_id}")
        if entry.kind not in CONTENT:
            problem(f"unknown kind {entry.kind!r}")
        elif entry.content_form not in CONTENT_FORMS:
            problem(f"unknown content form {entry.content_form!r}")
        else:
            newest_by_object[(entry.kind, entry.object_id)] = entry
        previous = entry
    for (kind, object_id), entry in newest_by_object.items():
        model, _ = CONTENT[kind]
        row = session.get(model, object_id)
        if row is None:
            problems.append(Problem(entry.id, entry.sequence, kind, object_id, "the stored row is missing"))
        elif content_sha256(session, kind, row, entry.content_form) != entry.content_sha256:
            problems.append(
                Problem(entry.id, entry.sequence, kind, object_id, "the stored row differs from the ledger")
            )
        session.expunge_all()  # one object (documents are large) in memory at a time
    for kind, (model, _) in CONTENT.items():
        for object_id in session.scalars(select(model.id)):
            if (kind, object_id) not in newest_by_object:
                problems.append(Problem(None, None, kind, object_id, "stored but not in the ledger"))
    problems.sort(key=lambda found: (found.sequence is None, found.sequence or 0))
    return Verification(len(entries), problems)
