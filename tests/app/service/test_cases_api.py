"""A family case after its verdict, through the HTTP API on SQLite and PostgreSQL: the manufacturer's
choice, the authority's physical test, the official value, De and the verification factor in new signed
records chained to the first EC record (which stays as it was), who may do what, two authorities at once,
and the auditor's export of De per family. The correlations are the real pipeline's (``access_world``)."""

from __future__ import annotations

import copy
import csv
import io
import json
import threading
from functools import cache

import openpyxl
import pytest
from access_helpers import bearer
from access_world import case_for, demo_case, world_of
from click.testing import CliRunner

from app.cli import main
from app.config import VerdictPolicy
from app.ta.ledger import verify as verify_ledger
from app.ta.records import verify_chain
from app.ta.signing import load_public_key

FAMILY_SERIALS = range(1, 60)


@cache
def test_report_xlsx(title: str = "NEDC test report") -> bytes:
    """A real workbook, made once (openpyxl writes the time into it)."""
    workbook = openpyxl.Workbook()
    workbook.active.append([title, "CO2 [g/km]"])
    buffer = io.BytesIO()
    workbook.save(buffer)
    return buffer.getvalue()


test_report_xlsx.__test__ = False  # a helper, not a test


def submit_until(world, key, body_for, wanted) -> dict:
    """Submits families (serials 0001, 0002, …) until one's case answers ``wanted(case)``; that case."""
    for serial in FAMILY_SERIALS:
        accepted = world.submit(key, body_for(f"{serial:04d}"))
        assert accepted.status_code == 202, accepted.text
        world.run_queued_jobs()
        family = f"IP-10-AAA-2017-{serial:04d}"
        case = world.client.get(f"/api/v1/cases/{family}", headers=bearer(key)).json()
        if wanted(case):
            return case
    pytest.fail("no family drew the wanted case")


def not_confirmed_h(serial: str) -> bytes:
    """The demo with a declared NEDC-H of 150 g/km: the model's 163.5 is 9 % above it."""
    case = copy.deepcopy(demo_case())
    case["nedc_h"]["declared_co2_g_km"] = 150.0
    return case_for("AAA", case, serial)


def measurement(vehicle: str, co2: float, **extra) -> dict:
    return {
        "data": {"vehicle": vehicle, "co2_g_km": str(co2), "udc_g_km": str(co2 * 1.15), "eudc_g_km": str(co2 * 0.92),
                 "laboratory": "TÜV Lab 3", "test_reference": f"NEDC-{vehicle}-001", "test_date": "2026-12-01",
                 **{name: str(value) for name, value in extra.items()}},
        "files": {"report": ("nedc-test.xlsx", test_report_xlsx(), "application/octet-stream")},
    }  # fmt: skip


def published_key(world):
    return load_public_key(world.client.get("/api/v1/keys").json()["keys"][0]["public_key_base64"])


@pytest.fixture
def world(settings, session_factory):
    with world_of(settings, session_factory, tenants=()) as world:
        yield world


@pytest.fixture
def sampling_world(settings, session_factory):
    """Half the families sampled (draw 50-74: vehicle H, 75-99: vehicle L), so that a sampled one comes soon."""
    settings = settings.model_copy(update={"verdict_policy": VerdictPolicy(sampling_rate_pct=50)})
    with world_of(settings, session_factory, tenants=()) as world:
        yield world


