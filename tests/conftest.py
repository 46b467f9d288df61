"""Settings and fixtures shared by the whole suite: hypothesis profiles, and a fresh migrated database
per test (SQLite, and PostgreSQL when ``CO2TA_TEST_POSTGRES_URL`` is set) with a session factory on it."""

import os

import pytest
from helpers.databases import fresh_database
from hypothesis import settings

from app.db.session import make_engine, make_session_factory

# CI replays a fixed set of examples so that a red run is reproducible (and a new bug is found by the
# developers' runs, which explore afresh each time).
settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("dev", print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

# The apps the tests build in process validate and store submissions in the API process (no submission
# processes to spawn for each of them); a started `co2ta serve` (helpers.processes.start_api, the
# end-to-end server) and tests/app/service/test_submission_pool.py use the processes, as the service does.
os.environ.setdefault("CO2TA_VALIDATION_PROCESSES", "0")


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def database_url(request, tmp_path):
    yield from fresh_database(request.param, tmp_path)


@pytest.fixture
def session_factory(database_url):
    engine = make_engine(database_url)
    yield make_session_factory(engine)
    engine.dispose()


def pytest_collection_modifyitems(items):
    """Slow tests first, otherwise in collection order: with the two test processes of
    ``scripts/test.sh`` (whole files each) the heavy files start at once and the quick ones fill in at
    the end, instead of one process running the last heavy file alone."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
