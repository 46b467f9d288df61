"""The workbook reader against the one it replaced (openpyxl, its series sheets scanned with regular
expressions, as it read the older input versions of issue #28): on every real workbook and on mutated
copies, the same case document, errors, warnings, cell locations and refused series, and the same
outcome of ``load_input``.

The old reader's outcomes are stored in ``reader_expectations.json``, written by this module run as a
script (``python -m tests.app.inputs.test_reader_equivalence``) with the old reader's ``app`` first on
the path. When a message of the validation rules changes since (not the reader), a stored hash of
``load_input``'s warnings is updated only where putting the old wording back reproduces the stored
hash. Where the old message carried the words of its XML parser (lxml, for a package part that is not
XML), the location, value and rule are compared, not the words. The copies are made from the demo,
dev cases, a physics case (input version 2.2.6) and the slim demo: cells that hold strings, booleans,
errors, formulas, dates, rich text, entities or nothing, and every broken workbook of
``test_broken_inputs``. Copies whose cells are the original's, written another way (without their
references, attributes reordered or single-quoted, values with attributes, namespace prefixes), must
read as the original.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import sys
import zipfile
from collections.abc import Callable
from datetime import datetime, time, timedelta
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from app.inputs import InputErrors, demo_path, load_input
from app.inputs.excel import read_workbook
from tests.app.inputs.conftest import DEV_CASES, SHARED_DIR, mutated_xlsx, slim_demo_bytes
from tests.app.inputs.test_broken_inputs import XLSX_CORPUS, add_inputs, set_cell, set_input

EXPECTATIONS = Path(__file__).with_name("reader_expectations.json")
MAIN_NS = "http://schemas.openxmlformats.org/spreadsheetml/2006/main"
PHYSICS_CASES = sorted((SHARED_DIR / "data" / "co2mpas-physics-cases").glob("*/case.xlsx"))
DEMO_DIR = SHARED_DIR / "data" / "co2mpas-demo"


# -- the copies ------------------------------------------------------------------------------------------


def _sheet_part(data: bytes, sheet: str) -> str:
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        relationship = re.search(rb'<sheet [^>]*name="' + re.escape(sheet.encode()) + rb'"[^>]*r:id="(\w+)"',
                                 archive.read("xl/workbook.xml"))[1]
        rels = archive.read("xl/_rels/workbook.xml.rels")
    entry = next(tag for tag in re.findall(rb"<Relationship [^>]*>", rels) if b'Id="' + relationship + b'"' in tag)
    target = re.search(rb'Target="([^"]+)"', entry)[1].decode()
    return target.lstrip("/") if target.startswith("/") else f"xl/{target}"


def _with_part(data: bytes, part: str, change: Callable[[bytes], bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(data)) as source, zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as copy:
        for name in source.namelist():
            content = source.read(name)
            copy.writestr(name, change(content) if name == part else content)
    return buffer.getvalue()


def edit_sheet(sheet: str, change: Callable[[bytes], bytes]) -> Callable[[bytes], bytes]:
    return lambda data: _with_part(data, _sheet_part(data, sheet), change)


def edit_part(part: str, change: Callable[[bytes], bytes]) -> Callable[[bytes], bytes]:
    return lambda data: _with_part(data, part, change)


def cell_xml(reference: str, attributes_and_content: str) -> Callable[[bytes], bytes]:
    """Replaces cell ``reference`` (written or not) by ``<c r="reference" …>``."""
    def change(xml: bytes) -> bytes:
        new = f'<c r="{reference}" {attributes_and_content}'.encode()
        cell = re.compile(rb'<c r="' + reference.encode() + rb'"[^>]*?(?:/>|>.*?</c>)', re.S)
        if cell.search(xml):
            return cell.sub(lambda _: new, xml, count=1)
        row = re.sub(r"[A-Z]", "", reference).encode()
        return re.sub(rb'(<row r="' + row + rb'"[^>]*>)', lambda match: match[1] + new, xml, count=1)
    return change


def without_cell_references(xml: bytes) -> bytes:
    return re.sub(rb'(<c) r="[A-Z]+\d+"', rb"\1", xml)


def without_row_references(xml: bytes) -> bytes:
    return re.sub(rb'(<row) r="\d+"', rb"\1", xml)


def style_before_reference(xml: bytes) -> bytes:
    return re.sub(rb'<c (r="[A-Z]+\d+") (s="\d+")', rb"<c \2 \1", xml)


def value_with_attribute(xml: bytes) -> bytes:
    return xml.replace(b"<v>", b'<v xml:space="preserve">')


def single_quoted_references(xml: bytes) -> bytes:
    return re.sub(rb'<c r="([A-Z]+\d+)"', rb"<c r='\1'", xml)


def single_quoted_types(xml: bytes) -> bytes:
    return re.sub(rb' t="(\w+)"', rb" t='\1'", xml)


def with_namespace_prefix(xml: bytes) -> bytes:
    """The sheet's own elements with the prefix ``x:`` instead of the default namespace."""
    xml = xml.replace(b'xmlns="' + MAIN_NS.encode() + b'"', b'xmlns:x="' + MAIN_NS.encode() + b'"', 1)
    return re.sub(rb"<(/?)(?![?!])(?!\w+:)(\w+)", rb"<\1x:\2", xml)


