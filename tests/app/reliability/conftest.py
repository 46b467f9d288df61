"""Databases for the reliability tests: a fresh SQLite file, or a fresh schema on the test PostgreSQL
(``CO2TA_TEST_POSTGRES_URL``; skipped when unset, failing when set but unreachable)."""

from __future__ import annotations

import os
import uuid
from urllib.parse import quote

import pytest
from sqlalchemy import create_engine, text

from app.db.session import make_engine, make_session_factory, upgrade

POSTGRES_URL_VARIABLE = "CO2TA_TEST_POSTGRES_URL"


def postgres_base_url() -> str:
    base_url = os.environ.get(POSTGRES_URL_VARIABLE)
    if not base_url:
        pytest.skip(f"{POSTGRES_URL_VARIABLE} is not set")
    return base_url


def fresh_database(kind: str, tmp_path):
    """A migrated database URL; a generator so that the PostgreSQL schema is dropped afterwards."""
    if kind == "sqlite":
        url = f"sqlite:///{tmp_path / 'co2ta.sqlite3'}"
        upgrade(url)
        yield url
        return
    base_url = postgres_base_url()
    schema = f"co2ta_reliability_{uuid.uuid4().hex[:12]}"
    admin = create_engine(base_url, pool_pre_ping=True)
    with admin.begin() as connection:
        connection.execute(text(f'CREATE SCHEMA "{schema}"'))
    try:
        separator = "&" if "?" in base_url else "?"
        url = f"{base_url}{separator}options={quote(f'-csearch_path={schema}')}"
        upgrade(url)
        yield url
    finally:
        with admin.begin() as connection:
            connection.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def database_url(request, tmp_path):
    yield from fresh_database(request.param, tmp_path)


@pytest.fixture
def session_factory(database_url):
    engine = make_engine(database_url)
    yield make_session_factory(engine)
    engine.dispose()
