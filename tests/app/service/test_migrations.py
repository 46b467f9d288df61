"""The migrations build exactly the tables the models describe, on SQLite and PostgreSQL."""

from __future__ import annotations

import pytest
from alembic import command
from sqlalchemy import text

from app.db.session import alembic_config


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
