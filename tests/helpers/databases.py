"""Fresh migrated databases for a test: a SQLite file, or a schema of its own on the test PostgreSQL.

PostgreSQL tests read ``CO2TA_TEST_POSTGRES_URL``; they are skipped only when it is unset, and fail
when it is set but the server cannot be reached.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import quote

import pytest
from sqlalchemy import create_engine, text

from app.db.session import upgrade

POSTGRES_URL_VARIABLE = "CO2TA_TEST_POSTGRES_URL"


def postgres_base_url() -> str:
    base_url = os.environ.get(POSTGRES_URL_VARIABLE)
    if not base_url:
        pytest.skip(f"{POSTGRES_URL_VARIABLE} is not set")
    return base_url


def postgres_schema_url(base_url: str, schema: str) -> str:
    separator = "&" if "?" in base_url else "?"
    return f"{base_url}{separator}options={quote(f'-csearch_path={schema}')}"


def fresh_database(kind: str, tmp_path: Path) -> Iterator[str]:
    """A migrated database URL (``kind`` sqlite or postgresql); a generator, so that the PostgreSQL
    schema is dropped afterwards."""
    if kind == "sqlite":
        url = f"sqlite:///{tmp_path / 'co2ta.sqlite3'}"
        upgrade(url)
        yield url
        return
    base_url = postgres_base_url()
    schema = f"co2ta_test_{uuid.uuid4().hex[:12]}"
    # pre-ping: the schema is dropped even after a test restarted the server under this engine
    admin = create_engine(base_url, pool_pre_ping=True)
    with admin.begin() as connection:
        connection.execute(text(f'CREATE SCHEMA "{schema}"'))
    try:
        url = postgres_schema_url(base_url, schema)
        upgrade(url)
        yield url
    finally:
        with admin.begin() as connection:
            connection.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()
