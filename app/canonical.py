"""Canonical JSON: the exact bytes that are hashed and signed.

Two forms, both UTF-8 with keys sorted at every level, no whitespace and non-ASCII written as is:

* ``canonical_json`` is ``json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
  allow_nan=False)``. Signed records (EC records, family draws, ledger entries) use it: a verifier in
  any language reproduces it from the documented rule, and these values are small.
* ``large_canonical_json`` writes the same structure with pydantic's encoder, about a fifth of the
  time on an input case or a result document (tens of thousands of numbers). It differs from
  ``canonical_json`` only in how some small floats are spelled (``0.00001`` for ``1e-05``, ``1e-7``
  for ``1e-07``). Inputs' canonical forms and the ledger's content hashes (form 2) use it.
"""

from __future__ import annotations

import json

import pydantic_core


def canonical_json(value: object) -> bytes:
    return json.dumps(
        value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False
    ).encode("utf-8")


def large_canonical_json(value: object) -> bytes:
    return pydantic_core.to_json(_sorted_keys(value))


def _sorted_keys(value):
    """``value`` with every object's keys in sorted order; lists of plain values (the series) as they are."""
    if isinstance(value, dict):
        return {key: _sorted_keys(value[key]) for key in sorted(value)}
    if isinstance(value, list) and not set(map(type, value)).isdisjoint((dict, list)):
        return [_sorted_keys(item) for item in value]
    return value
