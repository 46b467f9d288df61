"""API keys on SQLite and PostgreSQL: their form, both headers, revocation and expiry, the per-key
submission rate limit, and that a key is never in the logs, in an answer (but the one creating it) or
in the database in clear. The result read here comes from the real pipeline (``access_world``)."""

from __future__ import annotations

import logging
import random
from concurrent.futures import ThreadPoolExecutor

import pytest
from access_helpers import bearer
from access_world import case_for, world_of
from click.testing import CliRunner
from fastapi.testclient import TestClient
from helpers.processes import wait_until
from sqlalchemy import func, select, text

from app.cli import main as co2ta
from app.db.models import ApiKey, Base, Job, Submission, SubmissionBucket
from app.main import create_app
from app.security import RateLimited, authenticate, key_sha256, take_submission_token
from app.services.access import create_key
from app.services.submissions import submit


@pytest.fixture
def world(settings, session_factory):
    with world_of(settings, session_factory, tenants=("A",)) as world:
        yield world


@pytest.fixture
def keys_world(settings, session_factory):
    """The organisations and keys only (no correlation)."""
    with world_of(settings, session_factory, tenants=()) as world:
        yield world


# an authenticated reader gets 404 for a job that does not exist, everyone else 401 or 403
NO_SUCH_JOB = "/api/v1/jobs/00000000-0000-0000-0000-000000000000"


def test_a_key_is_random_shown_once_and_stored_as_its_hash(keys_world):
    world = keys_world
    key = world.keys["manufacturer"]
    prefix, key_id, secret = key.split("_", 2)
    assert prefix == "co2ta" and len(secret) >= 43  # token_urlsafe(32): 32 random bytes
    with world.session_factory() as session:
        row = session.get(ApiKey, key_id)
    assert row.key_sha256 == key_sha256(key) and row.role == "manufacturer"
    listed = world.client.get("/api/v1/admin/keys", headers=bearer(world.keys["admin"])).json()["keys"]
    assert key_id in {entry["key_id"] for entry in listed} and all("key" not in entry for entry in listed)
    for valid_days in (0, 1e308):
        refused = world.client.post("/api/v1/admin/keys", headers=bearer(world.keys["admin"]), json={
            "organisation": "Manufacturer A", "role": "manufacturer", "valid_days": valid_days})  # fmt: skip
        assert refused.status_code == 422 and refused.json()["errors"][0]["loc"] == "valid_days"
    wrong_role = world.client.post("/api/v1/admin/keys", headers=bearer(world.keys["admin"]),
                                   json={"organisation": "Manufacturer A", "role": "auditor"})  # fmt: skip
    assert wrong_role.status_code == 422 and wrong_role.json()["errors"][0]["rule"] == "role_for_kind"


def test_organisations_are_checked_when_created(keys_world):
    def create(**body):
        return keys_world.client.post("/api/v1/admin/organisations", json=body, headers=bearer(keys_world.keys["admin"]))

    made = create(name="Maker C", kind="manufacturer", wmis=["ccc", "CCC"], overseen_by=["Authority A"] * 2)
    assert made.status_code == 201 and made.json()["wmis"] == ["CCC"] and made.json()["overseen_by"] == ["Authority A"]
    for body, (loc, rule) in (
        ({"name": "Maker C", "kind": "manufacturer"}, ("name", "unique")),
        ({"name": "Maker D", "kind": "manufacturer", "wmis": ["CCC"]}, ("wmi", "unique")),
        ({"name": "Maker D", "kind": "manufacturer", "wmis": ["TOOLONG"]}, ("wmi", "format")),
        ({"name": "Maker D", "kind": "manufacturer", "overseen_by": ["Maker C"]}, ("overseen_by", "authority")),
        ({"name": "Maker D", "kind": "manufacturer", "overseen_by": ["Nobody"]}, ("overseen_by", "exists")),
        ({"name": "TAA D", "kind": "authority", "wmis": ["DDD"]}, ("kind", "manufacturer_only")),
    ):
        refused = create(**body)
        assert refused.status_code == 422, body
        assert (refused.json()["errors"][0]["loc"], refused.json()["errors"][0]["rule"]) == (loc, rule), body


