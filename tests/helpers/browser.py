"""The portal in a real browser: the system's Chromium (Debian package) driven headless by Playwright, against
`co2ta serve` (uvicorn with an embedded worker) in a subprocess on a free loopback port with its own SQLite data
directory and the demo's organisations; a screenshot of every page goes to test-artifacts/portal/."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from app.db.session import make_engine, make_session_factory
from app.services.access import create_key, create_organisation
from helpers.processes import CO2TA, start_api

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts" / "portal"
# The organisation and role of each key a test may ask for: the authority oversees the demo's manufacturer
# (WMI AAA); the auditor belongs to the Commission.
KEY_HOLDERS = {
    "authority": ("Type-Approval Authority", "authority"),
    "manufacturer": ("Demo Motors", "manufacturer"),
    "auditor": ("European Commission", "auditor"),
}


@contextmanager
def portal_service(data_dir: Path, roles: tuple[str, ...]) -> Iterator[tuple[str, dict[str, str], dict[str, str]]]:
    """The started service on a migrated database with the demo's organisations: its base URL, one key per role
    of ``roles`` (``KEY_HOLDERS``) and the environment it runs in."""
    environment = {**os.environ, "CO2TA_DATA_DIR": str(data_dir), "CO2TA_LOG_LEVEL": "WARNING"}
    environment.pop("CO2TA_DATABASE_URL", None)
    subprocess.run([*CO2TA, "migrate"], env=environment, check=True, capture_output=True)
    engine = make_engine(f"sqlite:///{data_dir / 'co2ta.sqlite3'}")
    session_factory = make_session_factory(engine)
    create_organisation(session_factory, "Type-Approval Authority", "authority")
    create_organisation(
        session_factory, "Demo Motors", "manufacturer", ("AAA",), ("Type-Approval Authority",)
    )
    create_organisation(session_factory, "European Commission", "commission")
    keys = {role: create_key(session_factory, *KEY_HOLDERS[role]).key for role in roles}
    engine.dispose()
    service, base_url = start_api(environment, data_dir / "serve.log", concurrency=1)
    try:
        yield base_url, keys, environment
    finally:
        service.stop()


@contextmanager
def launched_chromium():
    """The system's Chromium, headless, launched by Playwright."""
    if not CHROMIUM.exists():
        pytest.fail(f"{CHROMIUM} is missing: scripts/test.sh installs the Debian package chromium")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(
            executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
        )
        try:
            yield chromium
        finally:
            chromium.close()


def screenshot(page, name: str) -> None:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)


def sign_in_by_keyboard(page, key: str) -> None:
    page.goto("/portal")
    assert page.url.endswith("/portal/sign-in")
    page.get_by_label("API key").fill(key)
    page.get_by_label("API key").press("Enter")
    page.wait_for_load_state()
