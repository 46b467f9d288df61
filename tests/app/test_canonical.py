"""The canonical JSON forms, and an encoded object spliced into larger values."""

from __future__ import annotations

import json
import random
from enum import StrEnum
from importlib.resources import files

import numpy as np

from app.canonical import EncodedJSON, canonical_json, large_canonical_json, pydantic_canonical_json

DOCUMENT = {"z": [1.5, 2.25, None], "a": {"y": "é", "b": [{"d": 1, "c": 2}]}, "m": 0.1}


def test_both_forms_sort_keys_at_every_level_without_whitespace():
    expected = '{"a":{"b":[{"c":2,"d":1}],"y":"é"},"m":0.1,"z":[1.5,2.25,null]}'.encode()
    assert canonical_json(DOCUMENT) == expected
    assert large_canonical_json(DOCUMENT) == expected


def test_an_encoded_object_is_written_as_its_own_form_wherever_it_is():
    encoded = EncodedJSON(DOCUMENT)
    assert encoded == DOCUMENT and encoded.canonical == large_canonical_json(DOCUMENT)
    assert large_canonical_json(encoded) is encoded.canonical
    plain = {"document": DOCUMENT, "list": [DOCUMENT, 1], "k": "v"}
    embedding = {"document": encoded, "list": [encoded, 1], "k": "v"}
    assert large_canonical_json(embedding) == large_canonical_json(plain)
    assert json.loads(large_canonical_json(embedding)) == plain


def test_strings_inside_and_beside_an_encoded_object_are_written_as_they_are():
    lookalike = {"text": "\x00" + "0" * 32, "inner": EncodedJSON({"text": "\x00" + "f" * 32})}
    assert json.loads(large_canonical_json(lookalike)) == {
        "text": "\x00" + "0" * 32,
        "inner": {"text": "\x00" + "f" * 32},
    }


def test_nan_and_infinities_are_null_and_numpy_values_numbers():
    value = {"x": float("nan"), "y": [float("inf"), -np.inf], "z": np.float64(0.5), "n": np.int64(3)}
    assert large_canonical_json(value) == b'{"n":3,"x":null,"y":[null,null],"z":0.5}'


class Fuel(StrEnum):
    DIESEL = "diesel"


def _tricky_values() -> dict:
    rng = np.random.default_rng(7)
    floats = (rng.standard_normal(20_000) * 10.0 ** rng.integers(-30, 30, 20_000)).tolist()
    floats += [0.0, -0.0, 1e-7, 1e-05, 5e-324, 1.7976931348623157e308, 0.1, 1e16, 1e21, 1e22, 123.456]
    text = "".join(chr(code) for code in range(0x30)) + "\u007f\u00e9\u2028\u2029\ufeff\U0001f600/<>&'\"\\"
    keys = random.Random(7)
    return {
        "floats": floats,
        "ints": [0, -1, 2**53 + 1, 2**63 - 1, -(2**63)],
        "text": text,
        "enum": Fuel.DIESEL,
        "keys": {"".join(keys.choice("aAzZ0_éü€😀") for _ in range(keys.randint(0, 4))): n for n in range(300)},
        "nested": [{"b": [True, False, None], "a": {}}, [], [[1.5]]],
    }


def test_orjson_writes_the_bytes_pydantic_does_the_definition_of_form_2():
    """The ledger's form 2 and the inputs' canonical forms were written by pydantic before orjson wrote
    them: stored hashes still verify only if the two agree on every value the service writes."""
    from app.inputs import load_input

    workbook = files("app.data").joinpath("co2mpas_conventional_ta.xlsx").read_bytes()
    case = load_input(workbook, filename="co2mpas_conventional_ta.xlsx", mode="ta").case.model_dump(mode="json")
    for value in (_tricky_values(), case, DOCUMENT, {"document": EncodedJSON(DOCUMENT), "list": [EncodedJSON(case)]}):
        assert large_canonical_json(value) == pydantic_canonical_json(value)


def test_numpy_arrays_are_written_as_the_same_numbers_in_lists():
    """An input's canonical form is written from its series' arrays (``ValidatedInput.canonical_json``):
    the bytes must be those of the same values as Python floats, which stored inputs were hashed as."""
    from app.inputs import load_input

    floats = np.array(_tricky_values()["floats"])
    strided = np.arange(40.0)[::3] / 7.0  # a view orjson's numpy encoder does not take
    value = {"series": floats, "strided": strided, "nested": {"a": [floats[:5], np.zeros(0)]}}
    as_lists = {"series": floats.tolist(), "strided": strided.tolist(), "nested": {"a": [floats[:5].tolist(), []]}}
    assert large_canonical_json(value) == large_canonical_json(as_lists)
    workbook = files("app.data").joinpath("co2mpas_conventional_ta.xlsx").read_bytes()
    validated = load_input(workbook, filename="co2mpas_conventional_ta.xlsx", mode="ta")
    assert validated.canonical_json() == pydantic_canonical_json(validated.case.model_dump(mode="json"))


def test_form_2_bytes_are_pinned():
    value = {"b": [1e-7, 1e-05, 0.1, 1e16, -0.0, 2**63 - 1], "a": "é\u2028\x01", "c": {"z": None, "y": True}}
    expected = b'{"a":"\xc3\xa9\xe2\x80\xa8\\u0001","b":[1e-7,0.00001,0.1,1e+16,-0.0,9223372036854775807],"c":{"y":true,"z":null}}'
    assert large_canonical_json(value) == expected


def test_what_orjson_refuses_pydantic_writes():
    assert large_canonical_json({"big": 2**64, "k": [1]}) == b'{"big":18446744073709551616,"k":[1]}'
