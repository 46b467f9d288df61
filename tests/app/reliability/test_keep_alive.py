"""Idle HTTP connections: the started API keeps them open longer than clients keep theirs, so that a
client never sends a request on a connection that the server is closing at that moment."""

from __future__ import annotations

import time

import httpx
import pytest
from reliability_helpers import service_environment, start_api

from app.db.session import upgrade

pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]


def local_port(response: httpx.Response) -> int:
    return response.extensions["network_stream"].get_extra_info("client_addr")[1]


def ports_across_an_idle_pause(base_url: str, pause_seconds: float) -> tuple[int, int]:
    """The client ports of two requests with a pause between them, on a client that keeps connections
    for 60 s: equal when the server kept the connection open."""
    with httpx.Client(base_url=base_url, limits=httpx.Limits(keepalive_expiry=60)) as client:
        before = client.get("/healthz")
        assert before.status_code == 200
        before_port = local_port(before)
        time.sleep(pause_seconds)
        after = client.get("/healthz")
        assert after.status_code == 200
        return before_port, local_port(after)


@pytest.mark.parametrize(
    ("keep_alive", "pause_seconds", "kept"),
    [(None, 6.0, True), ("1", 2.0, False)],
    ids=["default-outlives-uvicorns-5s", "configured-1s"],
)
def test_the_api_keeps_idle_connections_as_configured(tmp_path, keep_alive, pause_seconds, kept):
    url = f"sqlite:///{tmp_path / 'co2ta.sqlite3'}"
    upgrade(url)
    environment = service_environment(url, tmp_path)
    if keep_alive is not None:
        environment["CO2TA_KEEP_ALIVE_SECONDS"] = keep_alive
    service, base_url = start_api(environment, tmp_path / "serve.log", concurrency=0)
    try:
        before, after = ports_across_an_idle_pause(base_url, pause_seconds)
    finally:
        service.stop()
    assert (before == after) is kept
