"""The portal's pages through the real ASGI app and a real SQLite database: sign-in and CSRF, uploads
(errors per field; a valid workbook is queued), tenancy of jobs, role limits, the JSON status poll."""

from __future__ import annotations

import base64
import csv
import io
from importlib.resources import files

import openpyxl
import pytest
from fastapi.testclient import TestClient
from helpers.portal import csrf_of, sign_in

from app.db.session import make_engine, make_session_factory
from app.jobs import queue
from app.jobs.worker import Worker
from app.main import create_app
from app.services.access import revoke_key
from app.ta.records import RECORD_SCHEMA

XLSX = "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet"
DEMO = files("app") / "data" / "co2mpas_conventional_ta.xlsx"


def upload(client, data: bytes, mode: str = "ta", filename: str = "input.xlsx"):
    token = csrf_of(client.get("/portal/upload").text)
    return client.post(
        "/portal/upload", data={"mode": mode, "csrf_token": token}, files={"file": (filename, data, XLSX)}
    )


def test_pages_need_sign_in_and_come_back_after_it(client, keys):
    answer = client.get("/portal/jobs?x=1")
    assert (
        answer.status_code == 303
        and answer.headers["location"] == "/portal/sign-in?next=/portal/jobs%3Fx%3D1"
    )
    token = csrf_of(client.get("/portal/sign-in").text)
    signed = client.post(
        "/portal/sign-in", data={"api_key": keys["authority"], "csrf_token": token, "next": "/portal/upload"}
    )
    assert signed.status_code == 303 and signed.headers["location"] == "/portal/upload"
    page = client.get("/portal/upload")
    assert "Type-Approval Authority" in page.text
    assert f'accept=".xlsx,.xlsm,{XLSX}"' in page.text  # the file chooser offers workbooks
    assert "frame-ancestors 'none'" in page.headers["content-security-policy"]


def test_sign_in_refuses_bad_keys_admin_keys_and_foreign_redirects(client, keys):
    answer = sign_in(client, "co2ta_nope_nope")
    assert answer.status_code == 401 and "This API key is not valid" in answer.text
    assert sign_in(client, keys["admin"]).status_code == 403
    token = csrf_of(client.get("/portal/sign-in").text)
    answer = client.post(
        "/portal/sign-in",
        data={"api_key": keys["auditor"], "csrf_token": token, "next": "https://evil.example/"},
    )
    assert answer.headers["location"] == "/portal/audit/statistics"


def test_posts_without_the_session_csrf_token_are_refused(client, keys):
    answer = client.post("/portal/sign-in", data={"api_key": keys["authority"], "csrf_token": "forged"})
    assert answer.status_code == 400 and client.get("/portal/jobs").status_code == 303
    sign_in(client, keys["authority"])
    assert client.post("/portal/sign-out", data={"csrf_token": "forged"}).status_code == 400
    assert client.get("/portal/jobs").status_code == 200


def test_the_session_cookie_does_not_carry_the_key_in_clear(client, keys):
    sign_in(client, keys["authority"])
    secret = keys["authority"].split("_", 2)[2]  # co2ta_<key id>_<secret>; the secret may hold "_" too
    cookie = client.cookies["co2ta_portal"]
    decoded = base64.b64decode(cookie.split(".")[0] + "==")
    assert secret not in cookie and secret.encode() not in decoded


def test_sign_out_ends_the_session(client, keys):
    page = sign_in(client, keys["authority"]) and client.get("/portal/jobs").text
    answer = client.post("/portal/sign-out", data={"csrf_token": csrf_of(page)})
    assert answer.status_code == 303 and answer.headers["location"].startswith("/portal/sign-in")
    assert client.get("/portal/jobs").status_code == 303
    assert client.get("/portal/jobs/status.json").status_code == 401


