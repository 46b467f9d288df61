"""The life cycle's rules: who takes which step from which state, which vehicle a sampled family tests,
the official value of a vehicle, De and the verification factor (the provisional rule of point 3.2.8)."""

from __future__ import annotations

import pytest

from app.config import LifeCyclePolicy
from app.ta import lifecycle, policy

POLICY = LifeCyclePolicy()


def test_each_step_is_taken_by_the_role_the_rule_names_from_the_states_it_follows():
    assert (
        lifecycle.check_step("not_confirmed", "request_test", "manufacturer").to_state
        == "physical_test_requested"
    )
    with pytest.raises(lifecycle.WrongRole, match="taken by the manufacturer"):
        lifecycle.check_step("not_confirmed", "accept_correlation", "authority")
    with pytest.raises(lifecycle.WrongRole, match="taken by the authority"):
        lifecycle.check_step("sampled", "record_test", "manufacturer")
    with pytest.raises(lifecycle.StepRefused, match="does not follow from state 'confirmed'"):
        lifecycle.check_step("confirmed", "request_test", "manufacturer")
    with pytest.raises(lifecycle.StepRefused, match="does not follow from state 'closed'"):
        lifecycle.check_step("closed", "correct_test", "authority")
    assert [step["step"] for step in lifecycle.next_steps("physical_test_recorded")] == [
        "correct_test",
        "close",
    ]
    assert lifecycle.next_steps("closed") == []


def test_a_sampled_draw_wins_over_the_verdict():
    assert lifecycle.state_after_correlation("confirmed", sampled=True) == "sampled"
    assert lifecycle.state_after_correlation("model_quality_failed", sampled=False) == "not_confirmed"
    assert lifecycle.state_after_correlation("confirmed", sampled=False) == "confirmed"


@pytest.mark.parametrize(("draw", "vehicle"), [(90, "H"), (94, "H"), (95, "L"), (99, "L")])
def test_the_draws_range_names_the_tested_vehicle(draw, vehicle):
    assert policy.tested_vehicle(draw, 10, ["H", "L"], POLICY) == vehicle
    assert policy.tested_vehicle(draw, 10, ["L"], POLICY) == "L"  # a one-vehicle family tests its vehicle


def test_the_split_follows_the_draws_own_sampling_rate_and_the_policy_names_the_lower_half():
    assert [policy.tested_vehicle(draw, 50, ["H", "L"], POLICY) for draw in (50, 74, 75, 99)] == ["H", "H", "L", "L"]
    swapped = LifeCyclePolicy(lower_draws_test="L")
    assert [policy.tested_vehicle(draw, 10, ["H", "L"], swapped) for draw in (90, 99)] == ["L", "H"]


def test_de_is_rounded_to_four_decimals_and_the_verification_factor_is_one_beyond_four_percent():
    assert policy.deviation_factor(157.0, 150.0, POLICY) == 0.0467
    assert policy.deviation_factor(149.0, 150.0, POLICY) == -0.0067
    assert policy.verification_factor(156.0, 150.0, POLICY) == 0  # exactly 4 % above
    assert policy.verification_factor(156.01, 150.0, POLICY) == 1
    assert policy.DEVIATION_RULE["provisional"] is True
    assert "3.2.8" in policy.DEVIATION_RULE["point"]


def test_the_official_value_is_the_declared_the_measured_or_the_correlation_value():
    cycle = {"declared_g_km": 150.0, "predicted_g_km": 160.0}
    assert policy.official_value(cycle, confirmed=True, measured_g_km=170.0, correlation_accepted=False) == (
        150.0,
        "declared",
    )
    assert policy.official_value(cycle, confirmed=False, measured_g_km=158.0, correlation_accepted=False) == (
        158.0,
        "measured",
    )
    assert policy.official_value(cycle, confirmed=False, measured_g_km=None, correlation_accepted=True) == (
        160.0,
        "correlation",
    )
    assert policy.official_value(cycle, confirmed=False, measured_g_km=None, correlation_accepted=False) == (
        None,
        None,
    )
    failed = {
        "overall": "model_quality_failed",
        "cycles": {"nedc_h": {"outcome": "confirmed"}, "nedc_l": None},
    }
    assert policy.confirmed_vehicles(failed) == []
