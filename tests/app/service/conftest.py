"""Databases for the service tests: a fresh SQLite file, and a fresh schema on the test PostgreSQL.

PostgreSQL tests read ``CO2TA_TEST_POSTGRES_URL``; they are skipped only when it is unset, and fail
when it is set but the server cannot be reached.
"""

from __future__ import annotations

import os
import uuid
from urllib.parse import quote

import pytest
from sqlalchemy import create_engine, text

from app.config import Settings
from app.db.session import make_engine, make_session_factory, upgrade

POSTGRES_URL_VARIABLE = "CO2TA_TEST_POSTGRES_URL"


def postgres_schema_url(base_url: str, schema: str) -> str:
    separator = "&" if "?" in base_url else "?"
    return f"{base_url}{separator}options={quote(f'-csearch_path={schema}')}"


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def database_url(request, tmp_path):
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path / 'co2ta.sqlite3'}"
        upgrade(url)
        yield url
        return
    base_url = os.environ.get(POSTGRES_URL_VARIABLE)
    if not base_url:
        pytest.skip(f"{POSTGRES_URL_VARIABLE} is not set")
    schema = f"co2ta_test_{uuid.uuid4().hex[:12]}"
    admin = create_engine(base_url)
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


@pytest.fixture
def settings(database_url, tmp_path) -> Settings:
    return Settings(
        data_dir=tmp_path / "data",
        database_url=database_url,
        lease_seconds=2.0,
        heartbeat_seconds=0.5,
        poll_interval_seconds=0.05,
        retry_backoff_seconds=0.2,
        max_attempts=3,
    )


@pytest.fixture
def session_factory(settings):
    engine = make_engine(settings.resolved_database_url)
    yield make_session_factory(engine)
    engine.dispose()