def test_a_not_confirmed_case_where_the_manufacturer_requests_a_test_takes_the_measured_value(world):
    keys, client = world.keys, world.client
    case = submit_until(
        world, keys["manufacturer"], not_confirmed_h, lambda case: case["state"] == "not_confirmed"
    )
    family = case["family_id"]
    assert [step["step"] for step in case["next_steps"]] == ["accept_correlation", "request_test"]
    assert case["vehicles"]["H"]["official_g_km"] is None
    assert case["vehicles"]["L"]["official_source"] == "declared"  # L's declared value was confirmed

    # the authority may not choose for the manufacturer, nor test before the manufacturer asked
    refused = client.post(
        f"/api/v1/cases/{family}/steps", json={"step": "request_test"}, headers=bearer(keys["authority"])
    )
    assert refused.status_code == 403 and "manufacturer" in refused.json()["detail"]
    early = client.post(
        f"/api/v1/cases/{family}/tests", **measurement("H", 160.0), headers=bearer(keys["authority"])
    )
    assert early.status_code == 409, early.text

    requested = client.post(
        f"/api/v1/cases/{family}/steps", json={"step": "request_test"}, headers=bearer(keys["manufacturer"])
    )
    assert requested.status_code == 200, requested.text
    assert requested.json()["state"] == "physical_test_requested"
    again = client.post(
        f"/api/v1/cases/{family}/steps",
        json={"step": "accept_correlation"},
        headers=bearer(keys["manufacturer"]),
    )
    assert again.status_code == 409  # the choice is made

    # a manufacturer never records a test; a test of the confirmed vehicle is not due
    assert (
        client.post(
            f"/api/v1/cases/{family}/tests", **measurement("H", 160.0), headers=bearer(keys["manufacturer"])
        ).status_code
        == 403
    )
    not_due = client.post(
        f"/api/v1/cases/{family}/tests", **measurement("L", 146.0), headers=bearer(keys["authority"])
    )
    assert not_due.status_code == 422 and not_due.json()["errors"][0]["loc"] == "vehicle"

    recorded = client.post(
        f"/api/v1/cases/{family}/tests", **measurement("H", 158.4), headers=bearer(keys["authority"])
    )
    assert recorded.status_code == 201, recorded.text
    view = recorded.json()
    assert view["state"] == "physical_test_recorded"
    assert view["vehicles"]["H"]["official_g_km"] == 158.4
    assert view["vehicles"]["H"]["official_source"] == "measured"
    assert view["vehicles"]["H"]["deviation_factor"] is None  # not a random test
    test = view["tests"][0]
    report = client.get(
        f"/api/v1/cases/{family}/tests/{test['test_id']}/report", headers=bearer(keys["manufacturer"])
    )
    assert (
        report.content == test_report_xlsx() and report.headers["x-content-sha256"] == test["report_sha256"]
    )

    # the correlation report carries the official value once known
    report = client.get(
        f"/api/v1/results/{view['result_id']}/report.xlsx", headers=bearer(keys["manufacturer"])
    )
    sheet = openpyxl.load_workbook(io.BytesIO(report.content))["Life cycle"]
    rows = {row[0]: row for row in sheet.iter_rows(values_only=True) if row and row[0]}
    assert rows["State"][1] == "physical_test_recorded"
    assert rows["H"][3] == 158.4 and rows["H"][4] == "measured" and rows["L"][4] == "declared"

    closed = client.post(
        f"/api/v1/cases/{family}/steps", json={"step": "close"}, headers=bearer(keys["authority"])
    )
    assert closed.status_code == 200 and closed.json()["state"] == "closed"
    records = closed.json()["records"]
    assert [record["step"] for record in records] == ["correlated", "request_test", "record_test", "close"]
    assert records[-1]["record"]["vehicles"]["H"]["official_g_km"] == 158.4
    assert closed.json()["chain"] == {
        "verified": True,
        "problems": [],
        "key_id": records[0]["record"]["key_id"],
    }


