"""The portal in a real browser: the system's Chromium (Debian package), driven headless by Playwright,
against `co2ta serve` (uvicorn with an embedded worker) in a subprocess on a free loopback port with its
own SQLite data directory. A screenshot of every page goes to test-artifacts/portal/."""

from __future__ import annotations

import base64
import csv
import io
import json
from importlib.resources import files
from pathlib import Path

import openpyxl
import pytest
from helpers.browser import launched_chromium, portal_service, screenshot, sign_in_by_keyboard

pytestmark = pytest.mark.slow
DEMO = files("app") / "data" / "co2mpas_conventional_ta.xlsx"
RESULT_TIMEOUT_MS = 120_000


def broken_workbook() -> bytes:
    """The demo with two cells a person could get wrong: text for a number, a test mass below the rule."""
    workbook = openpyxl.load_workbook(io.BytesIO(DEMO.read_bytes()))
    workbook["Inputs.mt"]["C12"] = "two litres"  # engine capacity
    workbook["Inputs.mt"]["D31"] = -5  # WLTP-H test mass [kg]
    buffer = io.BytesIO()
    workbook.save(buffer)
    return buffer.getvalue()


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    """The started service and one key per role: authority (overseeing the demo's manufacturer, WMI
    AAA) and auditor."""
    with portal_service(tmp_path_factory.mktemp("portal-service"), ("authority", "auditor")) as (base_url, keys, _):
        yield base_url, keys


@pytest.fixture(scope="module")
def browser():
    with launched_chromium() as chromium:
        yield chromium


@pytest.fixture
def page(browser, service):
    base_url, _keys = service
    context = browser.new_context(
        base_url=base_url, accept_downloads=True, viewport={"width": 1100, "height": 900}
    )
    page = context.new_page()
    page.set_default_timeout(15_000)
    yield page
    context.close()


def drop_file(page, selector: str, name: str, data: bytes) -> None:
    """Drops a file onto the drop zone as a person dragging it from their desktop would."""
    transfer = page.evaluate_handle(
        """([name, data]) => {
            const bytes = Uint8Array.from(atob(data), (c) => c.charCodeAt(0));
            const transfer = new DataTransfer();
            transfer.items.add(new File([bytes], name, {type: "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet"}));
            return transfer;
        }""",
        [name, base64.b64encode(data).decode("ascii")],
    )
    for event in ("dragenter", "dragover", "drop"):
        page.dispatch_event(selector, event, {"dataTransfer": transfer})


def test_authority_uploads_follows_the_job_reads_the_result_downloads_and_signs_out(page, service, tmp_path):
    _base_url, keys = service
    page.goto("/portal/jobs")
    assert "/portal/sign-in?next=/portal/jobs" in page.url
    screenshot(page, "01-sign-in")
    page.keyboard.press("Tab")  # keyboard users first meet the skip link, then the form
    assert page.evaluate("document.activeElement.textContent") == "Skip to content"
    page.get_by_label("API key").fill("co2ta_wrong_key")
    page.get_by_role("button", name="Sign in").click()
    assert "This API key is not valid" in page.locator("#sign-in-error").inner_text()
    sign_in_by_keyboard(page, keys["authority"])
    assert "Type-Approval Authority" in page.locator("header").inner_text()

    page.get_by_role("link", name="Upload", exact=True).click()
    screenshot(page, "02-upload")
    page.get_by_label("CO2MPAS input workbook (.xlsx)").set_input_files(
        {"name": "broken.xlsx", "mimeType": "application/octet-stream", "buffer": broken_workbook()}
    )
    page.get_by_role("button", name="Upload and check").click()
    errors = page.locator("#input-errors")
    assert "2 problems to fix; nothing was stored or queued" in errors.inner_text()
    rows = errors.locator("tbody tr").all_inner_texts()
    assert any("Inputs.mt!C12" in row and "two litres" in row and "is not a number" in row for row in rows), rows
    assert any("Inputs.mt!D31" in row and "below the lowest value allowed, 400" in row for row in rows), rows
    screenshot(page, "03-upload-errors")

    drop_file(page, "[data-drop-zone]", "co2mpas_conventional_ta.xlsx", DEMO.read_bytes())
    assert "co2mpas_conventional_ta.xlsx" in page.locator("[data-drop-name]").inner_text()
    page.get_by_label("ta", exact=False).first.check()
    page.get_by_role("button", name="Upload and check").click()
    page.wait_for_url("**/portal/jobs/*")
    screenshot(page, "04-job-running")
    # The status script updates the page in place (no reload) until the result link shows.
    page.locator("[data-field=result-link]").wait_for(state="visible", timeout=RESULT_TIMEOUT_MS)
    assert page.locator("[data-field=status]").inner_text() == "succeeded"
    screenshot(page, "05-job-done")
    page.get_by_role("link", name="Open the result").click()

    verdict = page.locator("#verdict").inner_text()
    assert verdict.startswith("Verdict: ")
    figures = page.locator("#declared-heading + table tbody tr").all_inner_texts()
    assert figures[0].startswith("NEDC-H") and figures[1].startswith("NEDC-L") and "%" in figures[0]
    assert "draw" in page.locator("#sampling").inner_text()
    assert page.locator("#self-check-heading + table tbody tr").count() == 2
    captions = page.locator("figure.plot figcaption").all_inner_texts()
    for caption in ("WLTP-H engine speed", "WLTP-H coolant temperature", "WLTP-H cumulative CO2",
                    "NEDC predicted CO2 per phase"):  # fmt: skip
        assert caption in captions, captions
    assert page.locator("figure.plot svg path.series").count() >= 12
    assert page.locator("figure.plot svg rect").count() >= 6  # the NEDC phase bars
    screenshot(page, "06-result")

    with page.expect_download() as report_download:
        page.locator("#download-report").click()
    report_path = tmp_path / report_download.value.suggested_filename
    report_download.value.save_as(report_path)
    report = openpyxl.load_workbook(report_path, read_only=True)
    assert report.sheetnames and report_path.suffix == ".xlsx"
    with page.expect_download() as record_download:
        page.locator("#download-record").click()
    record = json.loads(Path(record_download.value.path()).read_text())
    assert record["family_id"] == "IP-10-AAA-2017-0000" and record["signature"]

    page.get_by_role("link", name="Jobs").click()
    assert "co2mpas_conventional_ta.xlsx" in page.locator("table.jobs").inner_text()
    screenshot(page, "07-jobs")
    page.get_by_role("button", name="Sign out").click()
    assert "You have signed out." in page.locator("main").inner_text()
    page.goto("/portal/jobs")
    assert "/portal/sign-in" in page.url