def test_the_portal_session_opens_the_api_documentation(client, keys):
    refused = client.get("/docs")
    assert refused.status_code == 401 and 'href="/portal/sign-in?next=/docs"' in refused.text
    assert client.get("/openapi.json").status_code == 401
    token = csrf_of(client.get("/portal/sign-in?next=/docs").text)
    signed = client.post(
        "/portal/sign-in", data={"api_key": keys["manufacturer"], "csrf_token": token, "next": "/docs"}
    )
    assert signed.status_code == 303 and signed.headers["location"] == "/docs"
    docs = client.get("/docs")
    assert docs.status_code == 200 and "'/openapi.json'" in docs.text
    assert "/api/v1/submissions" in client.get("/openapi.json").json()["paths"]
    client.post("/portal/sign-out", data={"csrf_token": csrf_of(client.get("/portal/jobs").text)})
    assert client.get("/openapi.json").status_code == 401
    # the portal's session is not a key for the rest of the API
    sign_in(client, keys["auditor"])
    assert (
        client.get("/metrics").status_code == 401 and client.get("/api/v1/audit/results").status_code == 401
    )


def test_a_broken_file_gets_every_error_with_field_value_and_rule(client, keys):
    sign_in(client, keys["authority"])
    answer = upload(client, b"this is not a workbook", filename="broken.xlsx")
    assert answer.status_code == 422
    assert 'id="input-errors"' in answer.text and "nothing was stored or queued" in answer.text
    assert "<td><code>" in answer.text  # loc and rule columns


def test_missing_file_and_unknown_mode_are_named(client, keys):
    sign_in(client, keys["authority"])
    token = csrf_of(client.get("/portal/upload").text)
    answer = client.post("/portal/upload", data={"mode": "fast", "csrf_token": token})
    assert answer.status_code == 422
    assert "mode must be one of ta, declaration, engineering" in answer.text
    assert "choose a CO2MPAS input file" in answer.text


def test_a_valid_workbook_is_queued_and_only_its_tenants_see_the_job(client, keys):
    sign_in(client, keys["authority"])
    answer = upload(client, DEMO.read_bytes(), filename="co2mpas_conventional_ta.xlsx")
    assert answer.status_code == 303, answer.text
    job_url = answer.headers["location"]
    job_id = job_url.rsplit("/", 1)[1]
    assert "queued" in client.get(job_url).text
    status = client.get("/portal/jobs/status.json").json()["jobs"]
    assert [job["job_id"] for job in status] == [job_id] and status[0]["active"]
    assert status[0]["result_url"] is None and status[0]["progress_pct"] == 0
    assert job_id in client.get("/portal/jobs").text
    client.post("/portal/sign-out", data={"csrf_token": csrf_of(client.get("/portal/jobs").text)})
    sign_in(client, keys["manufacturer"])
    assert job_id in client.get("/portal/jobs").text
    client.post("/portal/sign-out", data={"csrf_token": csrf_of(client.get("/portal/jobs").text)})
    sign_in(client, keys["other_manufacturer"])
    assert job_id not in client.get("/portal/jobs").text
    assert client.get(job_url).status_code == 404
    assert client.get(f"/portal/jobs/status.json?job_id={job_id}").json()["jobs"] == []


def test_a_manufacturer_cannot_upload_another_manufacturers_family(client, keys):
    sign_in(client, keys["other_manufacturer"])
    answer = upload(client, DEMO.read_bytes())
    assert answer.status_code == 422 and "not registered to Other Motors" in answer.text


def test_roles_limit_the_pages(client, keys):
    sign_in(client, keys["auditor"])
    assert client.get("/portal/upload").status_code == 403
    statistics = client.get("/portal/audit/statistics")
    assert statistics.status_code == 200 and "0 results" in statistics.text
    assert client.get("/portal/audit/results?deviation_min_pct=abc").text.count("must be a number") == 1
    client.post("/portal/sign-out", data={"csrf_token": csrf_of(statistics.text)})
    sign_in(client, keys["manufacturer"])
    assert client.get("/portal/audit/statistics").status_code == 403


def test_unknown_results_are_a_404_page(client, keys):
    sign_in(client, keys["authority"])
    for path in (
        "/portal/results/not-an-id",
        "/portal/results/00000000-0000-0000-0000-000000000000/report.xlsx",
    ):
        answer = client.get(path)
        assert answer.status_code == 404 and "text/html" in answer.headers["content-type"]


