"""Writing results: one transaction with the job's completion, idempotent, draw once per family, chained
EC records with an outbox entry each."""

from __future__ import annotations

import pytest
from service_helpers import claimed_job, correlation_document, queued_job
from sqlalchemy import func, select

from app.db.models import FamilyDraw, Job, NotificationRecord, OutboxDelivery, Result
from app.jobs import queue
from app.security import SERVICE
from app.services.results import record_result, result_view
from app.ta.records import record_sha256, verify_record
from app.ta.signing import load_or_create_key


def count(session_factory, model) -> int:
    with session_factory() as session:
        return session.scalar(select(func.count()).select_from(model))


def test_a_ta_result_gets_verdict_draw_record_and_delivery_in_one_go(session_factory, settings):
    key = load_or_create_key(settings.resolved_signing_key_path)
    claimed = claimed_job(session_factory)
    result_id = record_result(session_factory, settings, key, claimed, correlation_document()).result_id
    view = result_view(session_factory, result_id, SERVICE)
    assert view["verdict"]["overall"] == "confirmed"
    assert view["deviation_pct"]["nedc_h"] == pytest.approx((121 / 120 - 1) * 100)
    assert view["sampling"]["drawn"] and view["sampling"]["reused"] is False
    with session_factory() as session:
        record = session.get(NotificationRecord, view["notification_id"])
        assert verify_record(record.record, key.public_key) == []
        assert record.record["manufacturer"] == "WMI" and record.record["sequence"] == 1
        delivery = session.scalars(select(OutboxDelivery)).one()
        assert delivery.idempotency_key == record.id and delivery.status == "pending"


def test_a_result_claims_the_workers_next_job_in_its_transaction(session_factory, settings):
    key = load_or_create_key(settings.resolved_signing_key_path)
    claimed = claimed_job(session_factory)
    waiting = queued_job(session_factory)
    recorded = record_result(
        session_factory, settings, key, claimed, correlation_document(), claim_next_for="worker-next"
    )
    assert recorded.next_job is not None and recorded.next_job.job_id == waiting
    assert recorded.next_job.attempt == 1
    with session_factory() as session:
        job = session.get(Job, waiting)
        assert (job.status, job.attempts, job.lease_owner) == ("running", 1, "worker-next")
        assert job.lease_token == recorded.next_job.lease_token
    # the last job: nothing left to claim
    assert record_result(
        session_factory, settings, key, recorded.next_job, correlation_document(), claim_next_for="worker-next"
    ).next_job is None


def test_a_refused_result_claims_no_next_job(session_factory, settings):
    key = load_or_create_key(settings.resolved_signing_key_path)
    claimed = claimed_job(session_factory)
    record_result(session_factory, settings, key, claimed, correlation_document())
    waiting = queued_job(session_factory)
    with pytest.raises(queue.LeaseLost):
        record_result(session_factory, settings, key, claimed, correlation_document(), claim_next_for="worker-next")
    with session_factory() as session:
        job = session.get(Job, waiting)
        assert (job.status, job.attempts, job.lease_owner) == ("queued", 0, None)


def test_writing_a_result_twice_is_refused_and_writes_nothing(session_factory, settings):
    key = load_or_create_key(settings.resolved_signing_key_path)
    claimed = claimed_job(session_factory)
    record_result(session_factory, settings, key, claimed, correlation_document())
    with pytest.raises(queue.LeaseLost):
        record_result(session_factory, settings, key, claimed, correlation_document())
    assert [
        count(session_factory, model) for model in (Result, FamilyDraw, NotificationRecord, OutboxDelivery)
    ] == [
        1,
        1,
        1,
        1,
    ]


