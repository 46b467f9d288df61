"""The API's edges that need no correlation: start-up refusal, 404s, keys, health, limits, errors."""

from __future__ import annotations

import pytest
from access_helpers import bearer, organisation_key
from fastapi.testclient import TestClient

from app.config import Settings
from app.db.session import DatabaseNotMigrated
from app.main import create_app
from app.ta.signing import load_public_key


@pytest.fixture
def client(settings, session_factory):
    key = organisation_key(session_factory, "Manufacturer A", "manufacturer", "manufacturer", wmis=["AAA"])
    app = create_app(settings.model_copy(update={"max_body_bytes": 10_000}))
    with TestClient(app, headers=bearer(key)) as client:
        yield client


def test_the_service_refuses_to_start_on_an_unmigrated_database(tmp_path):
    with pytest.raises(DatabaseNotMigrated, match="co2ta migrate"):
        create_app(Settings(data_dir=tmp_path))


def test_unknown_ids_are_404_with_the_id_named(client):
    for path in (
        "/api/v1/jobs/nope",
        "/api/v1/results/nope",
        "/api/v1/results/nope/report.xlsx",
        "/api/v1/notifications/nope",
    ):
        response = client.get(path)
        assert response.status_code == 404, path
        assert "'nope'" in response.json()["detail"]
    for odd_id in ("%00", "x" * 5000, "00000000-0000-0000-0000-000000000000"):
        assert client.get(f"/api/v1/jobs/{odd_id}").status_code == 404


def test_the_public_key_is_published(client, settings):
    from app.ta.signing import load_or_create_key

    (key,) = client.get("/api/v1/keys").json()["keys"]
    published = load_public_key(key["public_key_pem"])
    local = load_or_create_key(settings.resolved_signing_key_path)
    assert key["key_id"] == local.key_id and key["algorithm"] == "Ed25519"
    signature = local.sign(b"hello")
    published.verify(__import__("base64").b64decode(signature), b"hello")


def test_health_and_readiness(client):
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz")
    assert ready.status_code == 200 and ready.json()["jobs"]["queued"] == 0


def test_an_oversized_body_is_refused_before_it_is_read(client):
    response = client.post("/api/v1/submissions", content=b"{" + b" " * 20_000 + b"}")
    assert response.status_code == 413 and "10000 bytes" in response.json()["detail"]


def test_a_bad_mode_is_a_422_naming_the_parameter(client):
    response = client.post("/api/v1/submissions?mode=fast", content=b"{}")
    assert response.status_code == 422
    (error,) = response.json()["errors"]
    assert error["loc"] == "query.mode" and error["value"] == "fast" and error["rule"]


def test_a_multipart_upload_without_a_file_is_a_422(client):
    response = client.post("/api/v1/submissions", data={"mode": "ta"}, files={"other": ("x.txt", b"x")})
    assert response.status_code == 422 and response.json()["errors"][0]["loc"] == "file"


def test_the_openapi_document_describes_both_submission_forms(client):
    schema = client.get("/openapi.json").json()
    body = schema["paths"]["/api/v1/submissions"]["post"]["requestBody"]["content"]
    assert set(body) == {"application/json", "multipart/form-data"}
    assert {"/api/v1/jobs/{job_id}", "/api/v1/keys", "/readyz"} <= set(schema["paths"])


def test_a_streamed_body_growing_past_the_limit_is_refused(client):
    chunks = iter([b"{" + b" " * 6000, b" " * 6000 + b"}"])
    response = client.post(
        "/api/v1/submissions", content=chunks, headers={"content-type": "application/json"}
    )
    assert response.status_code == 413