def test_both_headers_work_and_anything_else_is_a_401(keys_world):
    world, job_url = keys_world, NO_SUCH_JOB
    key = world.keys["manufacturer"]
    assert world.client.get(job_url, headers={"X-API-Key": key}).status_code == 404
    assert world.client.get(job_url, headers={"Authorization": f"Bearer {key}"}).status_code == 404
    for headers in ({}, {"Authorization": f"Basic {key}"}, {"Authorization": "Bearer "}, {"X-API-Key": key[:-1]}):
        refused = world.client.get(job_url, headers=headers)
        assert refused.status_code == 401 and refused.headers["www-authenticate"] == "Bearer", headers


def test_revocation_and_expiry_take_effect_at_once(keys_world):
    world, job_url = keys_world, NO_SUCH_JOB
    created = create_key(world.session_factory, "Manufacturer A", "manufacturer")
    assert world.client.get(job_url, headers=bearer(created.key)).status_code == 404
    environment = {"CO2TA_DATABASE_URL": world.settings.database_url, "CO2TA_DATA_DIR": str(world.settings.data_dir)}
    revoked = CliRunner().invoke(co2ta, ["keys", "revoke", created.key_id], env=environment)
    assert revoked.exit_code == 0 and f"API key {created.key_id} revoked at" in revoked.output
    refused = world.client.get(job_url, headers=bearer(created.key))
    assert refused.status_code == 401 and f"API key {created.key_id} was revoked" in refused.json()["detail"]
    listed = CliRunner().invoke(co2ta, ["keys", "list"], env=environment).output
    assert f"{created.key_id}\tManufacturer A\tmanufacturer" in listed and "revoked" in listed
    assert created.key.split("_", 2)[2] not in listed
    assert CliRunner().invoke(co2ta, ["keys", "revoke", "nope"], env=environment).exit_code != 0
    expired = world.client.get(job_url, headers=bearer(world.keys["expired"]))
    assert expired.status_code == 401 and "expired at" in expired.json()["detail"]


def test_submissions_are_rate_limited_per_key_by_every_api_process_together(settings, session_factory, keys_world):
    """The bucket is in the database: a second API process (another app on the same database) and a
    restart see the tokens the first one took."""
    world = keys_world
    limited = settings.model_copy(update={"submission_burst": 3, "submission_rate_per_minute": 1.0})
    other = create_key(session_factory, "Manufacturer A", "manufacturer").key
    with TestClient(create_app(limited)) as first, TestClient(create_app(limited)) as second:

        def submit(client: TestClient, key: str, body: bytes = b"{}"):
            return client.post("/api/v1/submissions", content=body, headers={**bearer(key),
                               "content-type": "application/json"})  # fmt: skip

        assert submit(first, world.keys["manufacturer"], case_for("AAA")).status_code == 202
        assert submit(second, world.keys["manufacturer"]).status_code == 422  # invalid inputs count too
        assert submit(first, world.keys["manufacturer"]).status_code == 422
        for client in (first, second):
            refused = submit(client, world.keys["manufacturer"])
            assert refused.status_code == 429 and 1 <= int(refused.headers["retry-after"]) <= 61
            assert "CO2TA_SUBMISSION_RATE_PER_MINUTE" in refused.json()["detail"]
        assert submit(first, other).status_code == 422  # another key has its own bucket
        refused_valid = submit(second, world.keys["manufacturer"], case_for("AAA"))
        assert refused_valid.status_code == 429
        with session_factory() as session:  # a valid input refused for want of a token: nothing stored
            assert session.scalar(select(func.count()).select_from(Submission)) == 1
            assert session.scalar(select(func.count()).select_from(Job)) == 1
        assert first.get(NO_SUCH_JOB, headers=bearer(world.keys["manufacturer"])).status_code == 404  # reads: free
    with TestClient(create_app(limited)) as restarted:
        assert submit(restarted, world.keys["manufacturer"]).status_code == 429


def test_a_bucket_refills_at_the_rate_up_to_the_burst_and_a_refusal_changes_nothing(session_factory):
    def take(now_s: float) -> float:
        """0 when a token was taken, else the seconds to wait."""
        try:
            with session_factory.begin() as session:
                take_submission_token(session, "k1", per_minute=6.0, burst=3, now_s=now_s)
        except RateLimited as limited:
            return limited.retry_after_seconds
        return 0.0

    assert [take(1000.0) for _ in range(3)] == [0.0, 0.0, 0.0]
    assert take(1000.0) == pytest.approx(10.0)  # 6 per minute: one token every 10 s
    assert take(1004.0) == pytest.approx(6.0)  # the refusal at 1000 s did not restart the refill
    assert take(1010.0) == 0.0 and take(1010.0) == pytest.approx(10.0)
    assert [take(2000.0) for _ in range(4)][-1] == pytest.approx(10.0)  # a long pause refills 3, not 99
    assert take(1500.0) == pytest.approx(10.0)  # the clock stepped back: nothing refilled, nothing owed
    with session_factory() as session:
        bucket = session.get(SubmissionBucket, "k1")
    assert bucket.tokens == pytest.approx(0.0) and bucket.refilled_at_s == 2000.0


