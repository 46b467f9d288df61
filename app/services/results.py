"""Writing a job's result (verdict, family draw, EC record, outbox entry) and reading results back."""

from __future__ import annotations

from dataclasses import dataclass

import orjson
from sqlalchemy import Row, bindparam, select, text
from sqlalchemy.orm import Session, sessionmaker

from app.canonical import EncodedJSON, PlainJSON, large_canonical_json
from app.config import Settings
from app.db.models import (
    FamilyDraw,
    Job,
    NotificationRecord,
    OutboxDelivery,
    Result,
    Submission,
    new_id,
    utc_now,
)
from app.db.session import insert_row
from app.jobs.queue import ClaimedJob, claim_in, complete
from app.security import Principal
from app.services.audit import audit_facts
from app.services.lookup import NotFound, get_or_raise
from app.ta.ledger import append_entries
from app.ta.policy import decide
from app.ta.records import build_record, record_sha256
from app.ta.sampling import SignedDraw, draw_record, make_draw
from app.ta.signing import ServiceKey

# PostgreSQL advisory lock id serialising draws and the EC record chain across worker processes.
_LEDGER_LOCK_ID = 0x0C02_7A


@dataclass(frozen=True)
class RecordedResult:
    result_id: str
    next_job: ClaimedJob | None  # claimed in the same transaction when asked (``claim_next_for``)


def record_result(
    session_factory: sessionmaker[Session],
    settings: Settings,
    key: ServiceKey,
    claimed: ClaimedJob,
    document: dict,
    model_seconds: float | None = None,
    *,
    submission: Row | None = None,
    claim_next_for: str | None = None,
) -> RecordedResult:
    """Writes the result and completes the job in one transaction (raises ``LeaseLost`` and writes nothing
    when the job is no longer held). TA results also get the family draw, an EC record and its delivery.
    ``model_seconds``: how long the computation of ``document`` took, kept with the job. ``submission``:
    the job's submission's ``SUBMISSION_FACTS`` when the caller has read them (a submission never
    changes), else they are read here. With ``claim_next_for`` (a worker id) the same transaction claims
    that worker's next job, if there is one."""
    document = plain_json(document)
    verdict = decide(document, settings.verdict_policy)
    with session_factory.begin() as session:
        complete(session, claimed, model_seconds)
        if submission is None:
            submission = session.execute(_SUBMISSION, {"submission_id": claimed.submission_id}).one()
        # The rows are written by insert_row, each from an object holding exactly what is stored (ids and
        # times are given here): the EC record and the ledger entries sign and hash those objects.
        result = Result(
            id=claimed.job_id,
            submission_id=submission.id,
            created_at=utc_now(),
            family_id=submission.family_id,
            document=document,
            verdict=verdict,
            policy_version=settings.verdict_policy.version,
        )
        ledgered: list[tuple[str, object]] = [("result", result)]
        draw = record = None
        if submission.mode == "ta" and submission.family_id:
            lock_record_chain(session)
            draw, reused = _family_draw(session, key, settings, submission, result)
            result.draw_id, result.draw_reused = draw.id, reused
            if not reused:
                insert_row(session, draw)  # before the result, which refers to it
                ledgered.append(("draw", draw))
            record = _notification_record(session, key, settings, submission, result, draw, reused)
            ledgered.append(("record", record))
        insert_row(session, result)
        if record is not None:
            insert_row(session, record)
            insert_row(session, OutboxDelivery(notification_id=record.id, idempotency_key=record.id))
        facts = audit_facts(submission, result, draw)
        insert_row(session, facts)
        append_entries(session, key, ledgered, result_facts=facts)
        next_job = claim_in(session, claim_next_for, settings.lease_seconds) if claim_next_for else None
    return RecordedResult(result.id, next_job)


# what writing a result reads of its submission
SUBMISSION_FACTS = (
    Submission.id,
    Submission.created_at,
    Submission.mode,
    Submission.family_id,
    Submission.manufacturer,
    Submission.manufacturer_org_id,
    Submission.input_sha256,
)
_SUBMISSION = select(*SUBMISSION_FACTS).where(Submission.id == bindparam("submission_id"))


