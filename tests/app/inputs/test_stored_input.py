"""The input as the service stores it: the canonical form a worker rebuilds the case from, and the one-step
JSON reading (``parse_valid_case``) that must accept exactly the cases the step-by-step reading accepts."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.inputs import InputErrors, ValidatedInput, demo_path, load_input, load_input_path
from app.inputs.errors import Locator
from app.inputs.jsonform import build_case, parse_json, parse_valid_case
from tests.app.inputs.conftest import DEV_CASES
from tests.app.inputs.test_json_properties import mutated


def _stored(validated: ValidatedInput) -> dict:
    """What ``app.services.submissions.submit`` stores of an accepted input."""
    canonical = validated.canonical_json()
    return {
        "canonical": canonical,
        "canonical_sha256": hashlib.sha256(canonical).hexdigest(),
        "mode": validated.mode,
        "warnings": [warning.as_dict() for warning in validated.warnings],
        "source_format": validated.source_format,
        "raw_sha256": validated.sha256(),
    }


def _rebuilt(stored: dict) -> ValidatedInput:
    return ValidatedInput.from_canonical(
        stored["canonical"],
        canonical_sha256=stored["canonical_sha256"],
        mode=stored["mode"],
        warnings=stored["warnings"],
        source_format=stored["source_format"],
        raw_sha256=stored["raw_sha256"],
    )


@pytest.mark.parametrize("path,mode", [(demo_path(ta=True), "ta"), (DEV_CASES[0], "engineering")])
def test_a_stored_input_rebuilds_the_accepted_case_with_its_warnings(path, mode):
    accepted = load_input_path(path, mode=mode)
    rebuilt = _rebuilt(_stored(accepted))
    assert rebuilt.canonical_json() == accepted.canonical_json()
    assert (rebuilt.mode, rebuilt.warnings, rebuilt.source_format, rebuilt.family_id, rebuilt.sha256()) == (
        accepted.mode,
        accepted.warnings,
        accepted.source_format,
        accepted.family_id,
        accepted.sha256(),
    )
    assert rebuilt.warnings
    assert np.array_equal(rebuilt.to_simcore().wltp_h.velocity_kmh, accepted.to_simcore().wltp_h.velocity_kmh)


def test_a_stored_input_changed_after_acceptance_is_refused():
    stored = _stored(load_input_path(demo_path(ta=True), mode="ta"))
    stored["canonical"] = stored["canonical"].replace(b'"capacity_cc":', b'"capacity_cc": ', 1)
    with pytest.raises(InputErrors) as raised:
        _rebuilt(stored)
    (error,) = raised.value.errors
    assert error.rule == "canonical_sha256" and stored["canonical_sha256"] in error.message


def test_canonical_json_sorts_free_json_names_at_every_level(dev_case_json):
    names = {"zeta": {"b": [1, {"y": 1, "x": 2}], "a": None}, "alpha": 1}
    document = {**dev_case_json, "engineering": {"other_inputs": names}}
    reordered = {**dev_case_json, "engineering": {"other_inputs": dict(reversed(list(names.items())))}}
    first = load_input(json.dumps(document).encode(), mode="engineering").canonical_json()
    assert first == load_input(json.dumps(reordered).encode(), mode="engineering").canonical_json()
    assert b'"other_inputs":{"alpha":1,"zeta":{"a":null,"b":[1,{"x":2,"y":1}]}}' in first


def _step_by_step(data: bytes):
    document, errors = parse_json(data)
    return None if document is None else build_case(document, Locator())[0]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_the_one_step_reading_accepts_what_the_step_by_step_reading_accepts(data, demo_case_json):
    document = mutated(demo_case_json, data, may_remove=False)
    raw = json.dumps(document).encode()
    one_step, step_by_step = parse_valid_case(raw), _step_by_step(raw)
    if one_step is not None:
        assert step_by_step is not None
        assert one_step.model_dump_json() == step_by_step.model_dump_json()
