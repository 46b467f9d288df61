"""A small multi-tenant world for the access-control tests (imported by name: this folder is on the path).

Two manufacturers (WMIs AAA and BBB), each overseen by its own authority, and the Commission with an
auditor and an admin; keys for each role plus a revoked, an expired and an unknown key. Inputs go in
over HTTP with the manufacturer's key and are correlated by the real worker code (``Worker.run_job``:
input layer, simcore, verdict, draw, EC record, ledger), in this process.
"""

from __future__ import annotations

import copy
import json
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cache

from access_helpers import bearer, organisation_key
from fastapi.testclient import TestClient

from app.inputs.jsonform import example_case
from app.jobs import queue
from app.jobs.worker import Worker
from app.main import create_app
from app.security import new_api_key
from app.services.access import create_key, revoke_key

TENANTS = {"A": "AAA", "B": "BBB"}


@cache
def demo_case() -> dict:
    return example_case()


def case_for(wmi: str, case: dict | None = None, serial: str = "0000") -> bytes:
    """The demo case (or ``case``) as JSON, its family id naming the manufacturer ``wmi``."""
    case = copy.deepcopy(case or demo_case())
    case["vehicle_family_id"] = f"IP-10-{wmi}-2017-{serial}"
    return json.dumps(case).encode()


@dataclass
class World:
    client: TestClient
    settings: object
    session_factory: object
    keys: dict[str, str]
    objects: dict[str, dict[str, str]] = field(default_factory=dict)  # tenant -> kind -> id

    def submit(self, key: str, body: bytes, mode: str = "ta"):
        return self.client.post(
            f"/api/v1/submissions?mode={mode}",
            content=body,
            headers={**bearer(key), "content-type": "application/json"},
        )

    def run_queued_jobs(self) -> list[str]:
        """Runs every queued job with the real worker code; returns the job ids in order."""
        worker = Worker(self.settings, "test-worker")
        done = []
        try:
            while (claimed := queue.claim(self.session_factory, worker.name, 60)) is not None:
                worker.run_job(claimed)
                done.append(claimed.job_id)
        finally:
            worker.engine.dispose()
        return done


@contextmanager
def world_of(settings, session_factory, tenants: tuple[str, ...] = ("A", "B")):
    """Organisations, keys and one real TA result per tenant in ``tenants``, with a client of the app."""
    keys = {"authority": organisation_key(session_factory, "Authority A", "authority", "authority")}
    organisation_key(session_factory, "Authority B", "authority", "authority")
    keys["manufacturer"] = organisation_key(
        session_factory, "Manufacturer A", "manufacturer", "manufacturer", ["AAA"], ["Authority A"]
    )
    keys["manufacturer_b"] = organisation_key(
        session_factory, "Manufacturer B", "manufacturer", "manufacturer", ["BBB"], ["Authority B"]
    )
    keys["auditor"] = organisation_key(session_factory, "Commission", "commission", "auditor")
    keys["admin"] = create_key(session_factory, "Commission", "admin").key
    revoked = create_key(session_factory, "Manufacturer A", "manufacturer")
    revoke_key(session_factory, revoked.key_id)
    keys["revoked"] = revoked.key
    keys["expired"] = create_key(session_factory, "Manufacturer A", "manufacturer", valid_days=1e-6).key
    keys["unknown"] = new_api_key()[1]
    time.sleep(0.1)  # the expired key's 0.09 s run out

    with TestClient(create_app(settings)) as client:
        world = World(client, settings, session_factory, keys)
        owners = {"A": keys["manufacturer"], "B": keys["manufacturer_b"]}
        for tenant in tenants:
            accepted = world.submit(owners[tenant], case_for(TENANTS[tenant]))
            assert accepted.status_code == 202, accepted.text
            world.objects[tenant] = {"job": accepted.json()["job_id"]}
        world.run_queued_jobs()
        for tenant, objects in world.objects.items():
            result = client.get(f"/api/v1/results/{objects['job']}", headers=bearer(owners[tenant])).json()
            objects["result"] = result["result_id"]
            objects["notification"] = result["notification_id"]
            objects["family"] = result["family_id"]
        yield world
