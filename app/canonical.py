"""Canonical JSON: the exact bytes that are hashed and signed.

Two forms, both UTF-8 with keys sorted at every level, no whitespace and non-ASCII written as is:

* ``canonical_json`` is ``json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
  allow_nan=False)``. Signed records (EC records, family draws, ledger entries) use it: a verifier in
  any language reproduces it from the documented rule, and these values are small.
* ``large_canonical_json`` writes the same structure as pydantic's encoder over sorted keys: that is its
  definition, and it differs from ``canonical_json`` only in how some small floats are spelled
  (``0.00001`` for ``1e-05``, ``1e-7`` for ``1e-07``); NaN and infinities become ``null``. Inputs'
  canonical forms and the ledger's content hashes (form 2) use it. It is written by orjson, which
  produces the same bytes (``tests/app/test_canonical.py`` holds the two to it) three to four times
  faster than pydantic; pydantic itself writes what orjson refuses (an integer past 64 bits, a key that
  is not a string).

A large object that is stored, hashed and embedded in other hashed values (a result document) is
encoded once: ``EncodedJSON`` holds it with its ``large_canonical_json`` bytes, which the database
stores as they are and ``large_canonical_json`` copies into any value that contains the object.
``PlainJSON`` marks an object that its producer built of plain JSON values only, so that its bytes
decode to an equal object and a consumer need not read them back to know what was stored.
"""

from __future__ import annotations

import json

import numpy as np
import orjson
import pydantic_core


def canonical_json(value: object) -> bytes:
    return json.dumps(
        value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False
    ).encode("utf-8")


class PlainJSON(dict):
    """A JSON object made only of ``str``, ``bool``, ``int``, finite ``float``, ``None``, ``list`` and
    ``dict`` (no numpy scalars, no NaN, no subclasses): its ``large_canonical_json`` bytes decode to an
    equal object. The producer vouches for that (``app.reports.document.result_document``, tested)."""

    __slots__ = ()


class EncodedJSON(dict):
    """A JSON object (a ``dict``) and its ``large_canonical_json`` bytes (``canonical`` when the caller
    has them already). The bytes are taken as they are wherever the object is written, so the object
    must not be changed once encoded."""

    __slots__ = ("canonical",)

    def __init__(self, value: dict, canonical: bytes | None = None):
        super().__init__(value)
        self.canonical = large_canonical_json(value) if canonical is None else canonical


def large_canonical_json(value: object) -> bytes:
    if isinstance(value, EncodedJSON):
        return value.canonical
    try:
        return orjson.dumps(value, default=_orjson_default, option=_ORJSON_OPTIONS)
    except TypeError:  # what orjson does not write: pydantic's encoder, the form's definition
        return pydantic_canonical_json(value)


def pydantic_canonical_json(value: object) -> bytes:
    """``large_canonical_json`` as pydantic's encoder writes it (keys sorted here first). An
    ``EncodedJSON`` inside is written from its values, which give its bytes again."""
    return pydantic_core.to_json(_sorted_keys(value))


# numpy scalars and arrays as numbers; subclasses of str, int, dict and list through _orjson_default
_ORJSON_OPTIONS = orjson.OPT_SORT_KEYS | orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_PASSTHROUGH_SUBCLASS


def _orjson_default(value):
    if isinstance(value, EncodedJSON):
        return orjson.Fragment(value.canonical)
    if isinstance(value, np.ndarray):  # what orjson's numpy encoder leaves: a strided view, say
        return value.tolist()
    for plain in (str, int, dict, list):  # a subclass (a str enum, say) written as its plain value
        if isinstance(value, plain):
            return plain(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _sorted_keys(value):
    """``value`` with every object's keys in sorted order; lists of plain values (the series) as they are."""
    if isinstance(value, dict):
        return {key: _sorted_keys(value[key]) for key in sorted(value)}
    if isinstance(value, list) and not set(map(type, value)).isdisjoint((dict, list, EncodedJSON)):
        return [_sorted_keys(item) for item in value]
    return value
