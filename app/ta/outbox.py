"""Delivers EC records to the notification receiver (``CO2TA_NOTIFY_URL``) from the outbox table.

Each record is POSTed as JSON with the header ``Idempotency-Key: <record id>``. A delivery is claimed
before it is sent (its next attempt time is pushed past the request timeout), so only one process sends
it at a time; a delivered entry is never sent again. Failures are retried with exponential backoff
(doubling from ``notify_backoff_seconds`` up to ``notify_max_backoff_seconds``). Because the outbox
lives in the database, pending deliveries survive restarts; if a process dies after the receiver
accepted a record but before the success was written, the record is re-sent under the same key, which
the receiver uses to recognise it.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import timedelta

import httpx
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.db.models import NotificationRecord, OutboxDelivery, utc_now
from app.db.session import claim_first

PENDING, DELIVERED = "pending", "delivered"
_CLAIM_MARGIN_SECONDS = 30.0


@dataclass(frozen=True)
class ClaimedDelivery:
    delivery_id: str
    idempotency_key: str
    attempt: int
    record: dict


def deliver_next(session_factory: sessionmaker[Session], settings: Settings, client: httpx.Client) -> bool:
    """Attempts the oldest due delivery; returns False when nothing was due."""
    claimed = _claim(session_factory, settings)
    if claimed is None:
        return False
    try:
        response = client.post(
            settings.notify_url,
            json=claimed.record,
            headers={"Idempotency-Key": claimed.idempotency_key},
            timeout=settings.notify_timeout_seconds,
        )
    except httpx.HTTPError as error:
        _record_attempt(session_factory, settings, claimed, None, f"{type(error).__name__}: {error}")
        return True
    problem = None if response.is_success else f"receiver answered HTTP {response.status_code}"
    _record_attempt(session_factory, settings, claimed, response.status_code, problem)
    return True


def _claim(session_factory: sessionmaker[Session], settings: Settings) -> ClaimedDelivery | None:
    with session_factory.begin() as session:
        now = utc_now()
        statement = (
            select(OutboxDelivery)
            .where(OutboxDelivery.status == PENDING, OutboxDelivery.next_attempt_at <= now)
            .order_by(OutboxDelivery.next_attempt_at)
        )
        claimed = claim_first(session, statement)
        if claimed is None:
            return None
        delivery = claimed.OutboxDelivery
        delivery.attempts += 1
        delivery.last_attempt_at = now
        delivery.next_attempt_at = now + timedelta(
            seconds=settings.notify_timeout_seconds + _CLAIM_MARGIN_SECONDS
        )
        record = session.get(NotificationRecord, delivery.notification_id).record
        return ClaimedDelivery(delivery.id, delivery.idempotency_key, delivery.attempts, record)


def _record_attempt(
    session_factory: sessionmaker[Session],
    settings: Settings,
    claimed: ClaimedDelivery,
    status_code: int | None,
    problem: str | None,
) -> None:
    with session_factory.begin() as session:
        delivery = session.get(OutboxDelivery, claimed.delivery_id)
        now = utc_now()
        delivery.last_status_code = status_code
        if problem is None:
            delivery.status, delivery.delivered_at, delivery.last_error = DELIVERED, now, None
            return
        delay = min(
            settings.notify_backoff_seconds * 2 ** (claimed.attempt - 1), settings.notify_max_backoff_seconds
        )
        delivery.last_error = problem
        delivery.next_attempt_at = now + timedelta(seconds=delay)
