"""The tables. One row per submission, job, result, family draw, EC record and outbox delivery.

Times are stored as UTC; ids are UUID strings so that they can be handed out before a commit and are
the same on SQLite and PostgreSQL.
"""

from __future__ import annotations

import uuid
from datetime import UTC, datetime

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    TypeDecorator,
    text,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column


def utc_now() -> datetime:
    return datetime.now(UTC)


def new_id() -> str:
    return str(uuid.uuid4())


class UTCDateTime(TypeDecorator):
    """A timezone-aware UTC datetime on every backend (SQLite keeps no zone, so it is re-attached)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect):
        if value is not None and value.tzinfo is None:
            raise ValueError("naive datetime given; use UTC-aware datetimes")
        return value.astimezone(UTC) if value is not None else None

    def process_result_value(self, value: datetime | None, dialect):
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


class Base(DeclarativeBase):
    pass


class Submission(Base):
    """An accepted input: the bytes exactly as received, their canonical JSON form and its SHA-256."""

    __tablename__ = "submissions"

    id: Mapped[str] = mapped_column(String(36), primary_key=True, default=new_id)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utc_now)
    mode: Mapped[str] = mapped_column(String(16))
    family_id: Mapped[str | None] = mapped_column(String(200), index=True)
    manufacturer: Mapped[str | None] = mapped_column(String(200))
    source_format: Mapped[str] = mapped_column(String(32))
    filename: Mapped[str | None] = mapped_column(String(255))
    content_type: Mapped[str | None] = mapped_column(String(255))
    input_sha256: Mapped[str] = mapped_column(String(64), index=True)  # of raw_input, as received
    canonical_sha256: Mapped[str] = mapped_column(String(64))
    warnings: Mapped[list] = mapped_column(JSON, default=list)
    # Tenancy (app.security): the manufacturer organisation the input is for, who submitted it, with which key.
    manufacturer_org_id: Mapped[str | None] = mapped_column(ForeignKey("organisations.id"), index=True)
    submitted_by_org_id: Mapped[str | None] = mapped_column(ForeignKey("organisations.id"))
    submitted_by_key_id: Mapped[str | None] = mapped_column(String(32))
    # The two copies of the input (~450 kB each) are loaded only when read: looking a submission up (as
    # every result write and result view does) needs neither. On SQLite they are the row's last columns
    # (migration 0007), so that reading the others does not walk their overflow pages.
    canonical_json: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)
    raw_input: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)


# ``info`` key of a schema object that exists on one database kind only (the migrations create it there)
ONLY_ON = "co2ta_only_on"
# The jobs a claim looks at, as SQL with its values written out: a planner uses a partial index only for
# a query whose condition implies the index's, which a bound parameter never does.
OPEN_JOBS = "status IN ('queued', 'running')"


class Job(Base):
    """One queued correlation; this table is the queue (states queued → running → succeeded | failed).

    On PostgreSQL ``ix_jobs_open`` holds only the open jobs, in the order claims take them, and a claim
    walks it to the first claimable one. Through ``ix_jobs_claimable`` a claim read every open job and
    every index entry PostgreSQL keeps for a superseded version of a job until a vacuum (920 of them
    after 1 000 jobs, each checked against its row: 30 pages read where it now reads 3), and the plan
    PostgreSQL may keep for a prepared claim, made for any parameters, read the whole table. SQLite
    keeps no superseded versions, and its planner stays with ``ix_jobs_claimable``."""

    __tablename__ = "jobs"
    __table_args__ = (
        Index("ix_jobs_claimable", "status", "available_at"),
        Index("ix_jobs_open", "available_at", postgresql_where=text(OPEN_JOBS), info={ONLY_ON: "postgresql"}),
    )

    id: Mapped[str] = mapped_column(String(36), primary_key=True, default=new_id)
    submission_id: Mapped[str] = mapped_column(ForeignKey("submissions.id"), unique=True)
    status: Mapped[str] = mapped_column(String(16), default="queued")
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utc_now)
    available_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utc_now)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer)
    lease_token: Mapped[str | None] = mapped_column(String(36))
    lease_owner: Mapped[str | None] = mapped_column(String(200))  # holds, or last held, the job
    lease_expires_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    heartbeat_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    # wall time (s) of the model computation of the attempt that succeeded: the rest of a job's time in
    # its worker (claim, reading the input, writing the result) is the service's overhead
    model_seconds: Mapped[float | None] = mapped_column(Float)
    stage: Mapped[str] = mapped_column(String(32), default="queued")
    error: Mapped[str | None] = mapped_column(Text)


class Result(Base):
    """A job's outcome; its primary key is the job id, which makes writing it idempotent."""

    __tablename__ = "results"

    id: Mapped[str] = mapped_column(ForeignKey("jobs.id"), primary_key=True)
    submission_id: Mapped[str] = mapped_column(ForeignKey("submissions.id"))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utc_now)
    family_id: Mapped[str | None] = mapped_column(String(200))
    document: Mapped[dict] = mapped_column(JSON)
    verdict: Mapped[dict] = mapped_column(JSON)
    policy_version: Mapped[str] = mapped_column(String(32))
    draw_id: Mapped[str | None] = mapped_column(ForeignKey("family_draws.id"))
    draw_reused: Mapped[bool | None] = mapped_column(Boolean)


