"""The audit API on SQLite and PostgreSQL, over the shared dev cases run through the real pipeline (two
manufacturers): statistics equal numpy's on the same results, filters and pagination select the right
rows, CSV and xlsx exports hold the listed rows, and the access log records who read or exported what."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import openpyxl
import pytest
from access_helpers import bearer
from access_world import case_for, world_of
from helpers.shared_data import SHARED_DATA

from app.inputs import load_input_path

DEV_CASES = SHARED_DATA / "dev-cases"
MANUFACTURER_B_CASES = ("case-006", "case-007", "case-008")


@pytest.fixture(scope="module")
def dev_cases() -> dict[str, dict]:
    """Each dev case as a JSON case (read once per module)."""
    if not DEV_CASES.is_dir():
        pytest.fail(f"the dev cases are missing at {DEV_CASES}")
    return {
        folder.name: json.loads(load_input_path(folder / "case.xlsx", mode="ta").canonical_json())
        for folder in sorted(DEV_CASES.glob("case-*"))
    }


@pytest.fixture
def world(settings, session_factory, dev_cases):
    """The dev cases submitted by their manufacturer (A: WMI AAA, B: WMI BBB) and correlated."""
    with world_of(settings, session_factory, tenants=()) as world:
        world.cases = {}
        for serial, (name, case) in enumerate(dev_cases.items(), start=1):
            owner, wmi = ("manufacturer_b", "BBB") if name in MANUFACTURER_B_CASES else ("manufacturer", "AAA")
            accepted = world.submit(world.keys[owner], case_for(wmi, case, serial=f"{serial:04d}"))
            assert accepted.status_code == 202, accepted.text
            world.cases[accepted.json()["job_id"]] = case
        assert sorted(world.run_queued_jobs()) == sorted(world.cases)
        yield world


def as_auditor(world, path: str, **params):
    response = world.client.get(path, params=params, headers=bearer(world.keys["auditor"]))
    assert response.status_code == 200, response.text
    return response


def numpy_statistics(values: list[float]) -> dict:
    array = np.asarray(values, dtype=float)
    q1, median, q3 = np.percentile(array, [25, 50, 75])
    return {
        "count": array.size,
        "mean_pct": array.mean(),
        "std_pct": array.std(ddof=1) if array.size > 1 else None,  # a sample std needs two
        "min_pct": array.min(),
        "q1_pct": q1,
        "median_pct": median,
        "q3_pct": q3,
        "max_pct": array.max(),
        "within_4_pct_share": 100.0 * np.mean(np.abs(array) <= 4.0),
    }


def independent_rows(world) -> list[dict]:
    """Per result: its deviations as the result answer gives them, and the input's fuel and gearbox."""
    rows = []
    for job_id, case in world.cases.items():
        result = as_auditor(world, f"/api/v1/results/{job_id}").json()
        rows.append({"fuel_type": case["fuel"]["fuel_type"], "gearbox_type": case["drivetrain"]["gearbox_type"],
                     **result["deviation_pct"]})  # fmt: skip
    return rows


def check_statistics_equal_numpy_on_the_same_results(world):
    rows = independent_rows(world)
    assert {row["fuel_type"] for row in rows} == {"diesel", "gasoline"}
    assert {row["gearbox_type"] for row in rows} == {"manual", "automatic"}
    for filters in ({}, {"fuel_type": "diesel"}):
        answer = as_auditor(world, "/api/v1/audit/statistics", **filters).json()
        selected = [row for row in rows if all(row[name] == value for name, value in filters.items())]
        assert answer["results"] == len(selected)
        for cycle in ("nedc_h", "nedc_l"):
            groups = {"all": {"": [row[cycle] for row in selected]}}
            for attribute in ("fuel_type", "gearbox_type"):
                groups[f"by_{attribute}"] = {}
                for row in selected:
                    groups[f"by_{attribute}"].setdefault(row[attribute], []).append(row[cycle])
            assert answer["cycles"][cycle]["all"] == pytest.approx(numpy_statistics(groups["all"][""]))
            for grouping in ("by_fuel_type", "by_gearbox_type"):
                assert set(answer["cycles"][cycle][grouping]) == set(groups[grouping])
                for label, values in groups[grouping].items():
                    computed = answer["cycles"][cycle][grouping][label]
                    assert computed == pytest.approx(numpy_statistics(values)), (cycle, grouping, label)


