"""Benchmarks of the input layer: ``read_xlsx_ms`` of ``co2ta bench``, and the workbook readers side by side.

    python -m app.benchmarks.inputs [FILE.xlsx …] [--repeats 7] [--json]

For each workbook (the shipped demo by default) it prints the median wall time [ms] of

* ``read_workbook``: the product's reader (``app.inputs.xlsx``: the zip and the sheets' XML read
  directly) into the case's JSON form, without the model's validation;
* ``openpyxl``: opening the workbook read-only and taking the cell values of every sheet the reader
  reads (all but the ``About`` text), row by row;
* ``calamine``: the same values through python-calamine (Rust), a candidate for a faster reader;

and how many of those cells the two libraries read differently (empty as ``None`` either way; a number as
a float), which a reader built on calamine would have to reconcile to keep its values and errors.
"""

from __future__ import annotations

import argparse
import datetime
import io
import json
import warnings
from collections.abc import Callable
from pathlib import Path

from app.benchmarks.model import median_seconds
from app.inputs import demo_path, load_input

UNREAD_SHEETS = {"About"}
"""Sheets of the CO2MPAS template whose cells no reader needs (the template's notes)."""


def median_ms(action: Callable[[], object], repeats: int, warm_up: bool = True) -> float:
    """Median wall time [ms] of ``repeats`` calls of ``action`` (``model.median_seconds``)."""
    return 1000.0 * median_seconds(action, repeats, warm_up)


def read_demo_ms(repeats: int = 5) -> float:
    """Median wall time [ms] to read and validate the shipped demo workbook (bytes in memory)."""
    data = demo_path().read_bytes()
    return median_ms(lambda: load_input(data, filename="co2mpas_conventional.xlsx"), repeats, warm_up=False)


def _plain(value: object) -> object:
    """A cell value as both libraries can be compared on: empty as ``None``, a number as a float."""
    if value == "" or value is None:
        return None
    if isinstance(value, bool):
        return value
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, datetime.datetime | datetime.date | datetime.time | datetime.timedelta):
        return value.isoformat() if hasattr(value, "isoformat") else str(value)
    return value


def openpyxl_values(data: bytes) -> dict[str, list[list[object]]]:
    from openpyxl import load_workbook

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # Excel extensions openpyxl skips as it reads a sheet
        workbook = load_workbook(io.BytesIO(data), read_only=True, data_only=True)
        try:
            return {
                name: [list(row) for row in workbook[name].iter_rows(values_only=True)]
                for name in workbook.sheetnames
                if name not in UNREAD_SHEETS
            }
        finally:
            workbook.close()


def calamine_values(data: bytes) -> dict[str, list[list[object]]]:
    from python_calamine import CalamineWorkbook

    workbook = CalamineWorkbook.from_filelike(io.BytesIO(data))
    return {
        name: workbook.get_sheet_by_name(name).to_python()
        for name in workbook.sheet_names
        if name not in UNREAD_SHEETS
    }


def differing_cells(first: dict[str, list[list[object]]], second: dict[str, list[list[object]]]) -> int:
    """Cells whose plain values differ between two readings (a sheet or cell one of them lacks counts)."""
    differing = 0
    for name in first.keys() | second.keys():
        rows_a, rows_b = first.get(name, []), second.get(name, [])
        for n in range(max(len(rows_a), len(rows_b))):
            row_a = rows_a[n] if n < len(rows_a) else []
            row_b = rows_b[n] if n < len(rows_b) else []
            for m in range(max(len(row_a), len(row_b))):
                a = _plain(row_a[m]) if m < len(row_a) else None
                b = _plain(row_b[m]) if m < len(row_b) else None
                differing += a != b
    return differing


def reader_figures(path: Path, repeats: int) -> dict[str, object]:
    from app.inputs.excel import read_workbook

    data = path.read_bytes()
    return {
        "file": str(path),
        "bytes": len(data),
        "read_workbook_ms": median_ms(lambda: read_workbook(data), repeats),
        "openpyxl_ms": median_ms(lambda: openpyxl_values(data), repeats),
        "calamine_ms": median_ms(lambda: calamine_values(data), repeats),
        "differing_cells": differing_cells(openpyxl_values(data), calamine_values(data)),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="*", type=Path, help="CO2MPAS input workbooks [the shipped demo]")
    parser.add_argument("--repeats", type=int, default=7, help="timed reads of each workbook by each reader")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    options = parser.parse_args(argv)
    rows = [reader_figures(path, options.repeats) for path in options.files or [demo_path()]]
    if options.json:
        print(json.dumps({"repeats": options.repeats, "workbooks": rows}, indent=1))
        return
    print(f"{'workbook':<44}{'read_workbook':>14}{'openpyxl':>10}{'calamine':>10}{'ratio':>7}  differing cells")
    for row in rows:
        print(f"{Path(row['file']).parent.name + '/' + Path(row['file']).name:<44}"
              f"{row['read_workbook_ms']:>11.0f} ms{row['openpyxl_ms']:>7.0f} ms{row['calamine_ms']:>7.0f} ms"
              f"{row['openpyxl_ms'] / row['calamine_ms']:>6.1f}x  {row['differing_cells']}")
    print(f"(median of {options.repeats} reads each; ratio: openpyxl / calamine)")


if __name__ == "__main__":
    main()
