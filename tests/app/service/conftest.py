"""Service settings with fast leases and retries on the test's fresh database (``database_url`` and
``session_factory`` come from tests/conftest.py)."""

from __future__ import annotations

import pytest

from app.config import Settings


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