def as_1904(xml: bytes) -> bytes:
    return re.sub(rb"<workbookPr\b", b'<workbookPr date1904="1"', xml, count=1)


def copy_sheet(source: str, target: str) -> Callable[[bytes], bytes]:
    def change(data: bytes) -> bytes:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            copied = archive.read(_sheet_part(data, source))
        return _with_part(data, _sheet_part(data, target), lambda _: copied)
    return change


def rich_text_id(name: bytes) -> Callable[[bytes], bytes]:
    """The shared string ``name`` as two rich-text runs and a phonetic run."""
    half = len(name) // 2
    rich = (b"<si><r><rPr><b/></rPr><t>" + name[:half] + b"</t></r><r><t>" + name[half:]
            + b"</t></r><rPh sb=\"0\" eb=\"1\"><t>x</t></rPh></si>")
    return lambda xml: re.sub(rb"<si><t[^>]*>" + re.escape(name) + rb"</t></si>", lambda _: rich, xml, count=1)


def numbers_with_styles_of_dates(workbook):
    sheet = workbook["Inputs.mt"]
    row = sheet.max_row + 1
    for offset, value in enumerate([datetime(2024, 1, 2, 3, 4, 5), time(12, 30), timedelta(hours=30),
                                    datetime(1900, 2, 1)]):
        sheet[f"B{row + offset}"], sheet[f"C{row + offset}"] = f"other_input_{offset}", value


