"""The workbook reader's pieces: template ids, and the cells of ``app.inputs.xlsx`` against openpyxl's
(read-only, values only), the reading the reader replaced."""

from __future__ import annotations

import io
import warnings
from datetime import date, datetime, time, timedelta

import numpy as np
import openpyxl
import pytest

from app.inputs import demo_path
from app.inputs.excel import parse_template_id
from app.inputs.xlsx import Workbook, column_letters, column_number
from tests.app.inputs.conftest import DEV_CASES, SHARED_DIR

PHYSICS_CASE = SHARED_DIR / "data" / "co2mpas-physics-cases" / "jrc-demo-0" / "case.xlsx"
SERIES_SHEETS = ("WLTP-H", "WLTP-L", "NEDC-H", "NEDC-L")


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


def test_column_letters_and_numbers():
    assert [column_letters(number) for number in (1, 26, 27, 52, 703, 16384)] == ["A", "Z", "AA", "AZ", "AAA", "XFD"]
    assert [column_number(letters) for letters in ("A", "Z", "AA", "AZ", "AAA", "XFD")] == [1, 26, 27, 52, 703, 16384]


def _openpyxl_rows(data: bytes) -> dict[str, list[tuple]]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        workbook = openpyxl.load_workbook(io.BytesIO(data), read_only=True, data_only=True)
        rows = {name: [tuple(row) for row in workbook[name].iter_rows(values_only=True)] for name in workbook.sheetnames}
        workbook.close()
    return rows


def _trimmed(rows: list[tuple]) -> list[tuple]:
    """Rows without their trailing empty cells, and without the empty rows at the end (openpyxl pads both
    to the sheet's dimension)."""
    trimmed = [tuple(row[: max((index + 1 for index, value in enumerate(row) if value is not None), default=0)])
               for row in rows]
    while trimmed and not trimmed[-1]:
        trimmed.pop()
    return trimmed


def _all_kinds_of_cells() -> bytes:
    workbook = openpyxl.Workbook()
    sheet = workbook.active
    sheet.title = "Inputs.mt"
    sheet.append(["text & <more>", True, False, "#N/A", None, 2.5, 7, -3, 1e-20, "  spaced  ", "é ü ∑"])
    sheet.append([datetime(2024, 1, 2, 3, 4, 5), date(1999, 12, 31), time(12, 30, 15), timedelta(hours=30, seconds=1),
                  datetime(1900, 2, 28), datetime(1900, 3, 1)])
    sheet.append(["=1+1", "line\nbreak", None, None, 12345678901234567890])
    buffer = io.BytesIO()
    workbook.save(buffer)
    return buffer.getvalue()


@pytest.mark.parametrize("data", [demo_path().read_bytes, DEV_CASES[1].read_bytes, PHYSICS_CASE.read_bytes,
                                  _all_kinds_of_cells], ids=["demo", "case-002", "jrc-demo-0", "all kinds of cells"])
def test_every_sheet_reads_as_openpyxl_reads_it(data):
    data = data()
    expected = _openpyxl_rows(data)
    workbook = Workbook(data)
    assert workbook.sheetnames == list(expected)
    for name in workbook.sheetnames:
        assert _trimmed(workbook.rows(name)) == _trimmed(expected[name]), name
        assert _trimmed(workbook.rows(name, min_row=2, max_row=4, min_col=2, max_col=3)) == _trimmed(
            [row[1:3] for row in expected[name][1:4]]), name


@pytest.mark.parametrize("path", [demo_path(), DEV_CASES[1], PHYSICS_CASE], ids=["demo", "case-002", "jrc-demo-0"])
def test_the_series_scan_gives_openpyxls_numbers(path):
    data = path.read_bytes()
    expected = _openpyxl_rows(data)
    workbook = Workbook(data)
    for name in SERIES_SHEETS:
        rows = expected[name][2:]
        length = next(index for index, row in enumerate(rows) if row[0] is None)
        columns = workbook.series(name, 3, 16)
        assert columns.length == length, name
        for index in range(16):
            values = [row[index] if index < len(row) else None for row in rows[:length]]
            read = columns.values(index)
            if all(isinstance(value, int | float) for value in values):
                assert isinstance(read, np.ndarray) and read.tolist() == [float(value) for value in values]
            else:
                assert read == tuple(values), (name, index)
            assert columns.has_values(index) == any(value is not None for value in values)