def test_later_results_of_a_family_reuse_its_draw_and_extend_the_chain(session_factory, settings):
    key = load_or_create_key(settings.resolved_signing_key_path)
    first = record_result(
        session_factory, settings, key, claimed_job(session_factory), correlation_document()
    ).result_id
    tweaked = claimed_job(session_factory, raw=b'{"tweaked": true}')
    second = record_result(session_factory, settings, key, tweaked, correlation_document(predicted_h=130.0)).result_id
    first_view, second_view = result_view(session_factory, first, SERVICE), result_view(session_factory, second, SERVICE)
    assert second_view["sampling"]["reused"] is True
    assert second_view["sampling"]["draw"] == first_view["sampling"]["draw"]
    assert second_view["sampling"]["draw_result_id"] == first
    assert second_view["verdict"]["overall"] == "not_confirmed"
    with session_factory() as session:
        records = session.scalars(select(NotificationRecord).order_by(NotificationRecord.sequence)).all()
    assert [record.sequence for record in records] == [1, 2]
    assert (
        records[1].record["previous_record_sha256"]
        == record_sha256(records[0].record)
        == records[0].record_sha256
    )
    assert records[1].record["draw"]["reused"] is True


def test_engineering_and_declaration_results_never_draw(session_factory, settings):
    key = load_or_create_key(settings.resolved_signing_key_path)
    for mode in ("engineering", "declaration"):
        result_id = record_result(
            session_factory, settings, key, claimed_job(session_factory, mode=mode), correlation_document()
        ).result_id
        view = result_view(session_factory, result_id, SERVICE)
        assert view["sampling"]["drawn"] is False and view["notification_id"] is None
    assert count(session_factory, FamilyDraw) == 0


def test_a_quality_failure_is_recorded_in_the_signed_record(session_factory, settings):
    key = load_or_create_key(settings.resolved_signing_key_path)
    claimed = claimed_job(session_factory)
    result_id = record_result(
        session_factory,
        settings,
        key,
        claimed,
        correlation_document(failures=["WLTP-H CO2 self-check off by 6 %"]),
    ).result_id
    view = result_view(session_factory, result_id, SERVICE)
    assert view["verdict"]["overall"] == "model_quality_failed"
    with session_factory() as session:
        record = session.get(NotificationRecord, view["notification_id"]).record
    assert record["verdict"]["flags"] == ["model_quality_failed"]


def test_documents_are_stored_as_plain_json():
    import numpy as np

    from app.canonical import PlainJSON
    from app.services.results import plain_json

    document = {"a": np.float64(1.5), "b": [float("nan"), np.int64(2)], "c": {"d": float("inf")}, "e": "x"}
    assert plain_json(document) == {"a": 1.5, "b": [None, 2], "c": {"d": None}, "e": "x"}
    already_plain = {"b": [1.0, 2.0], "a": "NaN is a word here"}
    assert plain_json(already_plain) == already_plain
    assert plain_json(already_plain).canonical == b'{"a":"NaN is a word here","b":[1.0,2.0]}'
    assert plain_json(document).canonical == b'{"a":1.5,"b":[null,2],"c":{"d":null},"e":"x"}'
    correlated = PlainJSON({"b": [1, 2.5], "a": None})  # what a correlation returns: kept as it is
    assert plain_json(correlated) == correlated and plain_json(correlated).canonical == b'{"a":null,"b":[1,2.5]}'


def test_a_result_answer_and_a_record_both_verify_offline(session_factory, settings):
    from app.services.verification import verify_document

    key = load_or_create_key(settings.resolved_signing_key_path)
    result_id = record_result(
        session_factory, settings, key, claimed_job(session_factory), correlation_document()
    ).result_id
    view = result_view(session_factory, result_id, SERVICE)
    problems, checked = verify_document(view, key.public_key)
    assert problems == [] and "draw of family" in checked
    from app.services.results import notification_view

    problems, checked = verify_document(
        notification_view(session_factory, view["notification_id"], SERVICE), key.public_key
    )
    assert problems == [] and checked.startswith("EC record")
    view["sampling"]["sampled"] = not view["sampling"]["sampled"]
    assert verify_document(view, key.public_key)[0]
