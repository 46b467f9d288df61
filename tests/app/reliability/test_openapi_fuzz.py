"""Schemathesis against the app's own OpenAPI schema: requests generated from it (positive) and requests
that break it (negative) never get a 5xx, whether sent with a manufacturer key or an admin key.

Every operation of the schema is exercised through the ASGI app on a real SQLite database.
``CO2TA_SCHEMATHESIS_EXAMPLES`` bounds the examples per operation and mode (CI default 25, about
half a minute in all)."""

from __future__ import annotations

import os

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable
from reliability_helpers import manufacturer_headers
from schemathesis.generation import GenerationMode

from app.config import Settings
from app.db.session import upgrade
from app.main import create_app
from app.services.access import create_key, create_organisation

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]
EXAMPLES = int(os.environ.get("CO2TA_SCHEMATHESIS_EXAMPLES", "25"))


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    data_dir = tmp_path_factory.mktemp("fuzz")
    url = f"sqlite:///{data_dir / 'co2ta.sqlite3'}"
    upgrade(url)
    # a generous submission burst: the fuzzer is to reach validation, not the rate limit
    app = create_app(Settings(data_dir=data_dir, database_url=url, submission_burst=100_000))
    session_factory = app.state.context.session_factory
    create_organisation(session_factory, "Fuzz Commission", "commission")
    admin_key = create_key(session_factory, "Fuzz Commission", "admin").key
    keys = {
        "manufacturer": manufacturer_headers(session_factory),
        "admin": {"Authorization": f"Bearer {admin_key}"},
    }
    return schemathesis.openapi.from_asgi("/openapi.json", app, headers=keys["manufacturer"]), keys


@pytest.mark.parametrize(
    "mode", [GenerationMode.POSITIVE, GenerationMode.NEGATIVE], ids=lambda mode: mode.value
)
def test_no_generated_request_gets_a_server_error(service, mode):
    schema, keys = service
    operations = [result.ok() for result in schema.get_all_operations()]
    assert len(operations) >= 10
    server_errors: list[str] = []
    unbreakable: list[str] = []
    for operation in operations:

        @given(case=operation.as_strategy(generation_mode=mode))
        @settings(
            max_examples=EXAMPLES,
            deadline=None,
            suppress_health_check=list(HealthCheck),
            derandomize=True,
            database=None,
        )
        def exercise(case):
            for role, headers in keys.items():
                response = case.call(headers=headers)
                if response.status_code >= 500:
                    server_errors.append(
                        f"{role}: {case.method} {case.formatted_path} query={case.query} body={str(case.body)[:200]}"
                        f" -> {response.status_code}: {response.text[:300]}"
                    )

        try:
            exercise()
        except Unsatisfiable:
            unbreakable.append(f"{operation.method} {operation.path}")  # no parameter or body to break
    assert len(unbreakable) < len(operations) / 2, unbreakable
    assert not server_errors, "\n".join(server_errors[:10])