def _workbooks() -> dict[str, Callable[[], bytes]]:
    demo, dev, physics = demo_path(), DEV_CASES[1], PHYSICS_CASES[0]
    # the dev cases the old reader read (case-009 to case-024 came after it)
    files = [demo, demo_path(ta=True), *sorted(DEMO_DIR.glob("*.xlsx")), *DEV_CASES[:8], *PHYSICS_CASES]
    workbooks: dict[str, Callable[[], bytes]] = {
        f"{path.parent.name}/{path.name}": path.read_bytes for path in files
    }
    raw_copies = {
        "shared string in a series": (demo, edit_sheet("WLTP-H", cell_xml("F50", 's="189" t="s"><v>3</v></c>'))),
        "boolean in a series": (dev, edit_sheet("WLTP-H", cell_xml("B60", 't="b"><v>1</v></c>'))),
        "error value in a series": (demo, edit_sheet("WLTP-L", cell_xml("C70", 't="e"><v>#DIV/0!</v></c>'))),
        "formula string in a series": (
            physics, edit_sheet("NEDC-H", cell_xml("B90", 't="str"><f>"a"&amp;"b"</f><v>ab</v></c>'))),
        "inline number text in times": (dev, edit_sheet("WLTP-H", cell_xml("A40", 't="inlineStr"><is><t>12</t></is></c>'))),
        "blank inline string in times ends the data": (
            demo, edit_sheet("WLTP-H", cell_xml("A500", 't="inlineStr"><is><t xml:space="preserve">  </t></is></c>'))),
        "missing cell in a series": (dev, edit_sheet("WLTP-H", cell_xml("F90", "/>"))),
        "missing time ends the data": (physics, edit_sheet("WLTP-L", cell_xml("A1000", 's="79"/>'))),
        "number as typed n in a series": (demo, edit_sheet("NEDC-L", cell_xml("B30", 't="n"><v>1.5</v></c>'))),
        "text beyond the series columns": (
            dev, edit_sheet("WLTP-H", cell_xml("Z20", 't="inlineStr"><is><t>note</t></is></c>'))),
        "text below the series": (demo, edit_sheet("NEDC-H", cell_xml("A2000", 't="s"><v>3</v></c>'))),
        "formula with its result in times": (demo, edit_sheet("WLTP-H", cell_xml("A10", 's="37"><f>A9+1</f><v>7</v></c>'))),
        "formula without a result in a series": (demo, edit_sheet("WLTP-H", cell_xml("B10", 's="37"><f>B9</f></c>'))),
        "error value in Inputs.mt": (demo, edit_sheet("Inputs.mt", cell_xml("C12", 't="e"><v>#N/A</v></c>'))),
        "boolean in Inputs.mt": (dev, edit_sheet("Inputs.mt", cell_xml("C56", 't="b"><v>0</v></c>'))),
        "entities in an inline string": (
            dev, edit_sheet("Inputs.mt", cell_xml("C20", 't="inlineStr"><is><t>P215/60R17&#32;96&#x54;</t></is></c>'))),
        "rich text id": (demo, edit_part("xl/sharedStrings.xml", rich_text_id(b"fuel_type"))),
        "line break in a shared string": (
            physics, edit_part("xl/sharedStrings.xml", lambda xml: xml.replace(b"<t>Name</t>", b"<t>Na\r\nme</t>", 1))),
        "text in a helper sheet": (demo, edit_sheet("gear_box_ratios", cell_xml("B3", 't="inlineStr"><is><t>x</t></is></c>'))),
        "WLTP-M with the WLTP-L series": (demo, copy_sheet("WLTP-L", "WLTP-M")),
    }
    for name, (base, change) in raw_copies.items():
        workbooks[name] = lambda base=base, change=change: change(base.read_bytes())
    openpyxl_copies = {
        **{f"broken: {name}": mutate for name, (mutate, *_) in XLSX_CORPUS.items()},
        "dates, times and durations in Inputs.mt": numbers_with_styles_of_dates,
        "older template names": lambda workbook: (set_input("test_mass", "D", None)(workbook), add_inputs(
            ("vehicle_mass WLTP-H", "C", 1816), ("calibration.initial_temperature WLTP-L", "C", 22.5),
            ("ki_factor", "C", 1.0))(workbook)),
        "engineering inputs": add_inputs(("initial_state_of_charge", "D", 80), ("fuel_density", "C", 835),
                                         ("plan.id", "C", "x"), ("meta.note", "C", "y")),
        "removed WLTP-L": lambda workbook: workbook.remove(workbook["WLTP-L"]),
        "string with spaces as a time": set_cell("WLTP-H", "A30", " "),
        "number text in a series": set_cell("WLTP-H", "B31", "12"),
    }
    for name, mutate in openpyxl_copies.items():
        workbooks[name] = lambda mutate=mutate: mutated_xlsx(slim_demo_bytes(), mutate)
    workbooks["dates of the 1904 system in Inputs.mt"] = lambda: edit_part("xl/workbook.xml", as_1904)(
        mutated_xlsx(slim_demo_bytes(), numbers_with_styles_of_dates))
    return workbooks


WORKBOOKS = _workbooks()

def _string_in_a_series(data: bytes) -> bytes:
    return edit_sheet("WLTP-H", cell_xml("F50", 's="182" t="str"><v>n/a</v></c>'))(data)


WRITTEN_ANOTHER_WAY = {
    "cells without their reference (WLTP-H)": (demo_path().read_bytes, edit_sheet("WLTP-H", without_cell_references)),
    "rows and cells without references (WLTP-L)": (DEV_CASES[1].read_bytes, edit_sheet(
        "WLTP-L", lambda xml: without_row_references(without_cell_references(xml)))),
    "cells without their reference (Inputs.mt)": (demo_path().read_bytes, edit_sheet("Inputs.mt", without_cell_references)),
    "style before reference (NEDC-H)": (demo_path().read_bytes, edit_sheet("NEDC-H", style_before_reference)),
    "single-quoted references (NEDC-L)": (PHYSICS_CASES[0].read_bytes, edit_sheet("NEDC-L", single_quoted_references)),
    "single-quoted types (WLTP-H)": (DEV_CASES[2].read_bytes, edit_sheet("WLTP-H", single_quoted_types)),
    "single-quoted type of a string (WLTP-H)": (lambda: _string_in_a_series(DEV_CASES[3].read_bytes()),
                                                edit_sheet("WLTP-H", single_quoted_types)),
    "spaces around the type's = (WLTP-H)": (lambda: _string_in_a_series(DEV_CASES[3].read_bytes()),
                                            edit_sheet("WLTP-H", lambda xml: xml.replace(b' t="', b' t = "'))),
    "values with an attribute (WLTP-H)": (PHYSICS_CASES[0].read_bytes, edit_sheet("WLTP-H", value_with_attribute)),
    "namespace prefix (WLTP-H and Inputs.mt)": (DEV_CASES[0].read_bytes, lambda data: edit_sheet(
        "Inputs.mt", with_namespace_prefix)(edit_sheet("WLTP-H", with_namespace_prefix)(data))),
}
"""Copies whose cells are the original's, written as the format allows but as the template's writers do
not (the series then take the slower, general path). The old reader read the last two as empty series."""