def lock_record_chain(session: Session) -> None:
    """Serialises draws and the EC records' chains (the workers' and the life-cycle steps') until the
    transaction ends (SQLite: its write transaction holds the database)."""
    if session.bind.dialect.name == "postgresql":
        session.execute(text("SELECT pg_advisory_xact_lock(:lock_id)"), {"lock_id": _LEDGER_LOCK_ID})


def _family_draw(
    session: Session, key: ServiceKey, settings: Settings, submission: Row, result: Result
) -> tuple[FamilyDraw | Row, bool]:
    """The family's draw: the one recorded (a row), or a new one for ``result`` (not yet written)."""
    existing = session.execute(_DRAW_OF_FAMILY, {"family_id": submission.family_id}).first()
    if existing is not None:
        return existing, True
    record = draw_record(
        family_id=submission.family_id,
        result_id=result.id,
        input_sha256=submission.input_sha256,
        drawn_at=utc_now(),
        sampling_rate_pct=settings.verdict_policy.sampling_rate_pct,
        key_id=key.key_id,
    )
    signed = make_draw(key, record)
    draw = FamilyDraw(
        id=new_id(),
        family_id=submission.family_id,
        result_id=result.id,
        created_at=utc_now(),
        record=signed.record,
        signature=signed.signature,
        draw=signed.draw,
        sampled=signed.sampled,
    )
    return draw, False


_DRAW_OF_FAMILY = select(
    FamilyDraw.id, FamilyDraw.record, FamilyDraw.signature, FamilyDraw.draw, FamilyDraw.sampled
).where(FamilyDraw.family_id == bindparam("family_id"))


def _notification_record(
    session: Session,
    key: ServiceKey,
    settings: Settings,
    submission: Row,
    result: Result,
    draw: FamilyDraw | Row,
    reused: bool,
) -> NotificationRecord:
    """The result's EC record, next in the records' chain (not yet written)."""
    previous = session.execute(_NEWEST_RECORD).first()
    record_id = new_id()
    record = build_record(
        key=key,
        record_id=record_id,
        sequence=previous.sequence + 1 if previous else 1,
        previous_record_sha256=previous.record_sha256 if previous else None,
        result_id=result.id,
        submission_id=submission.id,
        family_id=submission.family_id,
        manufacturer=submission.manufacturer,
        authority=settings.authority,
        input_sha256=submission.input_sha256,
        model_version=result.document.get("model_version"),
        verdict=result.verdict,
        draw=SignedDraw(draw.record, draw.signature, draw.draw, draw.sampled),
        draw_reused=reused,
        submitted_at=submission.created_at,
        completed_at=result.created_at,
        phase_intervals_g_km={cycle: (result.document.get(cycle) or {}).get("phase_intervals_g_km")
                              for cycle in ("nedc_h", "nedc_l")},
    )
    return NotificationRecord(
        id=record_id,
        sequence=record["sequence"],
        result_id=result.id,
        created_at=utc_now(),
        record=record,
        record_sha256=record_sha256(record),
        previous_sha256=record["previous_record_sha256"],
    )


_NEWEST_RECORD = (
    select(NotificationRecord.sequence, NotificationRecord.record_sha256)
    .order_by(NotificationRecord.sequence.desc())
    .limit(1)
)


def plain_json(document: dict) -> EncodedJSON:
    """The document as plain JSON values (numpy scalars become numbers; NaN and infinities become null),
    encoded once for the column and the ledger's hash (``app.canonical.EncodedJSON``). Its values are
    read back from those bytes, so what the verdict reads is what is stored; a ``PlainJSON`` document
    (a correlation's) is those values already, and decoding its 210 kB would cost ~0.9 ms of each job."""
    encoded = large_canonical_json(document)
    return EncodedJSON(document if isinstance(document, PlainJSON) else orjson.loads(encoded), encoded)


