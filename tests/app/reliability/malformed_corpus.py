"""A generated corpus of malformed inputs: mutations of the shipped demo workbook and of its JSON form.

Every entry is invalid by construction (a required field removed, a value of the wrong type or out of
its physical range, broken syntax or encoding, a damaged or hostile zip), so the service must refuse
each with a 4xx that says what is wrong, and must never answer 5xx.
"""

from __future__ import annotations

import copy
import io
import json
import re
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from importlib.resources import files

from pydantic import BaseModel

from app.inputs.jsonform import example_case
from app.inputs.schema import CaseInput
from app.media import XLSX_MEDIA_TYPE

DEMO_WORKBOOK = "co2mpas_conventional_ta.xlsx"
INPUTS_SHEET = "xl/worksheets/sheet2.xml"
SERIES_SHEETS = {
    "WLTP-H": "xl/worksheets/sheet6.xml",
    "WLTP-L": "xl/worksheets/sheet7.xml",
    "NEDC-H": "xl/worksheets/sheet9.xml",
}
NUMERIC_PARAMETERS = (
    "engine_capacity",
    "engine_stroke",
    "engine_max_power",
    "engine_speed_at_max_power",
    "final_drive_ratio",
    "service_battery_capacity",
    "service_battery_nominal_voltage",
    "alternator_nominal_power",
    "engine_is_turbo",
    "has_start_stop",
)
POSITIVE_PARAMETERS = ("engine_capacity", "engine_max_power", "engine_speed_at_max_power", "engine_stroke")


@dataclass(frozen=True)
class MalformedInput:
    name: str
    data: bytes
    filename: str | None = None  # None: sent as a JSON body; else as a multipart upload
    content_type: str = "application/json"


# ---------------------------------------------------------------- JSON


def json_corpus() -> list[MalformedInput]:
    case = example_case()
    entries = [
        *_json_syntax(),
        *_json_missing_fields(case),
        *_json_wrong_types(case),
        *_json_extra_fields(case),
    ]
    return entries


def _json_entry(name: str, document) -> MalformedInput:
    return MalformedInput(f"json: {name}", json.dumps(document).encode())


def _json_syntax() -> Iterator[MalformedInput]:
    body = json.dumps(example_case()).encode()
    for fraction in (0.0, 0.001, 0.1, 0.25, 0.5, 0.75, 0.9, 0.999):
        yield MalformedInput(f"json: truncated at {fraction:.1%}", body[: int(len(body) * fraction)])
    yield MalformedInput("json: not UTF-8", b'{"vehicle_family_id": "\xff\xfe"}')
    yield MalformedInput("json: UTF-16", json.dumps({"input_version": "4"}).encode("utf-16"))
    yield MalformedInput("json: top-level array", b"[1, 2, 3]")
    yield MalformedInput("json: top-level string", b'"case"')
    yield MalformedInput("json: null", b"null")
    yield MalformedInput("json: empty object", b"{}")
    yield MalformedInput("json: whitespace only", b"   \n ")
    yield MalformedInput("json: nested 100000 deep", b"[" * 100_000 + b"]" * 100_000)
    yield MalformedInput("json: nested objects 40 deep", (b'{"a":' * 40) + b"1" + b"}" * 40)
    yield MalformedInput("json: trailing garbage", body + b"garbage")
    yield MalformedInput("json: single quotes", body.replace(b'"', b"'", 20))
    for literal in (b"NaN", b"Infinity", b"-Infinity"):
        for path in (
            ("engine", "capacity_cc"),
            ("wltp_h", "series", "velocity_kmh", 10),
            ("nedc_h", "declared_co2_g_km"),
        ):
            document = example_case()
            _walk(document, path[:-1])[path[-1]] = "__literal__"
            data = json.dumps(document).encode().replace(b'"__literal__"', literal)
            yield MalformedInput(f"json: {'.'.join(map(str, path))} = {literal.decode()}", data)
    yield MalformedInput("json: NUL bytes", b"\x00" * 64)
    yield MalformedInput(
        "json: a workbook's bytes as JSON", _demo_workbook()[:4096], None, "application/json"
    )


def _required_paths(model: type[BaseModel], document: dict, prefix: tuple = ()) -> Iterator[tuple]:
    """Paths of the required fields of ``model`` (recursing into nested models present in the document)."""
    for name, field in model.model_fields.items():
        key = field.alias or name
        if key not in document:
            continue
        path = (*prefix, key)
        if field.is_required():
            yield path
        nested = _nested_model(field.annotation)
        if nested is not None and isinstance(document[key], dict):
            yield from _required_paths(nested, document[key], path)