class FamilyDraw(Base):
    """The one random-sampling draw of a vehicle family, signed so that anyone can recompute it."""

    __tablename__ = "family_draws"

    id: Mapped[str] = mapped_column(String(36), primary_key=True, default=new_id)
    family_id: Mapped[str] = mapped_column(String(200), unique=True)
    result_id: Mapped[str] = mapped_column(String(36))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utc_now)
    record: Mapped[dict] = mapped_column(JSON)
    signature: Mapped[str] = mapped_column(String(128))
    draw: Mapped[int] = mapped_column(Integer)
    sampled: Mapped[bool] = mapped_column(Boolean)


class NotificationRecord(Base):
    """A signed EC notification record; ``sequence`` orders the hash chain of records."""

    __tablename__ = "notification_records"

    id: Mapped[str] = mapped_column(String(36), primary_key=True, default=new_id)
    sequence: Mapped[int] = mapped_column(Integer, unique=True)
    result_id: Mapped[str] = mapped_column(ForeignKey("results.id"), unique=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utc_now)
    record: Mapped[dict] = mapped_column(JSON)
    record_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    previous_sha256: Mapped[str | None] = mapped_column(String(64), unique=True)


class OutboxDelivery(Base):
    """Delivery of one EC record to the notification receiver, under one idempotency key."""

    __tablename__ = "outbox_deliveries"
    __table_args__ = (Index("ix_outbox_due", "status", "next_attempt_at"),)

    id: Mapped[str] = mapped_column(String(36), primary_key=True, default=new_id)
    notification_id: Mapped[str] = mapped_column(ForeignKey("notification_records.id"), unique=True)
    idempotency_key: Mapped[str] = mapped_column(String(64), unique=True)
    status: Mapped[str] = mapped_column(String(16), default="pending")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    next_attempt_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utc_now)
    last_attempt_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    last_status_code: Mapped[int | None] = mapped_column(Integer)
    last_error: Mapped[str | None] = mapped_column(Text)
    delivered_at: Mapped[datetime | None] = mapped_column(UTCDateTime)


class Organisation(Base):
    """A manufacturer, a type-approval authority (or technical service), or the Commission."""

    __tablename__ = "organisations"

    id: Mapped[str] = mapped_column(String(36), primary_key=True, default=new_id)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    kind: Mapped[str] = mapped_column(String(16))  # manufacturer | authority | commission
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utc_now)


class ManufacturerWmi(Base):
    """A World Manufacturer Identifier (third part of a family id) and the manufacturer that owns it."""

    __tablename__ = "manufacturer_wmis"

    wmi: Mapped[str] = mapped_column(String(8), primary_key=True)
    organisation_id: Mapped[str] = mapped_column(ForeignKey("organisations.id"), index=True)


class Oversight(Base):
    """An authority oversees (submits for and reads the data of) a manufacturer."""

    __tablename__ = "oversight"

    authority_id: Mapped[str] = mapped_column(ForeignKey("organisations.id"), primary_key=True)
    manufacturer_id: Mapped[str] = mapped_column(ForeignKey("organisations.id"), primary_key=True)


class ApiKey(Base):
    """An API key: only the SHA-256 of the secret is stored; ``key_id`` is the public part of the key."""

    __tablename__ = "api_keys"

    key_id: Mapped[str] = mapped_column(String(32), primary_key=True)
    key_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    organisation_id: Mapped[str] = mapped_column(ForeignKey("organisations.id"), index=True)
    role: Mapped[str] = mapped_column(String(16))
    label: Mapped[str | None] = mapped_column(String(200))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utc_now)
    expires_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    revoked_at: Mapped[datetime | None] = mapped_column(UTCDateTime)


class SubmissionBucket(Base):
    """The submission rate limit's token bucket of one API key (``app.security.take_submission_token``)."""

    __tablename__ = "submission_buckets"

    key_id: Mapped[str] = mapped_column(String(32), primary_key=True)
    tokens: Mapped[float] = mapped_column(Float)
    refilled_at_s: Mapped[float] = mapped_column(Float)  # seconds since the epoch


class AccessLogEntry(Base):
    """Who read or exported what, and when."""

    __tablename__ = "access_log"
    __table_args__ = (Index("ix_access_log_at", "at"),)

    id: Mapped[str] = mapped_column(String(36), primary_key=True, default=new_id)
    at: Mapped[datetime] = mapped_column(UTCDateTime, default=utc_now)
    key_id: Mapped[str] = mapped_column(String(32))
    organisation_id: Mapped[str] = mapped_column(String(36))
    role: Mapped[str] = mapped_column(String(16))
    action: Mapped[str] = mapped_column(String(16))  # read | export | submit
    object_kind: Mapped[str] = mapped_column(String(32))
    object_id: Mapped[str | None] = mapped_column(String(36))
    detail: Mapped[dict] = mapped_column(JSON, default=dict)