def test_a_sampled_case_gives_de_and_the_verification_factor_in_a_new_signed_chained_record(
    sampling_world, tmp_path
):
    world = sampling_world
    keys, client = world.keys, world.client
    case = submit_until(world, keys["manufacturer"], lambda serial: case_for("AAA", serial=serial),
                        lambda case: case["state"] == "sampled")  # fmt: skip
    family, draw = case["family_id"], case["draw"]
    vehicle = "H" if draw["draw"] <= 74 else "L"
    assert draw["tested_vehicle"] == vehicle
    other = "L" if vehicle == "H" else "H"
    wrong = client.post(
        f"/api/v1/cases/{family}/tests", **measurement(other, 150.0), headers=bearer(keys["authority"])
    )
    assert wrong.status_code == 422 and f"names vehicle {vehicle}" in wrong.json()["errors"][0]["message"]

    declared = case["vehicles"][vehicle]["declared_g_km"]
    predicted = case["vehicles"][vehicle]["predicted_g_km"]
    measured = round(declared * 1.05, 2)  # 5 % above the declared value: verification factor 1
    first_record = client.get(f"/api/v1/notifications/{case['records'][0]['record']['record_id']}",
                              headers=bearer(keys["auditor"])).json()["record"]  # fmt: skip
    recorded = client.post(
        f"/api/v1/cases/{family}/tests", **measurement(vehicle, measured), headers=bearer(keys["authority"])
    )
    assert recorded.status_code == 201, recorded.text
    view = recorded.json()
    values = view["vehicles"][vehicle]
    assert values["deviation_factor"] == round((measured - declared) / declared, 4)
    assert values["verification_factor"] == 1
    assert (
        values["official_source"] == "declared"
    )  # confirmed: the random test corrects the fleet, not the vehicle
    assert abs(measured / predicted - 1) < 0.15

    step = view["records"][-1]["record"]
    assert step["step"] == "record_test" and step["sequence"] == 2
    assert step["deviation_rule"]["provisional"] is True
    assert step["vehicles"][vehicle]["deviation_factor"] == values["deviation_factor"]
    key = published_key(world)
    assert verify_chain([record["record"] for record in view["records"]], key) == []
    # the first EC record is as it was, and the step points to it
    assert (
        client.get(
            f"/api/v1/notifications/{first_record['record_id']}", headers=bearer(keys["auditor"])
        ).json()["record"]
        == first_record
    )
    assert step["first_record_id"] == first_record["record_id"]
    tampered = [
        first_record,
        {**step, "vehicles": {**step["vehicles"], vehicle: {**values, "verification_factor": 0}}},
    ]
    assert verify_chain(tampered, key) == [
        f"record 2 ({step['record_id']}): the record's signature does not verify with this public key"
    ]
    # co2ta verify checks the chain as the time line gives it, with the published key
    public_pem = tmp_path / "public.pem"
    public_pem.write_text(client.get("/api/v1/keys").json()["keys"][0]["public_key_pem"])
    (tmp_path / "case.json").write_text(json.dumps(view))
    (tmp_path / "tampered.json").write_text(json.dumps(tampered))
    verified = CliRunner().invoke(
        main, ["verify", str(tmp_path / "case.json"), "--public-key", str(public_pem)]
    )
    assert verified.exit_code == 0 and "chain of 2 records" in verified.output, verified.output
    refused = CliRunner().invoke(
        main, ["verify", str(tmp_path / "tampered.json"), "--public-key", str(public_pem)]
    )
    assert refused.exit_code == 1 and "record 2" in refused.output

    # a second test of the vehicle is a correction with a reason, or nothing
    second = client.post(
        f"/api/v1/cases/{family}/tests", **measurement(vehicle, declared), headers=bearer(keys["authority"])
    )
    assert second.status_code == 409
    no_reason = client.post(f"/api/v1/cases/{family}/tests", **measurement(vehicle, declared, correction="true"),
                            headers=bearer(keys["authority"]))  # fmt: skip
    assert no_reason.status_code == 422 and no_reason.json()["errors"][0]["loc"] == "reason"
    corrected = client.post(f"/api/v1/cases/{family}/tests",
                            **measurement(vehicle, declared, correction="true", reason="bag analyser recalibrated"),
                            headers=bearer(keys["authority"]))  # fmt: skip
    assert corrected.status_code == 201, corrected.text
    assert corrected.json()["vehicles"][vehicle]["verification_factor"] == 0
    assert [test["revision"] for test in corrected.json()["tests"]] == [1, 2]
    with world.session_factory() as session:
        assert verify_ledger(session, key, corrected.json()["chain"]["key_id"]).problems == []

    # a value far from the prediction needs a confirmation and a reason
    far = client.post(f"/api/v1/cases/{family}/tests",
                      **measurement(vehicle, predicted * 1.3, correction="true", reason="retest"),
                      headers=bearer(keys["authority"]))  # fmt: skip
    assert far.status_code == 422 and far.json()["errors"][0]["rule"] == "far_from_prediction"
    taken = client.post(f"/api/v1/cases/{family}/tests",
                        **measurement(vehicle, predicted * 1.3, correction="true", reason="retest, checked twice",
                                      confirm_far_from_prediction="true"),
                        headers=bearer(keys["authority"]))  # fmt: skip
    assert taken.status_code == 201, taken.text

    # the auditor's export lists De per family
    exported = client.get("/api/v1/audit/deviation-factors.csv", headers=bearer(keys["auditor"]))
    assert exported.status_code == 200
    rows = list(csv.DictReader(io.StringIO(exported.text)))
    row = next(row for row in rows if row["family_id"] == family)
    assert (
        row["tested_vehicle"] == vehicle
        and float(row["deviation_factor"]) == taken.json()["vehicles"][vehicle]["deviation_factor"]
    )
    summary = client.get("/api/v1/audit/deviation-factors", headers=bearer(keys["auditor"])).json()
    assert summary["manufacturers"][0]["manufacturer"] == "Manufacturer A"
    assert summary["manufacturers"][0]["verification_factor_1"] == 1
    xlsx = client.get("/api/v1/audit/deviation-factors.xlsx", headers=bearer(keys["auditor"]))
    sheet = openpyxl.load_workbook(io.BytesIO(xlsx.content)).worksheets[0]
    assert family in [cell.value for cell in sheet["B"]]
    # and co2ta audit deviation-factors exports the same rows, under today's 10 % policy too: a draw keeps
    # the vehicle its own sampling rate named
    environment = {"CO2TA_DATABASE_URL": world.settings.database_url, "CO2TA_DATA_DIR": str(world.settings.data_dir)}
    exported_by_cli = CliRunner().invoke(main, ["audit", "deviation-factors"], env=environment, catch_exceptions=False)
    assert exported_by_cli.exit_code == 0, exported_by_cli.output
    assert exported_by_cli.stdout == exported.text
    assert "1 with verification factor 1" in exported_by_cli.stderr