def test_the_one_statement_take_refills_as_the_python_rule_does(session_factory):
    """A bucket with a token loses it in one UPDATE (SQL arithmetic); an empty one is judged in Python.
    Both must give the same tokens and times as ``_tokens_or_raise`` on any state."""
    randomness = random.Random(7)
    for index in range(200):
        key_id = f"k{index}"
        tokens, refilled_at_s = randomness.uniform(0.0, 5.0), randomness.uniform(1000.0, 1100.0)
        now_s, per_minute = randomness.uniform(990.0, 1200.0), randomness.choice([0.5, 6.0, 60.0, 1e3])
        with session_factory.begin() as session:
            session.add(SubmissionBucket(key_id=key_id, tokens=tokens, refilled_at_s=refilled_at_s))
        expected = min(5.0, tokens + max(0.0, now_s - refilled_at_s) * per_minute / 60.0)
        try:
            with session_factory.begin() as session:
                take_submission_token(session, key_id, per_minute=per_minute, burst=5, now_s=now_s)
        except RateLimited as limited:
            assert expected < 1.0
            assert limited.retry_after_seconds == pytest.approx((1.0 - expected) * 60.0 / per_minute)
            expected_row = (tokens, refilled_at_s)  # a refusal changes nothing
        else:
            assert expected >= 1.0
            expected_row = (expected - 1.0, max(now_s, refilled_at_s))
        with session_factory() as session:
            bucket = session.get(SubmissionBucket, key_id)
            assert (bucket.tokens, bucket.refilled_at_s) == pytest.approx(expected_row, rel=1e-12)


def test_processes_racing_for_a_new_keys_bucket_take_exactly_the_burst(session_factory):
    def take() -> bool:
        try:
            with session_factory.begin() as session:
                take_submission_token(session, "racing", per_minute=1e-6, burst=5)
        except RateLimited:
            return False
        return True

    with ThreadPoolExecutor(8) as pool:
        granted = list(pool.map(lambda _: take(), range(16)))
    assert sum(granted) == 5


def test_a_valid_input_whose_last_token_went_meanwhile_is_refused_and_stores_nothing(
    settings, session_factory, keys_world
):
    """Another submission of the key takes the last token while this input is validated: this one's write
    transaction, which takes its token after inserting the input and its job, is rolled back."""
    with session_factory() as session:
        principal = authenticate(session, keys_world.keys["manufacturer"])
    limited = settings.model_copy(update={"submission_burst": 1, "submission_rate_per_minute": 1e-6})

    def another_submission_takes_the_last_token() -> None:
        with session_factory.begin() as session:
            take_submission_token(session, principal.key_id, limited.submission_rate_per_minute, 1)

    with pytest.raises(RateLimited):
        submit(session_factory, limited, case_for("AAA"), mode="declaration", principal=principal,
               on_validated=another_submission_takes_the_last_token)  # fmt: skip
    with session_factory() as session:
        assert session.scalar(select(func.count()).select_from(Submission)) == 0
        assert session.scalar(select(func.count()).select_from(Job)) == 0
        assert session.get(SubmissionBucket, principal.key_id).tokens == pytest.approx(0.0, abs=1e-6)


