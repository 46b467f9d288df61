"""The migrations build exactly the tables the models describe, on SQLite and PostgreSQL."""

from __future__ import annotations

import pytest
from alembic import command
from sqlalchemy import text

from app.db.session import alembic_config, make_engine


def test_the_migrated_schema_matches_the_models(database_url):
    command.check(alembic_config(database_url))  # raises when autogenerate would find a difference


def test_postgresql_compresses_the_large_columns_with_lz4(database_url, session_factory):
    """A submission's two input copies and a result's document: lz4, whose speed is most of a
    submission's time on the server (see migration 0003)."""
    if not database_url.startswith("postgresql"):
        pytest.skip("a PostgreSQL storage setting")
    with session_factory() as session:
        methods = dict(
            session.execute(
                text(
                    "SELECT c.relname || '.' || a.attname, a.attcompression FROM pg_attribute a "
                    "JOIN pg_class c ON c.oid = a.attrelid "
                    "WHERE c.relname IN ('submissions', 'results') "
                    "AND a.attname IN ('raw_input', 'canonical_json', 'document')"
                )
            ).all()
        )
    assert methods == {
        "submissions.raw_input": "l",
        "submissions.canonical_json": "l",
        "results.document": "l",
    }


def test_sqlite_keeps_the_input_copies_last_and_moves_stored_ones_intact(tmp_path):
    """Migration 0007 on a database holding a submission with its job (a foreign key to it): the row
    keeps every value, and the two large columns are the row's last, the canonical form first."""
    url = f"sqlite:///{tmp_path / 'old.sqlite3'}"
    command.upgrade(alembic_config(url), "0006")
    engine = make_engine(url)
    stored = {"id": "s-1", "raw": b"\x00raw bytes" * 50_000, "canonical": b'{"case":1}' * 50_000}
    with engine.begin() as connection:
        connection.execute(
            text(
                "INSERT INTO submissions (id, created_at, mode, source_format, raw_input, input_sha256, "
                "canonical_json, canonical_sha256, warnings) VALUES (:id, '2026-12-01 10:00:00', 'ta', "
                "'json', :raw, 'a', :canonical, 'b', '[]')"
            ),
            stored,
        )
        connection.execute(
            text(
                "INSERT INTO jobs (id, submission_id, status, created_at, available_at, attempts, "
                "max_attempts, progress, stage) VALUES ('j-1', 's-1', 'queued', '2026-12-01 10:00:00', "
                "'2026-12-01 10:00:00', 0, 3, 0, 'queued')"
            )
        )
    command.upgrade(alembic_config(url), "head")
    with engine.connect() as connection:
        columns = [row[1] for row in connection.execute(text("PRAGMA table_info(submissions)"))]
        row = connection.execute(text("SELECT * FROM submissions")).mappings().one()
        job_submission = connection.execute(text("SELECT submission_id FROM jobs")).scalar_one()
    engine.dispose()
    assert columns[-2:] == ["canonical_json", "raw_input"]
    assert (row["raw_input"], row["canonical_json"]) == (stored["raw"], stored["canonical"])
    assert (row["id"], row["mode"], row["input_sha256"], row["canonical_sha256"]) == ("s-1", "ta", "a", "b")
    assert job_submission == "s-1"
