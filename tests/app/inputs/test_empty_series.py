"""A WLTP test whose series are all empty (a JSON form with empty lists, or a workbook whose first data
row starts with a blank time) is refused for its length, as any too-short series is."""

from __future__ import annotations

import json

import pytest

from app.inputs import InputErrors, load_input
from app.inputs.jsonform import example_case
from tests.app.inputs.conftest import mutated_xlsx
from tests.app.inputs.test_broken_inputs import set_cell


def _errors(data: bytes) -> list[tuple[str, str]]:
    with pytest.raises(InputErrors) as raised:
        load_input(data)
    return [(error.loc.split(" (")[-1].rstrip(")"), error.rule) for error in raised.value.errors]


def test_empty_json_series_are_refused_for_their_length():
    case = example_case()
    case["wltp_h"]["series"] = {name: [] for name in case["wltp_h"]["series"]}
    assert _errors(json.dumps(case).encode()) == [("wltp_h.series.times_s", "cycle_length")]


def test_a_blank_first_time_leaves_the_series_empty_and_refused_for_their_length(slim_demo_xlsx):
    assert ("wltp_h.series.times_s", "cycle_length") in _errors(
        mutated_xlsx(slim_demo_xlsx, set_cell("WLTP-H", "A3", "  ")))
