"""The OpenAPI document describes the JSON input format, and the demo in that format satisfies it."""

from __future__ import annotations

import json

import jsonschema
import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.db.session import upgrade
from app.inputs import demo_path, load_input_path
from app.main import create_app
from app.services.access import create_key, create_organisation


@pytest.fixture(scope="module")
def openapi(tmp_path_factory) -> dict:
    settings = Settings(data_dir=tmp_path_factory.mktemp("openapi"))
    upgrade(settings.resolved_database_url)
    app = create_app(settings)
    create_organisation(app.state.context.session_factory, "Docs Motors", "manufacturer")
    key = create_key(app.state.context.session_factory, "Docs Motors", "manufacturer").key
    with TestClient(app, headers={"X-API-Key": key}) as client:
        response = client.get("/openapi.json")
    assert response.status_code == 200
    return response.json()


@pytest.fixture(scope="module")
def demo_document() -> dict:
    return json.loads(load_input_path(demo_path(ta=True), mode="ta").canonical_json())


def _case_schema(openapi: dict) -> dict:
    # The components refer to each other as "#/components/schemas/…": validate within the whole document.
    return {**openapi, "$ref": "#/components/schemas/CaseInput"}


def test_the_submissions_body_refers_to_the_documented_case_schema(openapi):
    body = openapi["paths"]["/api/v1/submissions"]["post"]["requestBody"]["content"]["application/json"]
    assert body["schema"] == {"$ref": "#/components/schemas/CaseInput"}
    case = openapi["components"]["schemas"]["CaseInput"]
    assert {"wltp_h", "nedc_h", "engine", "drivetrain", "fuel"} <= set(case["properties"])


def test_the_demo_in_json_form_satisfies_the_documented_schema(openapi, demo_document):
    jsonschema.validate(demo_document, _case_schema(openapi))


def test_the_documented_schema_rejects_a_mistyped_field(openapi, demo_document):
    document = json.loads(json.dumps(demo_document))
    document["engine"]["capacity_cc"] = "two litres"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(document, _case_schema(openapi))
