"""Property-based tests of the JSON form: whatever a client sends, the answer is a validated case or
``InputErrors`` with located errors, never another exception."""

from __future__ import annotations

import copy
import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.inputs import InputErrors, load_input

JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-10**12, 10**12) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=10), children, max_size=5),
    max_leaves=10,
)


def _paths(value, prefix=()):
    """Every path to a dict entry or a (short-listed) list element of the document."""
    if isinstance(value, dict):
        for key, item in value.items():
            yield (*prefix, key)
            yield from _paths(item, (*prefix, key))
    elif isinstance(value, list) and value:
        for index in (0, len(value) // 2, len(value) - 1):
            yield (*prefix, index)


def mutated(document: dict, data: st.DataObject, may_remove: bool) -> dict:
    """A copy of ``document`` with one to three entries replaced by arbitrary JSON values (or, when
    ``may_remove``, sometimes removed)."""
    document = copy.deepcopy(document)
    paths = list(_paths(document))
    for _ in range(data.draw(st.integers(1, 3))):
        *parents, leaf = data.draw(st.sampled_from(paths))
        target = document
        try:
            for part in parents:
                target = target[part]
            if may_remove and data.draw(st.booleans()) and isinstance(target, dict):
                target.pop(leaf, None)
            else:
                target[leaf] = data.draw(JSON_VALUES)
        except (KeyError, IndexError, TypeError):
            continue  # an earlier change removed or replaced the parent
    return document


def _answer(data: bytes) -> None:
    try:
        validated = load_input(data, mode="declaration")
    except InputErrors as raised:
        assert raised.errors
        for error in raised.errors:
            assert isinstance(error.loc, str) and error.loc and error.rule and error.message
            json.dumps(error.as_dict())
    else:
        json.loads(validated.canonical_json())


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_change_to_one_field_gives_a_case_or_input_errors(data, demo_case_json):
    document = mutated(demo_case_json, data, may_remove=True)
    _answer(json.dumps(document).encode())


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=300) | st.text(max_size=300).map(str.encode) | JSON_VALUES.map(lambda v: json.dumps(v).encode()))
def test_arbitrary_bytes_give_input_errors(data):
    _answer(data)
