"""Reading simcore's own package data tables (``simcore/data/*.csv``).

Each table is parsed once (``functools.cache``) into numpy columns that are marked read-only, so
no caller can corrupt the cached copy that every later caller receives.
"""

from __future__ import annotations

import csv
from functools import cache
from importlib import resources

import numpy as np


def data_file_bytes(file_name: str) -> bytes:
    """The raw bytes of one package data file (used to verify its checksum)."""
    return resources.files("simcore").joinpath("data", file_name).read_bytes()


@cache
def read_table(file_name: str) -> dict[str, np.ndarray]:
    """Columns of a CSV file in ``simcore/data``, keyed by header name.

    A column whose every cell parses as a number becomes a float array (blank cells → NaN);
    any other column stays an array of ``str``. All arrays are read-only.
    """
    text = data_file_bytes(file_name).decode("utf-8")
    rows = list(csv.reader(text.splitlines()))
    header, body = rows[0], rows[1:]
    columns: dict[str, np.ndarray] = {}
    for index, name in enumerate(header):
        cells = [row[index] for row in body]
        try:
            column = np.array([float(cell) if cell.strip() else np.nan for cell in cells])
        except ValueError:
            column = np.array(cells, dtype=str)
        column.setflags(write=False)
        columns[name] = column
    return columns