def result_view(session_factory: sessionmaker[Session], result_id: str, principal: Principal) -> dict:
    with session_factory() as session:
        result = get_or_raise(session, Result, result_id, "result", principal)
        submission = session.get(Submission, result.submission_id)
        draw = session.get(FamilyDraw, result.draw_id) if result.draw_id else None
        notification = session.scalars(
            select(NotificationRecord.id).where(NotificationRecord.result_id == result.id)
        ).first()
        return {
            "result_id": result.id,
            "job_id": result.id,
            "submission_id": result.submission_id,
            "mode": submission.mode,
            "family_id": result.family_id,
            "input_sha256": submission.input_sha256,
            "created_at": result.created_at.isoformat(),
            "model_version": result.document.get("model_version"),
            "policy_version": result.policy_version,
            "verdict": result.verdict,
            "deviation_pct": {
                cycle: None if values is None else values["deviation_pct"]
                for cycle, values in result.verdict["cycles"].items()
            },
            "sampling": _sampling_view(submission.mode, draw, result.draw_reused),
            "document": result.document,
            "report_url": f"/api/v1/results/{result.id}/report.xlsx",
            "notification_id": notification,
            "notification_url": f"/api/v1/notifications/{notification}" if notification else None,
            "case_url": f"/api/v1/cases/{result.family_id}" if draw else None,
        }


def _sampling_view(mode: str, draw: FamilyDraw | None, reused: bool | None) -> dict:
    if draw is None:
        reason = "engineering runs never draw" if mode == "engineering" else f"no draw in {mode} mode"
        return {"drawn": False, "message": reason}
    origin = (
        f"reused the family's draw made for result {draw.result_id}" if reused else "drawn for this result"
    )
    decision = "sampled for a physical test" if draw.sampled else "not sampled"
    return {
        "drawn": True,
        "draw": draw.draw,
        "sampled": draw.sampled,
        "reused": reused,
        "draw_result_id": draw.result_id,
        "message": f"draw {draw.draw}: {decision} ({origin})",
        "record": draw.record,
        "signature": draw.signature,
    }


def report_xlsx(
    session_factory: sessionmaker[Session], settings: Settings, key: ServiceKey, result_id: str, principal: Principal
) -> bytes:
    """The result's report; a TA result's carries its family case (official values, De, verification
    factor) while the case follows it."""
    from app.reports.excel import write_report
    from app.services.cases import case_view_in

    with session_factory() as session:
        result = get_or_raise(session, Result, result_id, "result", principal)
        life_cycle = case_view_in(session, settings, key, result.family_id, principal) if result.draw_id else None
    if life_cycle is not None and life_cycle["result_id"] != result_id:
        life_cycle = None
    return write_report(result.document, life_cycle)


def job_view(session_factory: sessionmaker[Session], job_id: str, principal: Principal) -> dict:
    with session_factory() as session:
        job = get_or_raise(session, Job, job_id, "job", principal)
        has_result = job.status == "succeeded"
        return {
            "job_id": job.id,
            "submission_id": job.submission_id,
            "status": job.status,
            "stage": job.stage,
            "progress": job.progress,
            "attempts": job.attempts,
            "max_attempts": job.max_attempts,
            "worker": job.lease_owner,
            "error": job.error,
            "created_at": job.created_at.isoformat(),
            "started_at": _iso(job.started_at),
            "finished_at": _iso(job.finished_at),
            "heartbeat_at": _iso(job.heartbeat_at),
            "model_seconds": job.model_seconds,
            "job_url": f"/api/v1/jobs/{job.id}",
            "result_url": f"/api/v1/results/{job.id}" if has_result else None,
        }


def notification_view(
    session_factory: sessionmaker[Session], notification_id: str, principal: Principal
) -> dict:
    with session_factory() as session:
        notification = get_or_raise(session, NotificationRecord, notification_id, "notification", principal)
        delivery = session.scalars(
            select(OutboxDelivery).where(OutboxDelivery.notification_id == notification.id)
        ).first()
        return {
            "notification_id": notification.id,
            "record": notification.record,
            "record_sha256": notification.record_sha256,
            "delivery": {
                "status": delivery.status,
                "idempotency_key": delivery.idempotency_key,
                "attempts": delivery.attempts,
                "next_attempt_at": _iso(delivery.next_attempt_at) if delivery.status == "pending" else None,
                "last_attempt_at": _iso(delivery.last_attempt_at),
                "last_status_code": delivery.last_status_code,
                "last_error": delivery.last_error,
                "delivered_at": _iso(delivery.delivered_at),
            },
        }


def _iso(moment) -> str | None:
    return moment.isoformat() if moment is not None else None


__all__ = ["NotFound", "job_view", "notification_view", "record_result", "report_xlsx", "result_view"]
