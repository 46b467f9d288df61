"""Every route × every role × own/other tenant, with the expected status, on SQLite and PostgreSQL.

"own" objects belong to Manufacturer A (overseen by Authority A, whose keys are the ``authority`` role
here); "other" objects to Manufacturer B. Another tenant's object is 404, never 403; a role that may not
use a route is 403; no key, or an unknown, revoked or expired one, is 401. The results come from the
real pipeline (see ``access_world``). Only health, readiness and the public key answer without a key;
the API documentation takes any key (or a portal session: see the portal tests), the metrics an admin
or auditor key. A route of the app missing from the matrix fails the test.
"""

from __future__ import annotations

import itertools

import pytest
from access_helpers import bearer
from access_world import case_for, world_of
from fastapi.routing import APIRoute

from app.main import create_app
from app.portal.routes import PREFIX as PORTAL_PREFIX
from app.services.access import create_key

ROLES = ("none", "unknown", "revoked", "expired", "manufacturer", "authority", "auditor", "admin")
NOT_AUTHENTICATED = {"none": 401, "unknown": 401, "revoked": 401, "expired": 401}


def expect(manufacturer: int, authority: int, auditor: int, admin: int) -> dict[str, int]:
    return {**NOT_AUTHENTICATED, "manufacturer": manufacturer, "authority": authority, "auditor": auditor,
            "admin": admin}  # fmt: skip


PUBLIC = dict.fromkeys(ROLES, 200)
NOT_FOUND = dict.fromkeys(ROLES, 404)  # FastAPI's default documentation routes are not served
READ_OWN = expect(manufacturer=200, authority=200, auditor=200, admin=403)
READ_OTHER = expect(manufacturer=404, authority=404, auditor=200, admin=403)
SUBMIT_OWN = expect(manufacturer=202, authority=202, auditor=403, admin=403)
SUBMIT_OTHER = expect(manufacturer=403, authority=403, auditor=403, admin=403)
AUDIT = expect(manufacturer=403, authority=403, auditor=200, admin=403)
ADMIN_READ = expect(manufacturer=403, authority=403, auditor=403, admin=200)
ADMIN_WRITE = expect(manufacturer=403, authority=403, auditor=403, admin=201)
ANY_KEY = expect(manufacturer=200, authority=200, auditor=200, admin=200)
METRICS = expect(manufacturer=403, authority=403, auditor=200, admin=200)

# (method, route, tenant, expected status by role); tenant None: the route names no tenant's object
MATRIX = [
    ("POST", "/api/v1/submissions", "own", SUBMIT_OWN),
    ("POST", "/api/v1/submissions", "other", SUBMIT_OTHER),
    *(
        ("GET", route, tenant, READ_OWN if tenant == "own" else READ_OTHER)
        for route in (
            "/api/v1/jobs/{job_id}",
            "/api/v1/results/{result_id}",
            "/api/v1/results/{result_id}/report.xlsx",
            "/api/v1/notifications/{notification_id}",
            "/api/v1/cases/{family_id}",
        )
        for tenant in ("own", "other")
    ),
    # an unknown test of a family: 404 for whoever may read the family, and for whoever may not
    *(("GET", "/api/v1/cases/{family_id}/tests/{unknown_id}/report", tenant, expect(404, 404, 404, 403))
      for tenant in ("own", "other")),
    # closing a just-correlated case: the authority's step, which does not follow from its state (409)
    ("POST", "/api/v1/cases/{family_id}/steps", "own", expect(manufacturer=403, authority=409, auditor=403, admin=403)),
    ("POST", "/api/v1/cases/{family_id}/steps", "other", expect(manufacturer=404, authority=404, auditor=403, admin=403)),
    # a test recorded with an empty form: only an authority gets as far as the form's errors
    *(("POST", "/api/v1/cases/{family_id}/tests", tenant, expect(manufacturer=403, authority=422, auditor=403, admin=403))
      for tenant in ("own", "other")),
    *(
        ("GET", route, None, AUDIT)
        for route in (
            "/api/v1/audit/results",
            "/api/v1/audit/statistics",
            "/api/v1/audit/results.csv",
            "/api/v1/audit/results.xlsx",
            "/api/v1/audit/access-log",
            "/api/v1/audit/deviation-factors",
            "/api/v1/audit/deviation-factors.{extension}",
        )
    ),
    ("GET", "/api/v1/admin/organisations", None, ADMIN_READ),
    ("POST", "/api/v1/admin/organisations", None, ADMIN_WRITE),
    ("GET", "/api/v1/admin/keys", None, ADMIN_READ),
    ("POST", "/api/v1/admin/keys", None, ADMIN_WRITE),
    ("DELETE", "/api/v1/admin/keys/{key_id}", None, ADMIN_READ),
    *(("GET", route, None, PUBLIC) for route in ("/healthz", "/readyz", "/api/v1/keys")),
    *(("GET", route, None, ANY_KEY) for route in ("/openapi.json", "/docs")),
    ("GET", "/metrics", None, METRICS),
    *(("GET", route, None, NOT_FOUND) for route in ("/redoc", "/docs/oauth2-redirect")),
]  # fmt: skip