@pytest.mark.postgres
def test_on_postgresql_a_submission_waits_for_its_keys_bucket_only_once_its_input_is_written(
    settings, session_factory, keys_world
):
    """Every submission of a key updates the key's bucket row, locked until its commit. A submission
    takes its token last in its write transaction, so that one waiting for another of its key's waits
    for that one's commit only, not for its 900 kB insert as well: seen here as the waiting submission
    already holding its insert's lock on ``submissions``."""
    if session_factory.kw["bind"].dialect.name != "postgresql":
        pytest.skip("row locks of concurrent writers: PostgreSQL (SQLite has one writer at a time)")
    key = keys_world.keys["manufacturer"]
    with session_factory() as session:
        key_id = authenticate(session, key).key_id
    headers = {**bearer(key), "content-type": "application/json"}
    with TestClient(create_app(settings)) as client, ThreadPoolExecutor(1) as pool:
        assert client.post("/api/v1/submissions", content=case_for("AAA"), headers=headers).status_code == 202
        with session_factory.begin() as holder:  # another submission of the key, between token and commit
            holder.execute(select(SubmissionBucket).where(SubmissionBucket.key_id == key_id).with_for_update())
            waiting = pool.submit(client.post, "/api/v1/submissions", content=case_for("AAA"), headers=headers)
            blocked = wait_until(
                lambda: _backend_waiting_for_a_lock(session_factory), 20, "a submission waiting for a lock"
            )
            holds_insert = holder.scalar(
                text(
                    "SELECT count(*) FROM pg_locks WHERE pid = :pid AND granted"
                    " AND relation = 'submissions'::regclass AND mode = 'RowExclusiveLock'"
                ),
                {"pid": blocked.pid},
            )
            assert "UPDATE submission_buckets" in blocked.query and holds_insert == 1
        assert waiting.result(timeout=30).status_code == 202


def _backend_waiting_for_a_lock(session_factory):
    """A backend of this database that waits for a lock (its pid and query), or None. A look of its own
    transaction: within one, PostgreSQL shows the activity as first read."""
    with session_factory() as session:
        return session.execute(
            text(
                "SELECT pid, query FROM pg_stat_activity WHERE datname = current_database()"
                " AND pid <> pg_backend_pid() AND wait_event_type = 'Lock'"
            )
        ).first()


def test_keys_never_appear_in_logs_answers_or_the_database(world, caplog):
    caplog.set_level(logging.DEBUG)
    keys = dict(world.keys)
    created = CliRunner().invoke(
        co2ta, ["keys", "create", "--org", "Manufacturer A", "--role", "manufacturer"],
        env={"CO2TA_DATABASE_URL": world.settings.database_url, "CO2TA_DATA_DIR": str(world.settings.data_dir)},
    )  # fmt: skip
    assert created.exit_code == 0
    keys["cli"] = created.stdout.strip()
    from_admin = world.client.post(
        "/api/v1/admin/keys", json={"organisation": "Manufacturer B", "role": "manufacturer"},
        headers=bearer(keys["admin"]),
    ).json()  # fmt: skip
    keys["admin_created"] = from_admin["key"]  # this answer is the one place a key is shown

    answers = []
    own, job_id = world.objects["A"]["result"], world.objects["A"]["job"]
    for role, key in keys.items():
        for method, path, body in (
            ("GET", f"/api/v1/results/{own}", None),
            ("GET", f"/api/v1/jobs/{job_id}", None),
            ("GET", "/api/v1/results/00000000-0000-0000-0000-000000000000", None),
            ("GET", "/api/v1/audit/statistics?gearbox_type=x", None),
            ("POST", "/api/v1/submissions?mode=ta", b'{"vehicle_family_id": 7}'),
            ("POST", "/api/v1/submissions?mode=ta", case_for("BBB")),
            ("GET", "/api/v1/admin/keys", None),
        ):
            response = world.client.request(
                method, path, content=body, headers={**bearer(key), "content-type": "application/json"}
            )
            answers.append(f"{role} {method} {path} {response.status_code} {response.headers} {response.text}")
    assert {answer.split(" ")[3] for answer in answers} >= {"200", "401", "403", "404", "422"}
    world.run_queued_jobs()  # the worker's logs too

    everything_logged = caplog.text + created.stderr
    with world.session_factory() as session:
        stored = [
            repr(row) for table in Base.metadata.sorted_tables for row in session.execute(select(table)).all()
        ]
        hashes = set(session.scalars(select(ApiKey.key_sha256)))
        if session.bind.dialect.name == "postgresql":  # also the raw text PostgreSQL holds
            stored += [str(row) for row in session.execute(text("SELECT key_sha256, key_id FROM api_keys"))]
    database = "\n".join(stored)
    for role, key in keys.items():
        secret = key.split("_", 2)[2]  # the key id is hex; the secret may hold "_"
        assert secret not in everything_logged, f"the {role} key is in the logs"
        assert secret not in "\n".join(answers), f"the {role} key is in an answer"
        assert secret not in database, f"the {role} key is in the database"
        assert key_sha256(key) in hashes or role == "unknown"
