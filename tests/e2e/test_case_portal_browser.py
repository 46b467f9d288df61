"""A family case in a real browser (the system's Chromium, driven by Playwright) against `co2ta serve`
with its embedded worker: the manufacturer asks for a physical test after "not confirmed", the authority
records it with the form and its report file, the official value is the measured one, and the time line's
chain, downloaded from the page, verifies with `co2ta verify` and the key the service publishes. A
screenshot of every page goes to test-artifacts/portal/."""

from __future__ import annotations

import io
import json
import subprocess
import time

import httpx
import openpyxl
import pytest
from helpers.browser import launched_chromium, portal_service, screenshot, sign_in_by_keyboard
from helpers.processes import CO2TA

from app.inputs.jsonform import example_case

pytestmark = pytest.mark.slow
RESULT_TIMEOUT_S = 120


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    with portal_service(tmp_path_factory.mktemp("case-portal-service"), ("authority", "manufacturer")) as started:
        yield started


def not_confirmed_family(base_url: str, key: str) -> str:
    """Submits the demo with a declared NEDC-H of 150 g/km (the model predicts 9 % more) as new families
    until one is not sampled; its family id."""
    headers = {"Authorization": f"Bearer {key}"}
    for serial in range(1, 30):
        case = example_case()
        case["vehicle_family_id"] = family = f"IP-10-AAA-2017-{serial:04d}"
        case["nedc_h"]["declared_co2_g_km"] = 150.0
        job = (
            httpx.post(f"{base_url}/api/v1/submissions?mode=ta", json=case, headers=headers)
            .raise_for_status()
            .json()
        )
        deadline = time.monotonic() + RESULT_TIMEOUT_S
        while (
            httpx.get(f"{base_url}/api/v1/jobs/{job['job_id']}", headers=headers).json()["status"]
            != "succeeded"
        ):
            assert time.monotonic() < deadline, "the job did not succeed in time"
            time.sleep(0.2)
        if httpx.get(f"{base_url}/api/v1/cases/{family}", headers=headers).json()["state"] == "not_confirmed":
            return family
    pytest.fail("every family was sampled")


def report_workbook() -> bytes:
    workbook = openpyxl.Workbook()
    workbook.active.append(["NEDC test", "CO2 [g/km]", 158.4])
    buffer = io.BytesIO()
    workbook.save(buffer)
    return buffer.getvalue()


@pytest.fixture(scope="module")
def browser():
    with launched_chromium() as chromium:
        yield chromium


def test_the_manufacturer_asks_for_a_test_the_authority_records_it_and_the_chain_verifies(
    browser, service, tmp_path
):
    base_url, keys, environment = service
    family = not_confirmed_family(base_url, keys["manufacturer"])
    context = browser.new_context(
        base_url=base_url, accept_downloads=True, viewport={"width": 1100, "height": 900}
    )
    page = context.new_page()
    page.set_default_timeout(15_000)

    sign_in_by_keyboard(page, keys["manufacturer"])
    page.goto(f"/portal/cases/{family}")
    assert page.locator("#case-state").get_attribute("data-state") == "not_confirmed"
    assert page.locator("#test-form").count() == 0  # the manufacturer never records a test
    screenshot(page, "11-case-not-confirmed")
    page.get_by_role("button", name="Ask for a physical NEDC test").click()
    page.wait_for_url(f"**/portal/cases/{family}")
    assert page.locator("#case-state").get_attribute("data-state") == "physical_test_requested"
    assert page.locator("#steps").count() == 0  # the choice is made: nothing left for the manufacturer
    page.get_by_role("button", name="Sign out").click()

    sign_in_by_keyboard(page, keys["authority"])
    page.goto(f"/portal/cases/{family}")
    form = page.locator("#test-form")
    form.get_by_label("Vehicle").select_option("H")
    for label, value in (("Measured NEDC CO2, combined [g/km]", "120"), ("UDC [g/km]", "140.2"),
                         ("EUDC [g/km]", "108.1"), ("Laboratory", "TAA test hall 2"), ("Test id", "NEDC-2026-117"),
                         ("Test date (YYYY-MM-DD)", "2026-12-01")):  # fmt: skip
        form.get_by_label(label, exact=True).fill(value)
    form.get_by_label("Test report (PDF or xlsx)").set_input_files(
        {"name": "nedc-test.xlsx", "mimeType": "application/octet-stream", "buffer": report_workbook()}
    )
    form.get_by_role("button", name="Record the test").click()
    # 120 g/km is 27 % below the prediction: taken only with a confirmation and a reason
    errors = page.locator("#input-errors").inner_text()
    assert "co2_g_km" in errors and "far_from_prediction" in errors and "confirm" in errors
    screenshot(page, "12-case-test-far-from-prediction")
    form = page.locator("#test-form")
    assert (
        form.get_by_label("Laboratory", exact=True).input_value() == "TAA test hall 2"
    )  # the form kept its values
    form.get_by_label("Measured NEDC CO2, combined [g/km]", exact=True).fill("158.4")
    form.get_by_label("Test report (PDF or xlsx)").set_input_files(
        {"name": "nedc-test.xlsx", "mimeType": "application/octet-stream", "buffer": report_workbook()}
    )
    form.get_by_role("button", name="Record the test").click()
    page.wait_for_url(f"**/portal/cases/{family}")
    assert page.locator("#case-state").get_attribute("data-state") == "physical_test_recorded"
    assert page.locator("tr[data-vehicle=H] [data-official]").inner_text() == "158.40"
    assert "measured" in page.locator("tr[data-vehicle=H]").inner_text()
    steps = page.locator("#timeline li").evaluate_all("items => items.map(item => item.dataset.step)")
    assert steps == ["correlated", "request_test", "record_test"]
    assert page.locator("#timeline li", has_text="signature verified").count() == 3
    assert "Every record's signature verifies" in page.locator("#chain-status").inner_text()
    screenshot(page, "13-case-test-recorded")

    with page.expect_download() as chain_download:
        page.locator("#download-chain").click()
    chain_path = tmp_path / "chain.json"
    chain_download.value.save_as(chain_path)
    assert [record.get("step", "correlated") for record in json.loads(chain_path.read_text())] == steps
    verified = subprocess.run([*CO2TA, "verify", str(chain_path), "--url", base_url], env=environment,
                              capture_output=True, text=True)  # fmt: skip
    assert verified.returncode == 0 and "chain of 3 records" in verified.stdout, verified.stderr

    page.get_by_role("button", name="Close the case with its official values").click()
    page.wait_for_url(f"**/portal/cases/{family}")
    assert page.locator("#case-state").get_attribute("data-state") == "closed"
    screenshot(page, "14-case-closed")
    context.close()
