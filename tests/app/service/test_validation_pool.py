"""Submissions validated in the API's validation processes: the same outcome as in process, errors
included, through HTTP too, and a validation process that dies is replaced."""

from __future__ import annotations

import os
import signal
from importlib.resources import files

import pytest
from access_helpers import bearer, organisation_key
from fastapi.testclient import TestClient

from app.inputs.errors import InputErrors
from app.main import create_app
from app.services.submissions import prepare_input
from app.services.validation_pool import ValidationFailed, ValidationPool

DEMO_INPUT = "co2mpas_conventional_ta.xlsx"
XLSX_MEDIA_TYPE = "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet"


@pytest.fixture(scope="module")
def pool():
    validation = ValidationPool(1, 60)
    validation.start()
    yield validation
    validation.close()


@pytest.fixture(scope="module")
def demo_workbook() -> bytes:
    return files("app.data").joinpath(DEMO_INPUT).read_bytes()


def test_a_validation_process_prepares_what_the_api_process_would(pool, demo_workbook):
    arguments = {"mode": "ta", "filename": DEMO_INPUT, "content_type": XLSX_MEDIA_TYPE}
    prepared = pool.prepare(demo_workbook, **arguments)
    assert prepared == prepare_input(demo_workbook, **arguments)
    assert prepared.family_id and prepared.warnings


def test_invalid_input_comes_back_with_every_error(pool):
    body = b'{"vehicle_family_id": 7, "wltp_h": {}}'
    with pytest.raises(InputErrors) as in_process:
        prepare_input(body, mode="ta")
    with pytest.raises(InputErrors) as in_pool:
        pool.prepare(body, mode="ta")
    assert in_pool.value.as_list() == in_process.value.as_list() and len(in_pool.value.errors) > 1


def test_a_bug_in_validation_is_reported_with_its_traceback_and_the_process_serves_on(pool, demo_workbook):
    with pytest.raises(ValidationFailed, match="AttributeError"):
        pool.prepare(b"PK", mode="ta", filename=123)  # not a name: what a bug in the API could pass
    assert pool.prepare(demo_workbook, mode="declaration").source_format == "xlsx"


def test_an_input_past_the_time_limit_is_refused_and_its_process_replaced(demo_workbook):
    validation = ValidationPool(1, 0.01)  # the workbook takes ~0.25 s
    validation.start()
    try:
        (slow_pid,) = validation.pids
        with pytest.raises(InputErrors) as refused:
            validation.prepare(demo_workbook, mode="ta", filename=DEMO_INPUT)
        (error,) = refused.value.as_list()
        assert error["rule"] == "validation_time_limit" and error["value"] == len(demo_workbook)
        assert validation.pids and validation.pids != [slow_pid]
        validation.time_limit_seconds = 60
        assert validation.prepare(demo_workbook, mode="ta", filename=DEMO_INPUT).family_id
    finally:
        validation.close()


def test_a_killed_validation_process_is_replaced_and_the_input_validated(demo_workbook):
    validation = ValidationPool(1, 60)
    validation.start()
    try:
        for pid in validation.pids:
            os.kill(pid, signal.SIGKILL)
        prepared = validation.prepare(demo_workbook, mode="declaration", filename=DEMO_INPUT)
        assert prepared.input_sha256 == prepare_input(demo_workbook, mode="declaration").input_sha256
    finally:
        validation.close()


def test_the_api_validates_in_its_processes(settings, session_factory, demo_workbook):
    key = organisation_key(session_factory, "Demo Motors", "manufacturer", "manufacturer", wmis=["AAA"])
    app = create_app(settings.model_copy(update={"validation_processes": 1}))
    assert app.state.context.prepare.__self__.processes == 1
    with TestClient(app, headers=bearer(key)) as client:
        accepted = client.post(
            "/api/v1/submissions?mode=ta", files={"file": (DEMO_INPUT, demo_workbook, XLSX_MEDIA_TYPE)}
        )
        assert accepted.status_code == 202, accepted.text
        assert accepted.json()["source_format"] == "xlsx" and accepted.json()["warnings"]
        refused = client.post(
            "/api/v1/submissions?mode=ta",
            content=b'{"vehicle_family_id": 7}',
            headers={"content-type": "application/json"},
        )
        assert refused.status_code == 422 and refused.json()["errors"]
        assert client.get("/readyz").json()["jobs"]["queued"] == 1