def test_static_files_are_served_from_the_package(client):
    assert "drop" in client.get("/portal/static/portal.js").text
    assert client.get("/portal/static/portal.css").headers["content-type"].startswith("text/css")


def test_revoking_the_key_ends_the_portal_session(client, keys, settings):
    sign_in(client, keys["manufacturer"])
    assert client.get("/portal/jobs").status_code == 200
    engine = make_engine(settings.resolved_database_url)
    revoke_key(make_session_factory(engine), keys["manufacturer"].split("_")[1])
    engine.dispose()
    assert client.get("/portal/jobs").status_code == 303
    assert client.get("/portal/jobs/status.json").status_code == 401


def test_a_file_over_the_upload_limit_is_named_not_a_crash(settings, keys):
    small = settings.model_copy(update={"max_upload_bytes": 10_000})
    with TestClient(create_app(small), follow_redirects=False) as client:
        sign_in(client, keys["authority"])
        answer = upload(client, DEMO.read_bytes())
    assert answer.status_code == 422 and 'id="input-errors"' in answer.text
    assert "the file is larger than the limit of 10000 bytes" in answer.text


def test_a_form_that_cannot_be_parsed_is_named_not_a_crash(client, keys):
    sign_in(client, keys["authority"])
    fields = {f"field{number}": "x" for number in range(8)}
    answer = client.post("/portal/upload", data=fields, files={"file": ("a.xlsx", b"x", XLSX)})
    assert answer.status_code == 422 and "the upload could not be read" in answer.text


def run_queued_job(settings) -> None:
    """The next queued job, correlated by the real worker code in this process."""
    worker = Worker(settings, "portal-test-worker")
    try:
        worker.run_job(queue.claim(make_session_factory(worker.engine), worker.name, 60))
    finally:
        worker.engine.dispose()


def access_log(client: TestClient, auditor_key: str) -> list[dict]:
    return client.get("/api/v1/audit/access-log", headers={"X-API-Key": auditor_key}).json()["items"]


@pytest.fixture
def result_id(client, keys, settings) -> str:
    """A real TA result of the demo, uploaded by the authority; the client is left signed out."""
    sign_in(client, keys["authority"])
    job_id = upload(client, DEMO.read_bytes(), filename="demo.xlsx").headers["location"].rsplit("/", 1)[1]
    run_queued_job(settings)
    (job,) = client.get(f"/portal/jobs/status.json?job_id={job_id}").json()["jobs"]
    assert job["status"] == "succeeded", job
    client.post("/portal/sign-out", data={"csrf_token": csrf_of(client.get("/portal/jobs").text)})
    return job["result_url"].rsplit("/", 1)[1]


def test_downloads_of_a_result_are_for_its_tenants_and_logged(client, keys, result_id):
    sign_in(client, keys["manufacturer"])
    downloads = {
        "report.xlsx": (XLSX, "report", result_id),
        "result.json": ("application/json", "result", result_id),
        "ec-record.json": ("application/json", "notification", None),
    }
    for name, (media_type, _kind, _object_id) in downloads.items():
        answer = client.get(f"/portal/results/{result_id}/{name}")
        assert answer.status_code == 200 and answer.headers["content-type"].startswith(media_type), name
        assert f'filename="co2ta-{name.split(".")[0]}-{result_id}.' in answer.headers["content-disposition"]
    assert openpyxl.load_workbook(io.BytesIO(client.get(f"/portal/results/{result_id}/report.xlsx").content))
    record = client.get(f"/portal/results/{result_id}/ec-record.json").json()
    assert record["family_id"] == "IP-10-AAA-2017-0000" and record["signature"]
    exports = [entry for entry in access_log(client, keys["auditor"]) if entry["action"] == "export"]
    assert {(entry["object_kind"], entry["role"]) for entry in exports} == {
        (kind, "manufacturer") for _media, kind, _id in downloads.values()
    }
    assert all(entry["object_id"] for entry in exports)

    client.post("/portal/sign-out", data={"csrf_token": csrf_of(client.get("/portal/jobs").text)})
    sign_in(client, keys["other_manufacturer"])
    for name in downloads:
        answer = client.get(f"/portal/results/{result_id}/{name}")
        assert answer.status_code == 404 and "text/html" in answer.headers["content-type"], name


