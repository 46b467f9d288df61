"""Outbox delivery to a real HTTP receiver on loopback: idempotency key, backoff, once per key."""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import httpx
import pytest
from service_helpers import claimed_job, correlation_document

from app.db.models import OutboxDelivery
from app.security import SERVICE
from app.services.results import notification_view, record_result
from app.ta import outbox
from app.ta.signing import load_or_create_key


class Receiver(ThreadingHTTPServer):
    """Answers 503 to the first ``failures`` requests, then 201; remembers every request."""

    def __init__(self, failures: int):
        self.failures = failures
        self.requests: list[tuple[str, dict]] = []
        super().__init__(("127.0.0.1", 0), _Handler)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}/records"


class _Handler(BaseHTTPRequestHandler):
    def do_POST(self):
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        self.server.requests.append((self.headers.get("Idempotency-Key"), body))
        status = 503 if len(self.server.requests) <= self.server.failures else 201
        self.send_response(status)
        self.send_header("Content-Length", "0")
        self.end_headers()

    def log_message(self, *_args):
        pass


@pytest.fixture
def receiver():
    server = Receiver(failures=2)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield server
    server.shutdown()


def test_a_record_is_retried_with_backoff_and_delivered_once(session_factory, settings, receiver):
    settings = settings.model_copy(update={"notify_url": receiver.url, "notify_backoff_seconds": 0.2})
    key = load_or_create_key(settings.resolved_signing_key_path)
    record_result(session_factory, settings, key, claimed_job(session_factory), correlation_document())
    with httpx.Client() as client:
        assert outbox.deliver_next(session_factory, settings, client)
        assert not outbox.deliver_next(session_factory, settings, client)  # backing off
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            outbox.deliver_next(session_factory, settings, client)
            with session_factory() as session:
                delivery = session.query(OutboxDelivery).one()
            if delivery.status == "delivered":
                break
            time.sleep(0.05)
        for _ in range(3):
            assert not outbox.deliver_next(session_factory, settings, client)
    keys = [key for key, _ in receiver.requests]
    assert len(keys) == 3 and len(set(keys)) == 1
    view = notification_view(session_factory, delivery.notification_id, SERVICE)
    assert keys[0] == view["delivery"]["idempotency_key"] == view["notification_id"]
    assert receiver.requests[-1][1] == view["record"]
    assert view["delivery"]["status"] == "delivered" and view["delivery"]["attempts"] == 3
    assert view["delivery"]["last_status_code"] == 201


def test_an_unreachable_receiver_is_recorded_and_retried_later(session_factory, settings):
    settings = settings.model_copy(
        update={"notify_url": "http://127.0.0.1:9/records", "notify_backoff_seconds": 60}
    )
    key = load_or_create_key(settings.resolved_signing_key_path)
    record_result(session_factory, settings, key, claimed_job(session_factory), correlation_document())
    with httpx.Client() as client:
        assert outbox.deliver_next(session_factory, settings, client)
        assert not outbox.deliver_next(session_factory, settings, client)
    with session_factory() as session:
        delivery = session.query(OutboxDelivery).one()
    assert delivery.status == "pending" and delivery.attempts == 1 and "ConnectError" in delivery.last_error