def _nested_model(annotation) -> type[BaseModel] | None:
    candidates = [annotation, *getattr(annotation, "__args__", ())]
    return next((c for c in candidates if isinstance(c, type) and issubclass(c, BaseModel)), None)


def _json_missing_fields(case: dict) -> Iterator[MalformedInput]:
    for path in _required_paths(CaseInput, case):
        document = copy.deepcopy(case)
        parent = _walk(document, path[:-1])
        del parent[path[-1]]
        yield _json_entry(f"{'.'.join(path)} removed", document)


def _leaves(value, path: tuple = ()) -> Iterator[tuple[tuple, object]]:
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _leaves(item, (*path, key))
    elif isinstance(value, list):
        if value:
            yield (*path, 0), value[0]  # one element stands for the whole series
    elif value is not None:
        yield path, value


def _json_wrong_types(case: dict) -> Iterator[MalformedInput]:
    for path, value in _leaves(case):
        if isinstance(value, bool):
            replacement = "perhaps"
        elif isinstance(value, int | float):
            replacement = "twelve"
        elif isinstance(value, str):
            replacement = {"nested": ["not", "a", "string"]}
        else:
            continue
        document = copy.deepcopy(case)
        _walk(document, path[:-1])[path[-1]] = replacement
        yield _json_entry(f"{'.'.join(map(str, path))} = {json.dumps(replacement)}", document)
    for key in ("wltp_h", "nedc_h", "engine"):
        document = copy.deepcopy(case)
        document[key] = [document[key]]
        yield _json_entry(f"{key} is a list", document)


def _json_extra_fields(case: dict) -> Iterator[MalformedInput]:
    for path in ((), ("engine",), ("wltp_h",), ("drivetrain",)):
        document = copy.deepcopy(case)
        _walk(document, path)["typo_field"] = 1
        yield _json_entry(f"unknown field {'.'.join((*path, 'typo_field'))}", document)


def _walk(document, path: tuple):
    for key in path:
        document = document[key]
    return document


# ---------------------------------------------------------------- xlsx


@cache
def _demo_workbook() -> bytes:
    return files("app.data").joinpath(DEMO_WORKBOOK).read_bytes()