def test_auditor_exports_the_filtered_results_as_csv_and_xlsx(client, keys, result_id):
    sign_in(client, keys["auditor"])
    for page in ("/portal/audit/results?fuel_type=diesel", "/portal/audit/statistics?fuel_type=diesel"):
        html = client.get(page).text
        for extension in ("csv", "xlsx"):
            assert (
                f'id="export-{extension}" href="/portal/audit/results.{extension}?fuel_type=diesel"' in html
            ), page
    rows = list(csv.reader(io.StringIO(client.get("/portal/audit/results.csv").text)))
    assert len(rows) == 2 and "IP-10-AAA-2017-0000" in rows[1]
    assert (
        len(list(csv.reader(io.StringIO(client.get("/portal/audit/results.csv?deviation_min_pct=50").text))))
        == 1
    )
    workbook = openpyxl.load_workbook(io.BytesIO(client.get("/portal/audit/results.xlsx").content))
    assert any("IP-10-AAA-2017-0000" in row for row in workbook.active.iter_rows(values_only=True))
    broken = client.get("/portal/audit/results.csv?deviation_min_pct=abc")
    assert (
        broken.status_code == 422 and "deviation_min_pct" in broken.text and "must be a number" in broken.text
    )
    assert 'id="export-csv"' not in client.get("/portal/audit/results?deviation_min_pct=abc").text
    assert client.get("/portal/audit/results.pdf").status_code == 404
    logged = [entry for entry in access_log(client, keys["auditor"]) if entry["action"] == "export"]
    assert [(entry["object_kind"], entry["detail"]) for entry in reversed(logged)] == [
        ("audit_results_csv", {"rows": 1, "page": "portal"}),
        ("audit_results_csv", {"deviation_min_pct": 50.0, "rows": 0, "page": "portal"}),
        ("audit_results_xlsx", {"rows": 1, "page": "portal"}),
    ]

    client.post("/portal/sign-out", data={"csrf_token": csrf_of(client.get("/portal/jobs").text)})
    sign_in(client, keys["manufacturer"])
    assert client.get("/portal/audit/results.csv").status_code == 403


def test_the_family_case_page_is_for_its_tenants_and_its_forms_for_the_roles_the_rule_names(client, keys, result_id):
    family_page = "/portal/cases/IP-10-AAA-2017-0000"
    sign_in(client, keys["other_manufacturer"])
    assert client.get(family_page).status_code == 404
    sign_in(client, keys["manufacturer"])
    page = client.get(family_page)
    assert page.status_code == 200 and page.text.count("signature verified") == 1
    assert 'id="steps"' not in page.text  # confirmed or sampled: the next step is the authority's
    assert client.post(f"{family_page}/tests", data={"csrf_token": csrf_of(page.text)}).status_code == 403
    refused = client.post(f"{family_page}/steps", data={"step": "accept_declared", "csrf_token": csrf_of(page.text)})
    assert refused.status_code == 403 and "taken by the authority" in refused.text
    with client.stream("GET", f"{family_page}/chain.json") as chain:
        assert chain.status_code == 200 and f'"{RECORD_SCHEMA}"' in chain.read().decode()

    sign_in(client, keys["authority"])
    page = client.get(family_page)
    assert 'id="step-accept_declared"' in page.text or 'id="test-form"' in page.text
    expired = client.post(f"{family_page}/steps", data={"step": "accept_declared", "csrf_token": "stale"})
    assert expired.status_code == 422 and "the form had expired" in expired.text
    incomplete = client.post(f"{family_page}/tests", data={"csrf_token": csrf_of(page.text), "vehicle": "X"})
    assert incomplete.status_code == 422
    assert all(name in incomplete.text for name in ("co2_g_km", "test_date", "report", "vehicle"))
    assert "nothing was stored" in incomplete.text
