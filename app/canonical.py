"""Canonical JSON: the exact bytes that are hashed and signed.

Two forms, both UTF-8 with keys sorted at every level, no whitespace and non-ASCII written as is:

* ``canonical_json`` is ``json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
  allow_nan=False)``. Signed records (EC records, family draws, ledger entries) use it: a verifier in
  any language reproduces it from the documented rule, and these values are small.
* ``large_canonical_json`` writes the same structure with pydantic's encoder, about a fifth of the
  time on an input case or a result document (tens of thousands of numbers). It differs from
  ``canonical_json`` only in how some small floats are spelled (``0.00001`` for ``1e-05``, ``1e-7``
  for ``1e-07``). Inputs' canonical forms and the ledger's content hashes (form 2) use it.

A large object that is stored, hashed and embedded in other hashed values (a result document) is
encoded once: ``EncodedJSON`` holds it with its ``large_canonical_json`` bytes, which the database
stores as they are and ``large_canonical_json`` copies into any value that contains the object.
"""

from __future__ import annotations

import json
import uuid

import pydantic_core


def canonical_json(value: object) -> bytes:
    return json.dumps(
        value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False
    ).encode("utf-8")


class EncodedJSON(dict):
    """A JSON object (a ``dict``) and its ``large_canonical_json`` bytes (``canonical`` when the caller
    has them already). The bytes are taken as they are wherever the object is written, so the object
    must not be changed once encoded."""

    __slots__ = ("canonical",)

    def __init__(self, value: dict, canonical: bytes | None = None):
        super().__init__(value)
        self.canonical = large_canonical_json(value) if canonical is None else canonical


def large_canonical_json(value: object, *, inf_nan_mode: str = "null") -> bytes:
    """``inf_nan_mode`` as pydantic's: NaN and infinities become ``null`` by default, or ``"constants"``
    (``NaN``, ``Infinity``: not JSON) for a caller that looks for them."""
    if isinstance(value, EncodedJSON):
        return value.canonical
    embedded: dict[bytes, bytes] = {}
    encoded = pydantic_core.to_json(_sorted_keys(value, embedded), inf_nan_mode=inf_nan_mode)
    for placeholder, canonical in embedded.items():
        encoded = encoded.replace(placeholder, canonical, 1)
    return encoded


def _sorted_keys(value, embedded: dict[bytes, bytes]):
    """``value`` with every object's keys in sorted order; lists of plain values (the series) as they are.
    An ``EncodedJSON`` inside becomes a placeholder string unique to this call, recorded in ``embedded``
    with the bytes that replace it (its quoted JSON, which no other string in the output can equal)."""
    if isinstance(value, EncodedJSON):
        placeholder = f"\x00{uuid.uuid4().hex}"
        embedded[pydantic_core.to_json(placeholder)] = value.canonical
        return placeholder
    if isinstance(value, dict):
        return {key: _sorted_keys(value[key], embedded) for key in sorted(value)}
    if isinstance(value, list) and not set(map(type, value)).isdisjoint((dict, list, EncodedJSON)):
        return [_sorted_keys(item, embedded) for item in value]
    return value