def _entries() -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(_demo_workbook())) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def _zip(entries: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    return buffer.getvalue()


def _xlsx_entry(name: str, data: bytes, filename: str = DEMO_WORKBOOK) -> MalformedInput:
    return MalformedInput(f"xlsx: {name}", data, filename, XLSX_MEDIA_TYPE)


def xlsx_corpus() -> list[MalformedInput]:
    return [*_xlsx_container(), *_xlsx_hostile(), *_xlsx_cells()]


def _xlsx_container() -> Iterator[MalformedInput]:
    data = _demo_workbook()
    for fraction in (0.0, 0.0001, 0.01, 0.1, 0.3, 0.5, 0.7, 0.9, 0.99, 0.9999):
        yield _xlsx_entry(f"truncated at {fraction:.2%}", data[: int(len(data) * fraction)])
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        sheet = archive.getinfo("xl/worksheets/sheet9.xml")
    for offset in (100, 1000, 10_000, 50_000, 100_000, 200_000):  # inside the NEDC-H sheet's compressed data
        damaged = bytearray(data)
        position = sheet.header_offset + 30 + len(sheet.filename) + offset
        damaged[position] ^= 0xFF
        yield _xlsx_entry(f"byte flipped in the NEDC-H sheet at +{offset}", bytes(damaged))
    entries = _entries()
    # (a missing NEDC sheet is no error: the NEDC is a fixed cycle and its sheet is optional)
    for name in (
        "xl/workbook.xml",
        INPUTS_SHEET,
        "xl/worksheets/sheet6.xml",
        "xl/worksheets/sheet7.xml",
        "[Content_Types].xml",
        "xl/_rels/workbook.xml.rels",
    ):
        without = {key: value for key, value in entries.items() if key != name}
        yield _xlsx_entry(f"{name} removed", _zip(without))
        yield _xlsx_entry(f"{name} is not XML", _zip({**entries, name: b"<not really xml"}))
    renamed = dict(entries)
    renamed["xl/workbook.xml"] = entries["xl/workbook.xml"].replace(
        b'name="Inputs.mt"', b'name="Inputs.renamed"'
    )
    yield _xlsx_entry("Inputs.mt sheet renamed", _zip(renamed))
    renamed["xl/workbook.xml"] = entries["xl/workbook.xml"].replace(b'name="WLTP-H"', b'name="WLTP-X"')
    yield _xlsx_entry("WLTP-H sheet renamed", _zip(renamed))


def _xlsx_hostile() -> Iterator[MalformedInput]:
    entries = _entries()
    bomb = io.BytesIO()
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
        archive.writestr("xl/media/zeros.bin", b"\0" * (300 * 1024 * 1024))
    yield _xlsx_entry("zip bomb: 300 MiB of zeros inside", bomb.getvalue())
    ratio = io.BytesIO()
    with zipfile.ZipFile(ratio, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as archive:
        for name, content in entries.items():
            archive.writestr(
                name, b"\0" * (50 * 1024 * 1024) if name == "xl/worksheets/sheet6.xml" else content
            )
    yield _xlsx_entry("zip bomb: a 50 MiB sheet compressed 1000:1", ratio.getvalue())
    many = io.BytesIO()
    with zipfile.ZipFile(many, "w", zipfile.ZIP_STORED) as archive:
        for index in range(3000):
            archive.writestr(f"xl/junk/{index}.xml", b"")
    yield _xlsx_entry("zip with 3000 entries", many.getvalue())
    yield _xlsx_entry("old Excel (OLE) bytes", b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1" + b"\0" * 4096, "demo.xls")
    yield _xlsx_entry("empty file", b"")
    yield _xlsx_entry("text named .xlsx", b"vehicle_family_id,IP-10-AAA-2017-0000\n")
    yield _xlsx_entry("zip of a text file", _zip({"readme.txt": b"hello"}))
    yield _xlsx_entry("workbook inside a zip", _zip({DEMO_WORKBOOK: _demo_workbook()}))
    yield _xlsx_entry("zip magic then noise", b"PK\x03\x04" + bytes(range(256)) * 16)


def _set_cell(sheet_xml: bytes, reference: str, inline_text: str) -> bytes:
    """The cell ``reference`` (e.g. C12) with its value replaced by an inline string."""
    pattern = re.compile(rb'<c r="' + reference.encode() + rb'"([^>]*?)(?: t="\w+")?(?:/>|>.*?</c>)', re.S)
    replacement = f'<c r="{reference}"\\1 t="inlineStr"><is><t>{inline_text}</t></is></c>'.encode()
    changed, count = pattern.subn(replacement, sheet_xml, count=1)
    assert count == 1, f"cell {reference} not found"
    return changed


def _parameter_row(sheet_xml: bytes, parameter: str) -> int:
    match = re.search(rb'<c r="B(\d+)"[^>]*><is><t>' + re.escape(parameter.encode()) + rb"</t>", sheet_xml)
    assert match, f"parameter {parameter} not in the Inputs sheet"
    return int(match.group(1))


def _xlsx_cells() -> Iterator[MalformedInput]:
    entries = _entries()
    inputs = entries[INPUTS_SHEET]
    for parameter in NUMERIC_PARAMETERS:
        cell = f"C{_parameter_row(inputs, parameter)}"
        yield _xlsx_entry(
            f"Inputs.mt {parameter} ({cell}) is text",
            _zip({**entries, INPUTS_SHEET: _set_cell(inputs, cell, "lots")}),
        )
    for parameter in POSITIVE_PARAMETERS:
        cell = f"C{_parameter_row(inputs, parameter)}"
        negative = re.sub(rb'(<c r="' + cell.encode() + rb'"[^>]*><v>)', rb"\1-", inputs, count=1)
        yield _xlsx_entry(
            f"Inputs.mt {parameter} ({cell}) is negative", _zip({**entries, INPUTS_SHEET: negative})
        )
    for sheet_name, path in SERIES_SHEETS.items():
        for cell in ("A100", "B100", "B200"):  # times and velocities
            mutated = _set_cell(entries[path], cell, "n/a")
            yield _xlsx_entry(f"{sheet_name} {cell} is text", _zip({**entries, path: mutated}))


@cache
def corpus() -> list[MalformedInput]:
    return json_corpus() + xlsx_corpus()
