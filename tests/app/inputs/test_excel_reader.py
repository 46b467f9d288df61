"""The workbook reader's pieces: ids, references, the fast series scan against openpyxl's own rows."""

from __future__ import annotations

import io
import warnings

import openpyxl
import pytest

from app.inputs import demo_path
from app.inputs.excel import data_rows, parse_template_id
from tests.app.inputs.conftest import DEV_CASES


@pytest.mark.parametrize("raw,name,scope,target,cycle", [
    ("has_selective_catalytic_reduction ", "has_selective_catalytic_reduction", None, False, None),
    ("target declared_co2_emission_value", "declared_co2_emission_value", None, True, None),
    ("vehicle_mass WLTP-H", "vehicle_mass", None, False, "WLTP-H"),
    ("calibration.initial_temperature WLTP-L", "initial_temperature", None, False, "WLTP-L"),
    ("flag.vehicle_family_id", "vehicle_family_id", "flag", False, None),
    ("target.calibration.gears", "gears", None, True, None),
    ("plan.id", "id", "plan", False, None),
])
def test_template_ids_are_parsed(raw, name, scope, target, cycle):
    parsed = parse_template_id(raw)
    assert (parsed.name, parsed.scope, parsed.target, parsed.cycle) == (name, scope, target, cycle)


@pytest.mark.parametrize("path", [demo_path(), DEV_CASES[1]], ids=["demo", "case-002"])
def test_fast_series_scan_gives_openpyxls_values(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        workbook = openpyxl.load_workbook(path, read_only=True, data_only=True)
        for name in ("WLTP-H", "WLTP-L", "NEDC-H", "NEDC-L"):
            sheet = workbook[name]
            fast = data_rows(sheet, 3, 16)
            reference = [tuple(row) + (None,) * (16 - len(row))
                         for row in sheet.iter_rows(min_row=3, max_col=16, values_only=True)]
            last = max(index for index, row in enumerate(reference) if any(v is not None for v in row))
            assert fast == reference[: last + 1], name
        workbook.close()


def test_fast_series_scan_reads_strings_booleans_and_errors():
    workbook = openpyxl.Workbook()
    sheet = workbook.active
    sheet.append(["header"])
    sheet.append(["ids"])
    sheet.append([1, "text & more", True, "#N/A", None, 2.5])
    buffer = io.BytesIO()
    workbook.save(buffer)
    reopened = openpyxl.load_workbook(io.BytesIO(buffer.getvalue()), read_only=True, data_only=True)
    assert data_rows(reopened.active, 3, 6) == [(1.0, "text & more", True, "#N/A", None, 2.5)]
