"""The canonical JSON forms, and an encoded object spliced into larger values."""

from __future__ import annotations

import json

from app.canonical import EncodedJSON, canonical_json, large_canonical_json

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


def test_its_bytes_are_what_was_encoded_even_if_a_string_looks_like_a_placeholder():
    lookalike = {"text": "\x00" + "0" * 32, "inner": EncodedJSON({"text": "\x00" + "f" * 32})}
    assert json.loads(large_canonical_json(lookalike)) == {
        "text": "\x00" + "0" * 32,
        "inner": {"text": "\x00" + "f" * 32},
    }


def test_nan_is_null_unless_constants_are_asked_for():
    assert large_canonical_json({"x": float("nan")}) == b'{"x":null}'
    assert large_canonical_json({"x": float("inf")}, inf_nan_mode="constants") == b'{"x":Infinity}'
