"""The ledger on SQLite and PostgreSQL: an untouched database verifies; a result, its audit figures, a
draw or an EC record changed by SQL (bypassing the service) is reported by ``co2ta audit verify`` with the
entry's id; so are a changed or removed ledger entry; a correction is a new entry, never an update.
The results come from the real pipeline (``access_world``)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from access_world import world_of
from click.testing import CliRunner
from sqlalchemy import delete, func, select, text, update

from app.canonical import canonical_json
from app.cli import main as co2ta
from app.db.models import AuditFact, FamilyDraw, LedgerEntry, NotificationRecord, Result
from app.ta.ledger import CONTENT, _signed_fields, content_sha256
from app.ta.signing import load_or_create_key, sha256_hex


@pytest.fixture
def world(settings, session_factory):
    with world_of(settings, session_factory, tenants=("A",)) as world:
        yield world


@pytest.fixture
def environment(settings) -> dict:
    return {"CO2TA_DATABASE_URL": settings.database_url, "CO2TA_DATA_DIR": str(settings.data_dir)}


def audit(environment: dict, *arguments: str):
    """``co2ta audit …`` in this process (the click command itself)."""
    return CliRunner().invoke(co2ta, ["audit", *arguments], env=environment, catch_exceptions=False)


def entry_of(session_factory, kind: str, object_id: str) -> LedgerEntry:
    with session_factory() as session:
        return session.scalars(
            select(LedgerEntry).where(LedgerEntry.kind == kind, LedgerEntry.object_id == object_id)
        ).one()


def sql(session_factory, statement) -> None:
    with session_factory.begin() as session:
        session.execute(statement)


def test_untouched_verifies_tampering_is_reported_with_the_entry_id_corrections_append(world, environment):
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "audit", "verify"],
        env={**os.environ, **environment},
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert "ledger verified: 3 entries" in done.stdout  # the TA result, its new draw, its EC record

    session_factory = world.session_factory
    result_id = world.objects["A"]["result"]
    with session_factory() as session:
        result = session.get(Result, result_id)
        draw = session.get(FamilyDraw, result.draw_id)
        record = session.scalars(select(NotificationRecord).where(NotificationRecord.result_id == result_id)).one()
        facts = session.get(AuditFact, result_id)
        original = (dict(result.verdict), draw.draw, dict(record.record), facts.nedc_h_deviation_pct)
    # whatever the model concluded, the tampered verdict says the opposite
    tampered = {**original[0], "overall": "not_confirmed" if original[0]["overall"] == "confirmed" else "confirmed"}
    tampering = [
        ("result", result_id, update(Result).where(Result.id == result_id).values(verdict=tampered),
         update(Result).where(Result.id == result_id).values(verdict=original[0])),
        ("result", result_id, update(AuditFact).where(AuditFact.result_id == result_id).values(nedc_h_deviation_pct=0.5),
         update(AuditFact).where(AuditFact.result_id == result_id).values(nedc_h_deviation_pct=original[3])),
        ("draw", draw.id,  # the plain SQL an intruder with database access would type
         text("UPDATE family_draws SET draw = :draw WHERE id = :id").bindparams(draw=(original[1] + 1) % 100, id=draw.id),
         text("UPDATE family_draws SET draw = :draw WHERE id = :id").bindparams(draw=original[1], id=draw.id)),
        ("record", record.id,
         update(NotificationRecord).where(NotificationRecord.id == record.id).values(
             record={**original[2], "manufacturer": "XXX"}),
         update(NotificationRecord).where(NotificationRecord.id == record.id).values(record=original[2])),
    ]  # fmt: skip
    for kind, object_id, tamper, restore in tampering:
        sql(session_factory, tamper)
        outcome = audit(environment, "verify")
        entry = entry_of(session_factory, kind, object_id)
        assert outcome.exit_code == 1, outcome.output
        assert f"LEDGER MISMATCH at entry {entry.id} (sequence {entry.sequence}), {kind} {object_id}" in outcome.output
        assert "the stored row differs from the ledger" in outcome.output
        sql(session_factory, restore)
        assert audit(environment, "verify").exit_code == 0

    draw_entry = entry_of(session_factory, "draw", draw.id)
    sql(session_factory, update(LedgerEntry).where(LedgerEntry.id == draw_entry.id).values(reason="edited"))
    outcome = audit(environment, "verify")
    assert outcome.exit_code == 1
    assert f"LEDGER MISMATCH at entry {draw_entry.id} (sequence {draw_entry.sequence})" in outcome.output
    assert "the entry's own hash does not match its fields" in outcome.output
    sql(session_factory, update(LedgerEntry).where(LedgerEntry.id == draw_entry.id).values(reason=None))
    assert audit(environment, "verify").exit_code == 0

    with session_factory() as session:
        last = session.scalars(select(LedgerEntry).order_by(LedgerEntry.sequence.desc()).limit(1)).one()
        session.expunge(last)
    sql(session_factory, delete(LedgerEntry).where(LedgerEntry.id == last.id))
    outcome = audit(environment, "verify")
    assert outcome.exit_code == 1
    assert f"no entry, {last.kind} {last.object_id}: stored but not in the ledger" in outcome.output
    with session_factory.begin() as session:
        session.merge(last)
    assert audit(environment, "verify").exit_code == 0

    check_a_correction_is_a_new_signed_entry_and_the_chain_verifies_again(world, environment)


def check_a_correction_is_a_new_signed_entry_and_the_chain_verifies_again(world, environment):
    session_factory = world.session_factory
    result_id = world.objects["A"]["result"]
    entry = entry_of(session_factory, "result", result_id)
    with session_factory() as session:
        verdict = session.get(Result, result_id).verdict
        entries_before = session.scalar(select(func.count()).select_from(LedgerEntry))
    sql(session_factory, update(Result).where(Result.id == result_id).values(
        verdict={**verdict, "message": "corrected wording"}))  # fmt: skip
    assert audit(environment, "verify").exit_code == 1
    corrected = audit(environment, "correct", "result", result_id, "--reason", "verdict message reworded")
    assert corrected.exit_code == 0, corrected.output
    assert audit(environment, "verify").exit_code == 0
    with session_factory() as session:
        entries = session.scalars(select(LedgerEntry).order_by(LedgerEntry.sequence)).all()
    assert len(entries) == entries_before + 1
    unchanged = next(found for found in entries if found.id == entry.id)
    assert unchanged.entry_sha256 == entry.entry_sha256 and unchanged.content_sha256 == entry.content_sha256
    correction = entries[-1]
    assert correction.corrects_entry_id == entry.id and correction.reason == "verdict message reworded"
    assert correction.object_id == result_id and correction.content_sha256 != entry.content_sha256
    assert audit(environment, "correct", "result", result_id, "--reason", " ").exit_code != 0


def test_entries_hashed_in_content_form_1_verify_with_that_form_which_is_signed(world, environment, settings):
    """Entries written before migration 0004 hashed their content with ``canonical_json`` (form 1) and
    signed their fields without ``content_form``. The chain is rewritten that way here, with a result
    document holding a float the two forms spell differently, so that only the form-1 encoder matches."""
    session_factory = world.session_factory
    key = load_or_create_key(settings.resolved_signing_key_path)
    result_id = world.objects["A"]["result"]
    with session_factory.begin() as session:
        result = session.get(Result, result_id)
        result.document = {**result.document, "smallest_step": 1e-05}
    with session_factory.begin() as session:
        previous_sha256 = None
        for entry in session.scalars(select(LedgerEntry).order_by(LedgerEntry.sequence)):
            row = session.get(CONTENT[entry.kind][0], entry.object_id)
            entry.content_form = 1
            entry.content_sha256 = content_sha256(session, entry.kind, row, form=1)
            if entry.kind == "result":
                assert entry.content_sha256 != content_sha256(session, entry.kind, row, form=2)
            entry.previous_entry_sha256 = previous_sha256
            fields = _signed_fields(entry)
            assert "content_form" not in fields
            entry.signature = key.sign(canonical_json(fields))
            entry.entry_sha256 = previous_sha256 = sha256_hex(canonical_json({**fields, "signature": entry.signature}))
    assert audit(environment, "verify").exit_code == 0

    result_entry = entry_of(session_factory, "result", result_id)
    sql(session_factory, update(LedgerEntry).where(LedgerEntry.id == result_entry.id).values(content_form=2))
    outcome = audit(environment, "verify")
    assert outcome.exit_code == 1
    assert f"LEDGER MISMATCH at entry {result_entry.id}" in outcome.output
    assert "the signature does not verify" in outcome.output
    sql(session_factory, update(LedgerEntry).where(LedgerEntry.id == result_entry.id).values(content_form=1))
    assert audit(environment, "verify").exit_code == 0
    # a new result is appended in form 2 after the form-1 entries, and the mixed chain verifies
    assert audit(environment, "correct", "result", result_id, "--reason", "re-anchored").exit_code == 0
    with session_factory() as session:
        newest = session.scalars(select(LedgerEntry).order_by(LedgerEntry.sequence.desc()).limit(1)).one()
    assert newest.content_form == 2 and newest.corrects_entry_id == result_entry.id
    assert audit(environment, "verify").exit_code == 0
