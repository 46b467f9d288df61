"""The JSON form of a case (the system-to-system API): exactly ``schema.CaseInput`` as JSON.

Also turns pydantic's validation errors, from either format, into ``InputError`` with a place a
person can find (``Locator``). An example document is ``example_case()`` (the shipped demo).
"""

from __future__ import annotations

import json
from typing import Any

from pydantic import ValidationError

from app.inputs.errors import InputError, Locator, shown
from app.inputs.schema import CaseInput

MAX_JSON_DEPTH = 32


ACCEPTED_FORMATS = (
    "co2ta reads the CO2MPAS input template as an .xlsx workbook (input versions 2.x to 4.x) or the JSON "
    "form of the case (see the OpenAPI schema)"
)
FILE_SIGNATURES = {
    b"\x89PNG": "a PNG image",
    b"\xff\xd8\xff": "a JPEG image",
    b"GIF8": "a GIF image",
    b"%PDF": "a PDF document",
    b"\x1f\x8b": "a gzip archive",
}
"""The first bytes of the files most often uploaded by mistake, to say what was sent."""


def parse_json(data: bytes) -> tuple[dict[str, Any] | None, list[InputError]]:
    """Decode a JSON document; a clear error for a file that is no JSON at all, bad syntax or a
    non-object."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        kind = next((name for magic, name in FILE_SIGNATURES.items() if data.startswith(magic)), "binary data")
        return None, [_not_an_input(kind, f"it begins with the bytes {data[:4].hex(' ')}")]
    try:
        document = json.loads(text)
    except json.JSONDecodeError as error:
        if error.pos == len(text) - len(text.lstrip()):  # not even its first character is JSON
            return None, [_not_an_input("text", f"it begins {text.lstrip()[:20]!r}")]
        return None, [
            InputError(
                f"line {error.lineno} column {error.colno}",
                text[error.pos : error.pos + 20],
                "json_syntax",
                f"{text[error.pos : error.pos + 20]!r} is not valid JSON: {error.msg[0].lower()}{error.msg[1:]}.",
            )
        ]
    except RecursionError:
        return None, [InputError("file", None, "json_depth", "The JSON input is nested too deeply.")]
    if not isinstance(document, dict):
        return None, [
            InputError(
                "file",
                shown(document),
                "json_object",
                f"The JSON input is {shown(document)}, not an object with the case fields (see the OpenAPI "
                "schema).",
            )
        ]
    if _depth(document) > MAX_JSON_DEPTH:
        return None, [
            InputError(
                "file", None, "json_depth", f"The JSON input is nested deeper than {MAX_JSON_DEPTH} levels."
            )
        ]
    return document, []


def _not_an_input(kind: str, evidence: str) -> InputError:
    return InputError(
        "file", kind, "format", f"This is {kind} ({evidence}), neither an xlsx workbook nor JSON: {ACCEPTED_FORMATS}."
    )


def parse_valid_case(data: bytes) -> CaseInput | None:
    """The case in ``data`` parsed and checked against ``CaseInput`` in one step (pydantic reads the
    bytes itself, no intermediate dict), or ``None`` when ``data`` is not a plain valid case, which
    ``parse_json`` and ``build_case`` then read again to say exactly what is wrong. Cases with
    ``engineering.other_inputs`` (free JSON) take that path too: only it checks their nesting depth."""
    try:
        case = CaseInput.model_validate_json(data)
    except ValidationError:
        return None
    if case.engineering is not None and case.engineering.other_inputs:
        return None
    return case


def _depth(value: Any, level: int = 0) -> int:
    if level > MAX_JSON_DEPTH:
        return level
    if isinstance(value, dict):
        return max((_depth(item, level + 1) for item in value.values()), default=level + 1)
    if isinstance(value, list) and value and isinstance(value[0], dict | list):
        return max(_depth(item, level + 1) for item in value)
    return level


def build_case(
    document: dict[str, Any], locator: Locator, skip_paths: set[str] = frozenset()
) -> tuple[CaseInput | None, list[InputError]]:
    """Validate a document against ``CaseInput``; every field error at once, located."""
    try:
        return CaseInput.model_validate(document), []
    except ValidationError as error:
        errors = []
        for item in error.errors(include_url=False):
            path = ".".join(str(part) if part != "" else '""' for part in item["loc"]) or "(document)"
            if any(path == skipped or path.startswith(skipped + ".") for skipped in skip_paths):
                continue  # the reader already said why this part is missing
            errors.append(InputError(locator(path), found_value(item), item["type"], plain_message(item)))
        return None, errors


MISSING_HINTS = {
    ("engine", "max_power_kw"): "a value is required (or the T1 map, full_load_speeds and full_load_powers, "
    "whose peak it is).",
    ("engine", "speed_at_max_power_rpm"): "a value is required (or the T1 map, whose peak's speed it is).",
}
"""What else gives a required value, for the message that it is missing."""

# pydantic's words for a broken constraint, said of the value found (``{value}``) with the limits of
# the constraint (pydantic's ``ctx``); its own words name Python types ("instance of EngineInput").
CONSTRAINT_MESSAGES = {
    "greater_than_equal": "{value} is below the lowest value allowed, {ge:g}.",
    "greater_than": "{value} is not above {gt:g}, the limit it must exceed.",
    "less_than_equal": "{value} is above the highest value allowed, {le:g}.",
    "less_than": "{value} is not below {lt:g}, the limit it must stay under.",
    "literal_error": "{value} is not one of {expected}.",
    "float_parsing": "{value} is not a number.",
    "float_type": "{value} is not a number.",
    "int_parsing": "{value} is not a whole number.",
    "int_type": "{value} is not a whole number.",
    "int_from_float": "{value} is not a whole number.",
    "finite_number": "{value} is not a finite number.",
    "bool_parsing": "{value} is not true or false.",
    "bool_type": "{value} is not true or false.",
    "string_type": "{value} is not text.",
    "string_too_long": "{value} is longer than the {max_length} characters allowed.",
    "string_too_short": "{value} is shorter than the {min_length} character(s) needed.",
    "too_long": "{value} is more than the {max_length} allowed.",
    "too_short": "{value} is fewer than the {min_length} needed.",
    "list_type": "{value} is not a list.",
    "model_type": "{value} is not an object of fields (see the OpenAPI schema).",
    "model_attributes_type": "{value} is not an object of fields (see the OpenAPI schema).",
    "dict_type": "{value} is not an object of fields (see the OpenAPI schema).",
    "extra_forbidden": "{value} is given for a field the case does not have (check the spelling; see the "
    "OpenAPI schema).",
}


def plain_message(item: dict) -> str:
    """A pydantic error (``ValidationError.errors()``) as what is wrong with the value found, without
    its place (the error's ``loc`` names that)."""
    kind = item["type"]
    if kind == "missing":
        return MISSING_HINTS.get(tuple(item["loc"]), "a value is required.")
    template = CONSTRAINT_MESSAGES.get(kind)
    if template is not None:
        return template.format(value=shown(item.get("input")), **item.get("ctx", {}))
    message = item["msg"].removeprefix("Value error, ")
    if kind != "value_error":  # a validator of the schema words its refusal with the value; pydantic does not
        message = f"{shown(item.get('input'))} is refused: {message[0].lower()}{message[1:]}"
    return message + ("" if message.endswith(".") else ".")


def found_value(item: dict) -> Any:
    """The value a pydantic error found: nothing for a missing one (pydantic gives the parent), a
    structure by its size."""
    if item["type"] == "missing":
        return None
    value = item.get("input")
    if isinstance(value, dict | list | tuple) or hasattr(value, "shape"):
        return shown(value)
    return value


def example_case() -> dict[str, Any]:
    """The JSON form of the shipped demo (``co2mpas_conventional_ta.xlsx``), for docs and tests."""
    from app.inputs import demo_path, load_input_path

    return json.loads(load_input_path(demo_path(ta=True), mode="ta").canonical_json())