def request_for(world, method: str, route: str, tenant: str | None, serial: itertools.count):
    """The concrete request of a matrix cell: ids of the tenant's objects, bodies for the writes."""
    objects = world.objects["A" if tenant != "other" else "B"]
    path = route.format(
        job_id=objects["job"],
        result_id=objects["result"],
        notification_id=objects["notification"],
        family_id=objects["family"],
        unknown_id="00000000-0000-4000-8000-000000000000",
        extension="csv",
        key_id=create_key(world.session_factory, "Manufacturer A", "manufacturer").key_id
        if "{key_id}" in route
        else "",
    )
    number = next(serial)
    if route == "/api/v1/submissions":
        body = case_for("AAA" if tenant == "own" else "BBB", serial=f"{number:04d}")
        return {"method": method, "url": path + "?mode=ta", "content": body,
                "headers": {"content-type": "application/json"}}  # fmt: skip
    if route == "/api/v1/admin/organisations" and method == "POST":
        return {"method": method, "url": path, "json": {"name": f"Authority {number}", "kind": "authority"}}
    if route == "/api/v1/admin/keys" and method == "POST":
        return {
            "method": method,
            "url": path,
            "json": {"organisation": "Manufacturer A", "role": "manufacturer"},
        }
    if route == "/api/v1/cases/{family_id}/steps":
        return {"method": method, "url": path, "json": {"step": "close"}}
    return {"method": method, "url": path}


@pytest.fixture
def world(settings, session_factory):
    with world_of(settings, session_factory) as world:
        yield world


def test_every_route_every_role_own_and_other_tenant(world):
    serial = itertools.count(1)
    outcomes, wrong = [], []
    for (method, route, tenant, expected), role in itertools.product(MATRIX, ROLES):
        request = request_for(world, method, route, tenant, serial)
        headers = {**request.pop("headers", {}), **(bearer(world.keys[role]) if role != "none" else {})}
        status = world.client.request(**request, headers=headers).status_code
        outcomes.append((method, route, tenant, role, status))
        if status != expected[role]:
            wrong.append(f"{method} {route} [{tenant or '-'}] as {role}: {status}, expected {expected[role]}")
    assert wrong == [], "\n".join(wrong)
    assert len(outcomes) == len(MATRIX) * len(ROLES)

    # what an authority submits for a manufacturer it oversees belongs to that manufacturer
    accepted = world.submit(world.keys["authority"], case_for("AAA", serial="9999"))
    job_url = f"/api/v1/jobs/{accepted.json()['job_id']}"
    readers = {role: world.client.get(job_url, headers=bearer(world.keys[role])).status_code
               for role in ("authority", "manufacturer", "manufacturer_b", "auditor")}  # fmt: skip
    assert readers == {"authority": 200, "manufacturer": 200, "manufacturer_b": 404, "auditor": 200}


def test_the_matrix_covers_every_route_outside_the_portal(settings):
    routes = {
        (method, route.path)
        for route in create_app(settings).routes
        if isinstance(route, APIRoute) and not route.path.startswith(PORTAL_PREFIX)
        for method in route.methods
    }
    covered = {(method, route) for method, route, _tenant, _expected in MATRIX}
    assert routes - covered == set(), "routes without a row in the access matrix"
