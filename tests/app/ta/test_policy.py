"""The verdict per NEDC-H/L from predicted and declared values, under the configured policy."""

from __future__ import annotations

import pytest

from app.config import VerdictPolicy
from app.ta.policy import decide, deviation_pct


def document(predicted_h, declared_h, predicted_l, declared_l, failures=()):
    return {
        "nedc_h": {"co2_g_km": predicted_h, "declared_g_km": declared_h},
        "nedc_l": {"co2_g_km": predicted_l, "declared_g_km": declared_l},
        "failures": list(failures),
        "model_version": "test",
    }


def test_deviation_is_predicted_over_declared_minus_one_in_percent():
    assert deviation_pct(104.0, 100.0) == pytest.approx(4.0)
    assert deviation_pct(95.0, 100.0) == pytest.approx(-5.0)


def test_within_tolerance_is_confirmed_and_above_it_is_not():
    verdict = decide(document(103.9, 100.0, 120.0, 120.0), VerdictPolicy())
    assert verdict["overall"] == "confirmed"
    verdict = decide(document(104.5, 100.0, 120.0, 120.0), VerdictPolicy())
    assert verdict["overall"] == "not_confirmed"
    assert verdict["cycles"]["nedc_h"]["message"] == "not confirmed: physical test may be requested"
    assert verdict["cycles"]["nedc_l"]["outcome"] == "confirmed"


def test_a_declared_value_above_the_prediction_is_confirmed():
    assert decide(document(90.0, 100.0, 90.0, 100.0), VerdictPolicy())["overall"] == "confirmed"


def test_the_tolerance_and_version_come_from_the_policy_and_are_recorded():
    policy = VerdictPolicy(version="strict-1", tolerance_pct=2.0)
    verdict = decide(document(103.0, 100.0, 100.0, 100.0), policy)
    assert verdict["overall"] == "not_confirmed"
    assert verdict["policy"] == {"version": "strict-1", "tolerance_pct": 2.0, "sampling_rate_pct": 10}


def test_failed_model_quality_is_flagged_not_passed():
    verdict = decide(
        document(100.0, 100.0, 100.0, 100.0, failures=["WLTP-H self-check 7 % off"]), VerdictPolicy()
    )
    assert verdict["overall"] == "model_quality_failed"
    assert verdict["flags"] == ["model_quality_failed"]
    assert verdict["failures"] == ["WLTP-H self-check 7 % off"]


def test_without_declared_values_there_is_nothing_to_confirm():
    verdict = decide(document(100.0, None, 100.0, None), VerdictPolicy())
    assert verdict["overall"] == "not_declared"
    assert verdict["cycles"]["nedc_h"]["deviation_pct"] is None


def test_the_policy_is_configured_from_the_environment(monkeypatch):
    from app.config import Settings

    monkeypatch.setenv("CO2TA_VERDICT_POLICY__TOLERANCE_PCT", "3.5")
    monkeypatch.setenv("CO2TA_VERDICT_POLICY__VERSION", "2027.1")
    policy = Settings().verdict_policy
    assert (policy.version, policy.tolerance_pct, policy.sampling_rate_pct) == ("2027.1", 3.5, 10)


@pytest.mark.parametrize("present,absent", [("nedc_l", "nedc_h"), ("nedc_h", "nedc_l")])
def test_a_one_vehicle_family_is_judged_on_its_vehicle_alone(present, absent):
    one_vehicle = {present: {"co2_g_km": 103.0, "declared_g_km": 100.0}, absent: None, "failures": []}
    verdict = decide(one_vehicle, VerdictPolicy())
    assert verdict["overall"] == "confirmed" and verdict["cycles"][absent] is None
    assert verdict["cycles"][present]["deviation_pct"] == pytest.approx(3.0)
    vehicle = present[-1].upper()
    assert verdict["vehicles"] == [vehicle]
    assert verdict["message"] == f"declared values confirmed (a one-vehicle family: vehicle {vehicle} only)"
    one_vehicle[present]["co2_g_km"] = 105.0
    assert decide(one_vehicle, VerdictPolicy())["overall"] == "not_confirmed"
    assert decide(document(100.0, 100.0, 100.0, 100.0), VerdictPolicy())["vehicles"] == ["H", "L"]


def test_a_not_confirmed_verdict_says_whether_the_declared_value_lies_inside_the_interval():
    inside = document(105.0, 100.0, 120.0, 120.0)
    inside["nedc_h"]["interval_g_km"] = [99.0, 111.0]
    verdict = decide(inside, VerdictPolicy())["cycles"]["nedc_h"]
    assert verdict["outcome"] == "not_confirmed" and verdict["declared_in_interval"] is True
    assert "inside the prediction's 95 % interval" in verdict["message"]
    assert verdict["deviation_interval_pct"] == [pytest.approx(-1.0), pytest.approx(11.0)]
    outside = document(108.0, 100.0, 120.0, 120.0)
    outside["nedc_h"]["interval_g_km"] = [103.0, 113.0]
    verdict = decide(outside, VerdictPolicy())["cycles"]["nedc_h"]
    assert verdict["outcome"] == "not_confirmed" and verdict["declared_in_interval"] is False
    assert "below the prediction's 95 % interval" in verdict["message"]
    # The decision is the regulation's: a confirmed value whose interval misses it stays confirmed.
    confirmed = document(103.0, 100.0, 120.0, 120.0)
    confirmed["nedc_h"]["interval_g_km"] = [101.0, 105.0]
    verdict = decide(confirmed, VerdictPolicy())["cycles"]["nedc_h"]
    assert verdict["outcome"] == "confirmed" and verdict["declared_in_interval"] is False
    assert VerdictPolicy().version == "2026.2"