def test_auditor_sees_the_statistics_with_a_histogram_filters_results_and_exports_them(page, service):
    _base_url, keys = service
    sign_in_by_keyboard(page, keys["auditor"])
    assert page.url.endswith("/portal/audit/statistics")
    count = page.locator("#statistics-count").inner_text()
    if count.startswith("0 results"):
        pytest.skip("needs the result of the authority test in this module")
    assert count.startswith("1 result")
    histogram = page.locator("#stats-nedc_h ~ figure svg").first
    assert (
        histogram.locator("rect.bin").count() == 1
        and "1 result from" in histogram.locator("desc").text_content()
    )
    screenshot(page, "08-audit-statistics")
    page.get_by_role("link", name="Audit results").click()
    assert "IP-10-AAA-2017-0000" in page.locator("table.audit").inner_text()
    page.get_by_label("Deviation at least [%]").fill("50")
    page.get_by_role("button", name="Apply").click()
    assert page.locator("#result-count").inner_text().startswith("0 results")
    page.get_by_label("Deviation at least [%]").fill("-50")
    page.get_by_role("button", name="Apply").click()
    assert page.locator("#result-count").inner_text().startswith("1 result")
    screenshot(page, "09-audit-results")
    with page.expect_download() as csv_download:
        page.locator("#export-csv").click()
    assert csv_download.value.suggested_filename == "co2ta-audit-results.csv"
    header, row = csv.reader(io.StringIO(Path(csv_download.value.path()).read_text()))
    assert "IP-10-AAA-2017-0000" in row and len(header) == len(row)
    with page.expect_download() as xlsx_download:
        page.locator("#export-xlsx").click()
    exported = openpyxl.load_workbook(
        io.BytesIO(Path(xlsx_download.value.path()).read_bytes()), read_only=True
    )
    assert any("IP-10-AAA-2017-0000" in values for values in exported.active.iter_rows(values_only=True))


def test_without_javascript_sign_in_and_upload_still_work(browser, service):
    base_url, keys = service
    context = browser.new_context(base_url=base_url, java_script_enabled=False)
    page = context.new_page()
    try:
        sign_in_by_keyboard(page, keys["authority"])
        page.goto("/portal/upload")
        page.get_by_label("CO2MPAS input workbook (.xlsx)").set_input_files(
            {"name": "broken.xlsx", "mimeType": "application/octet-stream", "buffer": broken_workbook()}
        )
        page.get_by_label("declaration", exact=False).first.check()
        page.get_by_role("button", name="Upload and check").click()
        assert "2 problems to fix" in page.locator("#input-errors").inner_text()
        assert page.locator("#mode-declaration").is_checked()  # the choice survives the error page
        screenshot(page, "10-upload-errors-without-javascript")
    finally:
        context.close()


def test_a_signed_in_user_reads_the_api_documentation(page, service):
    _base_url, keys = service
    assert page.goto("/docs", wait_until="domcontentloaded").status == 401
    page.get_by_role("link", name="Sign in to the portal").click()
    page.get_by_label("API key").fill(keys["authority"])
    page.get_by_role("button", name="Sign in").click()
    page.wait_for_url("**/docs")
    # what the Swagger UI's own script does: fetch the schema with the page's cookies
    schema = page.evaluate("fetch('/openapi.json').then(async (r) => [r.status, await r.json()])")
    assert schema[0] == 200 and "/api/v1/submissions" in schema[1]["paths"]
    assert page.evaluate("fetch('/metrics').then((r) => r.status)") == 401  # the session is no API key