def check_filters_and_pagination_select_the_right_results(world):
    everything = as_auditor(world, "/api/v1/audit/results", limit=1000).json()
    items = everything["items"]
    assert everything["total"] == len(items) == len(world.cases)

    def total(**filters) -> int:
        return as_auditor(world, "/api/v1/audit/results", **filters).json()["total"]

    assert total(manufacturer="Manufacturer B") == len(MANUFACTURER_B_CASES) == total(manufacturer="BBB")
    assert total(authority="Authority A") == len(world.cases) - len(MANUFACTURER_B_CASES)
    assert total(fuel_type="gasoline") == sum(item["fuel_type"] == "gasoline" for item in items)
    assert total(gearbox_type="automatic") == sum(item["gearbox_type"] == "automatic" for item in items)
    assert total(deviation_min_pct=-2, deviation_max_pct=2, deviation_cycle="nedc_h") == sum(
        -2 <= item["nedc_h"]["deviation_pct"] <= 2 for item in items
    )
    assert total(deviation_min_pct=-2, deviation_max_pct=2) == sum(
        any(-2 <= item[cycle]["deviation_pct"] <= 2 for cycle in ("nedc_h", "nedc_l")) for item in items
    )
    for verdict in {item["verdict"] for item in items}:
        assert total(verdict=verdict) == sum(item["verdict"] == verdict for item in items)
    assert total(sampled="true") + total(sampled="false") == len(items)
    assert total(model_version=items[0]["model_version"]) == len(items) and total(model_version="other") == 0
    first = min(item["created_at"] for item in items)
    assert total(created_from=first) == len(items) and total(created_to=first) == 0
    assert total(created_from="2000-01-01T00:00:00", created_to="2000-01-02") == 0  # no zone: UTC
    assert total(mode="ta") == len(items) and total(mode="engineering") == 0

    pages = [as_auditor(world, "/api/v1/audit/results", limit=3, offset=offset).json()
             for offset in range(0, len(items) + 3, 3)]
    paged_ids = [item["result_id"] for page in pages for item in page["items"]]
    assert paged_ids == [item["result_id"] for item in items]  # same order, no duplicates, nothing lost

    refused = world.client.get(
        "/api/v1/audit/results", params={"gearbox_type": "sequential", "created_from": "yesterday"},
        headers=bearer(world.keys["auditor"]),
    )  # fmt: skip
    assert refused.status_code == 422
    assert {error["loc"] for error in refused.json()["errors"]} == {"query.gearbox_type", "query.created_from"}


def check_exports_hold_the_listed_rows_and_the_access_log_names_the_reader(world):
    listed = as_auditor(world, "/api/v1/audit/results", fuel_type="diesel").json()["items"]
    exported_csv = as_auditor(world, "/api/v1/audit/results.csv", fuel_type="diesel")
    assert exported_csv.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(exported_csv.text)))
    assert [row["result_id"] for row in rows] == [item["result_id"] for item in listed]
    assert [float(row["nedc_l_deviation_pct"]) for row in rows] == [
        item["nedc_l"]["deviation_pct"] for item in listed
    ]
    workbook = openpyxl.load_workbook(io.BytesIO(as_auditor(world, "/api/v1/audit/results.xlsx", fuel_type="diesel").content))
    sheet_rows = list(workbook["results"].iter_rows(values_only=True))
    header = sheet_rows[0]
    assert [row[header.index("result_id")] for row in sheet_rows[1:]] == [item["result_id"] for item in listed]
    assert [row[header.index("nedc_h_deviation_pct")] for row in sheet_rows[1:]] == pytest.approx(
        [item["nedc_h"]["deviation_pct"] for item in listed]
    )

    log = as_auditor(world, "/api/v1/audit/access-log", limit=1000).json()["items"]
    auditor_key_id = world.keys["auditor"].split("_")[1]
    by_kind = {(entry["action"], entry["object_kind"]): entry for entry in reversed(log)}  # newest wins
    for action, kind in (("read", "audit_results"), ("export", "audit_results_csv"),
                         ("export", "audit_results_xlsx")):  # fmt: skip
        entry = by_kind[(action, kind)]
        assert entry["key_id"] == auditor_key_id and entry["organisation"] == "Commission"
        assert entry["role"] == "auditor" and entry["detail"]["fuel_type"] == "diesel"
    assert by_kind[("export", "audit_results_csv")]["detail"]["rows"] == len(listed)
    assert world.keys["auditor"] not in json.dumps(log)


def test_the_audit_api(world):
    """One world per database for the three checks (each correlates eight cases through the pipeline)."""
    check_statistics_equal_numpy_on_the_same_results(world)
    check_filters_and_pagination_select_the_right_results(world)
    check_exports_hold_the_listed_rows_and_the_access_log_names_the_reader(world)