def test_another_manufacturer_reading_the_time_line_gets_404(world):
    case = submit_until(
        world, world.keys["manufacturer"], lambda serial: case_for("AAA", serial=serial), lambda case: True
    )
    family = case["family_id"]
    assert (
        world.client.get(f"/api/v1/cases/{family}", headers=bearer(world.keys["manufacturer_b"])).status_code
        == 404
    )
    step = world.client.post(f"/api/v1/cases/{family}/steps", json={"step": "accept_correlation"},
                             headers=bearer(world.keys["manufacturer_b"]))  # fmt: skip
    assert step.status_code == 404
    assert (
        world.client.get(f"/api/v1/cases/{family}", headers=bearer(world.keys["auditor"])).status_code == 200
    )
    assert (
        world.client.get(
            "/api/v1/cases/IP-10-AAA-2017-none", headers=bearer(world.keys["manufacturer"])
        ).status_code
        == 404
    )


def test_two_authorities_recording_the_same_vehicle_at_once_one_wins_the_other_gets_409(
    world, session_factory
):
    from access_helpers import organisation_key

    second_authority = organisation_key(session_factory, "Authority A2", "authority", "authority")
    from sqlalchemy import select

    from app.db.models import Organisation, Oversight

    with session_factory.begin() as session:
        ids = dict(session.execute(select(Organisation.name, Organisation.id)).all())
        session.add(Oversight(authority_id=ids["Authority A2"], manufacturer_id=ids["Manufacturer A"]))
    keys, client = world.keys, world.client
    case = submit_until(
        world, keys["manufacturer"], not_confirmed_h, lambda case: case["state"] == "not_confirmed"
    )
    family = case["family_id"]
    client.post(
        f"/api/v1/cases/{family}/steps", json={"step": "request_test"}, headers=bearer(keys["manufacturer"])
    )

    start = threading.Barrier(2)
    answers = {}

    def record(name, key, co2):
        start.wait()
        answers[name] = client.post(
            f"/api/v1/cases/{family}/tests", **measurement("H", co2), headers=bearer(key)
        )

    threads = [threading.Thread(target=record, args=("first", keys["authority"], 158.4)),
               threading.Thread(target=record, args=("second", second_authority, 159.9))]  # fmt: skip
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    statuses = sorted(answer.status_code for answer in answers.values())
    assert statuses == [201, 409], {name: answer.text for name, answer in answers.items()}
    winner = next(answer for answer in answers.values() if answer.status_code == 201).json()
    view = client.get(f"/api/v1/cases/{family}", headers=bearer(keys["auditor"])).json()
    assert view["tests"] == winner["tests"] and len(view["tests"]) == 1
    assert [record["step"] for record in view["records"]] == ["correlated", "request_test", "record_test"]
    assert view["chain"]["verified"]
