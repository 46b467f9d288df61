"""Driving the portal's forms from a test client: the CSRF token of a page, and signing in with a key."""

from __future__ import annotations

import re

from fastapi.testclient import TestClient


def csrf_of(page_html: str) -> str:
    return re.search(r'name="csrf_token" value="([^"]+)"', page_html).group(1)


def sign_in(client: TestClient, key: str):
    token = csrf_of(client.get("/portal/sign-in").text)
    return client.post("/portal/sign-in", data={"api_key": key, "csrf_token": token, "next": ""})
