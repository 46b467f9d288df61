"""A migrated SQLite service with organisations and keys, served in-process through the ASGI app."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.db.session import make_engine, make_session_factory, upgrade
from app.main import create_app
from app.services.access import create_key, create_organisation

DEMO_WMI = "AAA"  # the demo workbook's family id is IP-10-AAA-2017-0000


@pytest.fixture
def settings(tmp_path) -> Settings:
    url = f"sqlite:///{tmp_path / 'co2ta.sqlite3'}"
    upgrade(url)
    return Settings(data_dir=tmp_path / "data", database_url=url)


@pytest.fixture
def keys(settings) -> dict[str, str]:
    """One key per role: authority (overseeing the demo's manufacturer), manufacturer, auditor, admin,
    and a second manufacturer that oversees nothing of the demo's."""
    engine = make_engine(settings.resolved_database_url)
    session_factory = make_session_factory(engine)
    create_organisation(session_factory, "Type-Approval Authority", "authority")
    create_organisation(
        session_factory, "Demo Motors", "manufacturer", (DEMO_WMI,), ("Type-Approval Authority",)
    )
    create_organisation(session_factory, "Other Motors", "manufacturer", ("OTH",))
    create_organisation(session_factory, "European Commission", "commission")
    created = {
        "authority": create_key(session_factory, "Type-Approval Authority", "authority").key,
        "manufacturer": create_key(session_factory, "Demo Motors", "manufacturer").key,
        "other_manufacturer": create_key(session_factory, "Other Motors", "manufacturer").key,
        "auditor": create_key(session_factory, "European Commission", "auditor").key,
        "admin": create_key(session_factory, "European Commission", "admin").key,
    }
    engine.dispose()
    return created


@pytest.fixture
def client(settings, keys):
    with TestClient(create_app(settings), follow_redirects=False) as test_client:
        yield test_client