class LedgerEntry(Base):
    """One entry of the tamper-evident hash chain over results, draws and EC records (``app.ta.ledger``)."""

    __tablename__ = "ledger_entries"

    id: Mapped[str] = mapped_column(String(36), primary_key=True, default=new_id)
    sequence: Mapped[int] = mapped_column(Integer, unique=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utc_now)
    kind: Mapped[str] = mapped_column(String(16))  # result | draw | record
    object_id: Mapped[str] = mapped_column(String(36), index=True)
    content_sha256: Mapped[str] = mapped_column(String(64))
    content_form: Mapped[int] = mapped_column(Integer, server_default="1")  # app.ta.ledger.CONTENT_FORMS
    corrects_entry_id: Mapped[str | None] = mapped_column(String(36))
    reason: Mapped[str | None] = mapped_column(Text)
    previous_entry_sha256: Mapped[str | None] = mapped_column(String(64), unique=True)
    entry_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    key_id: Mapped[str] = mapped_column(String(16))
    signature: Mapped[str] = mapped_column(String(128))


class AuditFact(Base):
    """The figures of one result the audit queries filter and aggregate on, written with the result."""

    __tablename__ = "audit_facts"

    result_id: Mapped[str] = mapped_column(ForeignKey("results.id"), primary_key=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, index=True)
    mode: Mapped[str] = mapped_column(String(16))
    family_id: Mapped[str | None] = mapped_column(String(200))
    manufacturer_org_id: Mapped[str | None] = mapped_column(String(36), index=True)
    fuel_type: Mapped[str | None] = mapped_column(String(32))
    gearbox_type: Mapped[str | None] = mapped_column(String(16))
    model_version: Mapped[str | None] = mapped_column(String(64))
    verdict: Mapped[str] = mapped_column(String(32))
    sampled: Mapped[bool | None] = mapped_column(Boolean)
    nedc_h_declared_g_km: Mapped[float | None] = mapped_column(Float)
    nedc_h_predicted_g_km: Mapped[float | None] = mapped_column(Float)
    nedc_h_deviation_pct: Mapped[float | None] = mapped_column(Float)
    nedc_l_declared_g_km: Mapped[float | None] = mapped_column(Float)
    nedc_l_predicted_g_km: Mapped[float | None] = mapped_column(Float)
    nedc_l_deviation_pct: Mapped[float | None] = mapped_column(Float)


class CaseRecord(Base):
    """A signed record of one life-cycle step of a family case (``app.ta.lifecycle``), after its EC
    record: chained to the family's previous record (``previous_sha256``, unique: the chain never forks)
    and pointing to its first EC record, which never changes."""

    __tablename__ = "case_records"
    __table_args__ = (Index("ux_case_records_family_sequence", "family_id", "sequence", unique=True),)

    id: Mapped[str] = mapped_column(String(36), primary_key=True, default=new_id)
    family_id: Mapped[str] = mapped_column(String(200))
    sequence: Mapped[int] = mapped_column(Integer)  # in the family's time line, its EC records included
    step: Mapped[str] = mapped_column(String(32))
    state: Mapped[str] = mapped_column(String(32))
    result_id: Mapped[str] = mapped_column(ForeignKey("results.id"), index=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utc_now)
    actor_org_id: Mapped[str] = mapped_column(String(36))
    actor_key_id: Mapped[str] = mapped_column(String(32))
    record: Mapped[dict] = mapped_column(JSON)
    record_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    previous_sha256: Mapped[str] = mapped_column(String(64), unique=True)


class PhysicalTest(Base):
    """A physical NEDC test of one vehicle (H or L) of a family, with its test report file. A vehicle has
    one test; a correction is a new revision naming the test it corrects and why."""

    __tablename__ = "physical_tests"
    __table_args__ = (Index("ux_physical_tests_vehicle_revision", "family_id", "vehicle", "revision", unique=True),)

    id: Mapped[str] = mapped_column(String(36), primary_key=True, default=new_id)
    family_id: Mapped[str] = mapped_column(String(200))
    vehicle: Mapped[str] = mapped_column(String(1))
    revision: Mapped[int] = mapped_column(Integer)
    corrects_test_id: Mapped[str | None] = mapped_column(String(36))
    reason: Mapped[str | None] = mapped_column(Text)
    result_id: Mapped[str] = mapped_column(ForeignKey("results.id"), index=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utc_now)
    co2_g_km: Mapped[float] = mapped_column(Float)
    udc_g_km: Mapped[float] = mapped_column(Float)
    eudc_g_km: Mapped[float] = mapped_column(Float)
    laboratory: Mapped[str] = mapped_column(String(200))
    test_reference: Mapped[str] = mapped_column(String(200))
    test_date: Mapped[str] = mapped_column(String(10))  # ISO 8601 date
    far_from_prediction_confirmed: Mapped[bool] = mapped_column(Boolean)
    recorded_by_org_id: Mapped[str] = mapped_column(String(36))
    recorded_by_key_id: Mapped[str] = mapped_column(String(32))
    report_filename: Mapped[str] = mapped_column(String(255))
    report_media_type: Mapped[str] = mapped_column(String(100))
    report_sha256: Mapped[str] = mapped_column(String(64))
    report: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)
