"""The JSON form of a case (the system-to-system API): exactly ``schema.CaseInput`` as JSON.

Also turns pydantic's validation errors, from either format, into ``InputError`` with a place a
person can find (``Locator``). An example document is ``example_case()`` (the shipped demo).
"""

from __future__ import annotations

import json
from typing import Any

from pydantic import ValidationError

from app.inputs.errors import InputError, Locator
from app.inputs.schema import CaseInput

MAX_JSON_DEPTH = 32


def parse_json(data: bytes) -> tuple[dict[str, Any] | None, list[InputError]]:
    """Decode a JSON document; a clear error for bad encoding, bad syntax or a non-object."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        return None, [
            InputError(
                "file", None, "json_encoding", f"The JSON input is not UTF-8 text (byte {error.start})."
            )
        ]
    try:
        document = json.loads(text)
    except json.JSONDecodeError as error:
        return None, [
            InputError(
                f"line {error.lineno} column {error.colno}",
                None,
                "json_syntax",
                f"The input is not valid JSON: {error.msg} at line {error.lineno}, column {error.colno}.",
            )
        ]
    except RecursionError:
        return None, [InputError("file", None, "json_depth", "The JSON input is nested too deeply.")]
    if not isinstance(document, dict):
        return None, [
            InputError(
                "file",
                type(document).__name__,
                "json_object",
                "The JSON input must be an object with the case fields (see the OpenAPI schema).",
            )
        ]
    if _depth(document) > MAX_JSON_DEPTH:
        return None, [
            InputError(
                "file", None, "json_depth", f"The JSON input is nested deeper than {MAX_JSON_DEPTH} levels."
            )
        ]
    return document, []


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
            errors.append(
                InputError(
                    locator(path), _short(item.get("input")), item["type"], f"{path}: {_message(item)}"
                )
            )
        return None, errors


MISSING_HINTS = {
    ("engine", "max_power_kw"): "a value is required (or the T1 map, full_load_speeds and full_load_powers, "
    "whose peak it is).",
    ("engine", "speed_at_max_power_rpm"): "a value is required (or the T1 map, whose peak's speed it is).",
}
"""What else gives a required value, for the message that it is missing."""


def _message(item: dict) -> str:
    if item["type"] == "missing":
        return MISSING_HINTS.get(tuple(item["loc"]), "a value is required.")
    if item["type"] == "extra_forbidden":
        return "is not a field of the case (check the spelling; see the OpenAPI schema)."
    message = item["msg"]
    if message.startswith("Value error, "):
        message = message[len("Value error, ") :]
    return message + ("" if message.endswith(".") else ".")


def _short(value: Any) -> Any:
    """The offending value, unless it is a whole structure (a series or a section)."""
    if isinstance(value, dict | list | tuple) or hasattr(value, "shape"):
        return f"<{type(value).__name__} of {len(value)}>"
    return value


def example_case() -> dict[str, Any]:
    """The JSON form of the shipped demo (``co2mpas_conventional_ta.xlsx``), for docs and tests."""
    from app.inputs import demo_path, load_input_path

    return json.loads(load_input_path(demo_path(ta=True), mode="ta").canonical_json())
