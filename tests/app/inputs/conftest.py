"""Shared inputs for the input-layer tests: the shipped demo, the dev cases, and their JSON forms."""

from __future__ import annotations

import copy
import io
import json
import warnings
from functools import lru_cache
from pathlib import Path

import openpyxl
import pytest

from app.inputs import demo_path, load_input_path

# shared/ lies beside the repository (in a session and in CI alike).
SHARED_DIR = Path(__file__).resolve().parents[4] / "shared"
DEV_CASES = sorted((SHARED_DIR / "data" / "dev-cases").glob("case-*/case.xlsx"))


@pytest.fixture(scope="session")
def demo_case_json() -> dict:
    """The demo in the JSON form (declaration mode)."""
    return json.loads(load_input_path(demo_path()).canonical_json())


@pytest.fixture(scope="session")
def dev_case_json() -> dict:
    """Dev case 001 (automatic diesel with start-stop) in the JSON form."""
    return json.loads(load_input_path(DEV_CASES[0]).canonical_json())


@pytest.fixture(scope="session")
def slim_demo_xlsx() -> bytes:
    return slim_demo_bytes()


@lru_cache(maxsize=1)
def slim_demo_bytes() -> bytes:
    """The demo workbook without its empty sheets and styled empty rows, so that the tests can
    load, mutate and save it with openpyxl in about a second."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        workbook = openpyxl.load_workbook(demo_path())
    for name in ("About", "WLTP-M", "prediction.WLTP"):
        del workbook[name]
    for name in ("WLTP-H", "WLTP-L", "NEDC-H", "NEDC-L"):
        sheet = workbook[name]
        sheet.delete_rows(1806, sheet.max_row)
        if sheet.max_column > 16:
            sheet.delete_cols(17, sheet.max_column)
    workbook["active_cylinder_ratios"].delete_cols(5, workbook["active_cylinder_ratios"].max_column)
    buffer = io.BytesIO()
    workbook.save(buffer)
    return buffer.getvalue()


def mutated_xlsx(source: bytes, mutate) -> bytes:
    """``source`` opened with openpyxl, changed by ``mutate(workbook)``, saved again."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        workbook = openpyxl.load_workbook(io.BytesIO(source))
    mutate(workbook)
    buffer = io.BytesIO()
    workbook.save(buffer)
    return buffer.getvalue()


def mutated_json(document: dict, mutate) -> bytes:
    """A deep copy of ``document`` changed by ``mutate(copy)``, as JSON bytes (NaN allowed)."""
    changed = copy.deepcopy(document)
    mutate(changed)
    return json.dumps(changed).encode()


def inputs_mt_row(workbook, template_id: str) -> int:
    """The row of ``template_id`` (stripped) in column B of ``Inputs.mt``."""
    sheet = workbook["Inputs.mt"]
    for row in range(1, sheet.max_row + 1):
        value = sheet.cell(row, 2).value
        if isinstance(value, str) and value.strip() == template_id:
            return row
    raise KeyError(template_id)