# -- the outcome -----------------------------------------------------------------------------------------


def _plain(value: object) -> object:
    if isinstance(value, np.ndarray):
        return f"{value.dtype}[{len(value)}] {hashlib.sha256(value.tobytes()).hexdigest()[:16]}"
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(item) for item in value]
    if value is None or isinstance(value, bool | int | float | str):
        return [type(value).__name__, value] if isinstance(value, int | float) and not isinstance(value, bool) else value
    return repr(value)


def _digest(value: object) -> str:
    return hashlib.sha256(json.dumps(_plain(value), sort_keys=True).encode()).hexdigest()


def reader_outcome(data: bytes) -> dict:
    """What the reader made of a workbook, and what ``load_input`` then made of it (declaration mode), in
    a form to store and compare: the document (its series as dtype, length and hash), the cells, the
    canonical input and its warnings as hashes, the rest as it is."""
    case = read_workbook(data)
    try:
        validated = load_input(data, filename="workbook.xlsx")
        checked = {"canonical": hashlib.sha256(validated.canonical_json()).hexdigest(),
                   "warnings": _digest([warning.as_dict() for warning in validated.warnings])}
    except InputErrors as raised:
        checked = {"errors": raised.as_list()}
    return {
        "document": _digest(case.document),
        "cells": _digest({path: cell.at() for path, cell in case.locator._cells.items()}),
        "errors": [[error.loc, _plain(error.value), error.rule, error.message] for error in case.errors],
        "warnings": [[warning.loc, warning.code, warning.message, warning.value] for warning in case.warnings],
        "unreadable": sorted(case.unreadable),
        "load_input": checked,
    }


def _without_parser_words(outcome: dict) -> dict:
    unreadable = "The workbook cannot be read: …"
    errors = [error[:3] + ([unreadable] if error[2] == "xlsx_unreadable" else error[3:]) for error in outcome["errors"]]
    checked = {**outcome["load_input"], "errors": [
        {**error, "message": unreadable} if error["rule"] == "xlsx_unreadable" else error
        for error in outcome["load_input"].get("errors", [])]}
    return {**outcome, "errors": errors, "load_input": checked}


@cache
def _expected() -> dict:
    return json.loads(EXPECTATIONS.read_text())


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(WORKBOOKS))
def test_the_reader_reads_as_the_old_reader(name):
    outcome = reader_outcome(WORKBOOKS[name]())
    expected = _expected()[name]
    if outcome != expected:
        assert _without_parser_words(outcome) == _without_parser_words(expected)
        assert any(error[2] == "xlsx_unreadable" for error in expected["errors"])


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(WRITTEN_ANOTHER_WAY))
def test_cells_written_another_way_read_as_the_original(name):
    original, change = WRITTEN_ANOTHER_WAY[name]
    assert reader_outcome(change(original())) == reader_outcome(original())


def test_every_workbook_has_its_expectation():
    assert sorted(_expected()) == sorted(WORKBOOKS)


def test_an_empty_value_in_a_series_is_a_gap():
    """``<v></v>`` is an empty cell, as openpyxl reads it on the other sheets; the old scan took
    ``float(b'')`` and refused the whole workbook as unreadable."""
    data = edit_sheet("WLTP-H", cell_xml("G80", 's="189"><v></v></c>'))(demo_path().read_bytes())
    case = read_workbook(data)
    assert [(error.loc, error.rule) for error in case.errors] == [
        ("WLTP-H!G80 engine_coolant_temperatures", "series_gap")]
    assert case.unreadable == {"wltp_h.series.coolant_temperature_c"}


if __name__ == "__main__":
    outcomes = {name: reader_outcome(build()) for name, build in sorted(WORKBOOKS.items())}
    EXPECTATIONS.write_text("{\n" + ",\n".join(f"{json.dumps(name)}: {json.dumps(outcome, ensure_ascii=False)}"
                                                for name, outcome in outcomes.items()) + "\n}\n")
    print(f"{len(outcomes)} outcomes written to {EXPECTATIONS}", file=sys.stderr)
