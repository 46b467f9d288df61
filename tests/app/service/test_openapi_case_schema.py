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


def test_the_documented_schema_takes_a_family_of_vehicle_l_alone_with_drive_settings_per_test(
    openapi, demo_document
):
    case = openapi["components"]["schemas"]["CaseInput"]
    assert not {"wltp_h", "nedc_h", "wltp_l", "nedc_l"} & set(case.get("required", []))
    assert "one-vehicle family" in case["description"]
    document = json.loads(json.dumps(demo_document))
    document.update(wltp_h=None, nedc_h=None)
    document["wltp_l"]["n_wheel_drive"] = 4
    document["nedc_l"]["n_wheel_drive"] = 2
    jsonschema.validate(document, _case_schema(openapi))
    document["nedc_l"]["n_wheel_drive"] = 3
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(document, _case_schema(openapi))


def test_a_result_satisfies_the_documented_result_schema(openapi, tmp_path):
    """The demo correlated as the service does satisfies the schema of GET /api/v1/results/{id}, intervals included."""
    from app.config import VerdictPolicy
    from app.correlation import run_correlation
    from app.ta.policy import decide

    schema = openapi["paths"]["/api/v1/results/{result_id}"]["get"]["responses"]["200"]["content"]["application/json"]["schema"]
    document = json.loads(json.dumps(run_correlation(load_input_path(demo_path(ta=True), mode="ta"))))
    verdict = decide(document, VerdictPolicy())
    view = {"result_id": "r", "policy_version": VerdictPolicy().version, "verdict": verdict,
            "deviation_pct": {cycle: values["deviation_pct"] for cycle, values in verdict["cycles"].items()},
            "document": document}
    jsonschema.validate(view, {**openapi, **schema})
    assert verdict["cycles"]["nedc_h"]["interval_g_km"] == document["nedc_h"]["interval_g_km"]
    without_interval = json.loads(json.dumps(view))
    del without_interval["document"]["nedc_h"]["interval_g_km"]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(without_interval, {**openapi, **schema})
