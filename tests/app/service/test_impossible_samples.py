"""One impossible sample in a real workbook (a copy of the TA demo changed with openpyxl) is refused by
`co2ta check` (exit 2) and by the API (HTTP 422, nothing queued), naming the cycle, the column, the time
of the sample, its value and the rule."""

from __future__ import annotations

import json

import pytest
from access_helpers import bearer, organisation_key
from click.testing import CliRunner
from fastapi.testclient import TestClient

from app.cli import main
from app.main import create_app
from app.media import XLSX_MEDIA_TYPE
from tests.app.inputs.conftest import mutated_xlsx, slim_demo_bytes

FAMILY_ID = "IP-10-AAA-2017-0000"
FIRST_DATA_ROW = 3  # row 3 of a series sheet is 0 s


def _set_sample(sheet: str, column: str, time_s: int, value=None, add_kmh: float | None = None):
    def mutate(workbook):
        workbook["Inputs.mt"].append([None, "flag.vehicle_family_id", FAMILY_ID])
        cell = workbook[sheet][f"{column}{FIRST_DATA_ROW + time_s}"]
        cell.value = value if add_kmh is None else workbook[sheet][f"{column}{FIRST_DATA_ROW + time_s - 1}"].value + add_kmh
    return mutate


# kind: (mutation, cycle, template column, time [s], rule, the value in the message)
IMPOSSIBLE_SAMPLES = {
    "engine speed of 90 000 rpm": (_set_sample("WLTP-H", "F", 500, 90_000), "WLTP-H", "engine_speeds_out", 500,
                                   "engine_speed_limit", "90000 rpm"),
    "negative engine speed": (_set_sample("WLTP-L", "F", 700, -50), "WLTP-L", "engine_speeds_out", 700,
                              "non_negative", "-50"),
    "velocity jump of 60 km/h in a second": (_set_sample("WLTP-H", "B", 1000, add_kmh=60), "WLTP-H", "velocities",
                                             1000, "velocity_step", "+60.0 km/h"),
    "OBD velocity jump": (_set_sample("WLTP-L", "C", 400, add_kmh=-40), "WLTP-L", "obd_velocities", 400,
                          "velocity_step", "-40.0 km/h"),
    "coolant at -273 °C": (_set_sample("WLTP-H", "G", 300, -273), "WLTP-H", "engine_coolant_temperatures", 300,
                           "coolant_range", "-273 °C"),
    "alternator current of 400 A": (_set_sample("WLTP-L", "L", 1200, -400), "WLTP-L", "alternator_currents", 1200,
                                    "alternator_current_limit", "-400 A"),
    "battery current of 1500 A": (_set_sample("WLTP-H", "M", 1500, -1500), "WLTP-H", "service_battery_currents",
                                  1500, "battery_current_limit", "-1500 A"),
}


@pytest.fixture(scope="module")
def impossible_workbooks() -> dict[str, bytes]:
    return {kind: mutated_xlsx(slim_demo_bytes(), spec[0]) for kind, spec in IMPOSSIBLE_SAMPLES.items()}


@pytest.fixture
def client(settings, session_factory):
    key = organisation_key(session_factory, "Demo Motors", "manufacturer", "manufacturer", wmis=["AAA"])
    with TestClient(create_app(settings), headers=bearer(key)) as client:
        yield client


def _the_error(errors: list[dict], kind: str) -> dict:
    _mutate, cycle, column, time_s, rule, shown = IMPOSSIBLE_SAMPLES[kind]
    matching = [error for error in errors if error["rule"] == rule]
    assert len(matching) == 1, errors
    error = matching[0]
    assert error["loc"].startswith(f"{cycle}!") and f" {column} (" in error["loc"], error
    assert f" at {time_s} s" in error["message"] and cycle not in error["message"], error
    assert shown in error["message"], error
    return error


@pytest.mark.parametrize("kind", sorted(IMPOSSIBLE_SAMPLES))
def test_an_impossible_sample_is_exit_2_and_http_422_naming_cycle_column_and_time(
    kind, impossible_workbooks, client, tmp_path
):
    workbook = tmp_path / "impossible.xlsx"
    workbook.write_bytes(impossible_workbooks[kind])
    checked = CliRunner().invoke(main, ["check", str(workbook), "--mode", "ta", "--json"])
    assert checked.exit_code == 2, checked.output
    error = _the_error(json.loads(checked.output)["errors"], kind)
    row = IMPOSSIBLE_SAMPLES[kind][3] + 3
    assert f"{row} " in error["loc"]  # the cell of that second

    jobs_before = client.get("/readyz").json()["jobs"]
    refused = client.post(
        "/api/v1/submissions",
        data={"mode": "ta"},
        files={"file": ("impossible.xlsx", impossible_workbooks[kind], XLSX_MEDIA_TYPE)},
    )
    assert refused.status_code == 422, refused.text
    assert _the_error(refused.json()["errors"], kind) == error
    assert client.get("/readyz").json()["jobs"] == jobs_before


def test_the_unchanged_workbook_passes_the_same_way(client, tmp_path):
    workbook = tmp_path / "demo.xlsx"
    workbook.write_bytes(mutated_xlsx(slim_demo_bytes(), _set_sample("WLTP-H", "F", 500, 808.5321618633836)))
    checked = CliRunner().invoke(main, ["check", str(workbook), "--mode", "ta"])
    assert checked.exit_code == 0, checked.output
