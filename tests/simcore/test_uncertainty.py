"""The structural part of an interval: the calibration's state and the terms it adds; two map shapes weighed into one
prediction."""

from __future__ import annotations

import numpy as np
import pytest

from simcore.types import CalibrationReport, CalibrationState, CycleResult, CycleUncertainty, FitQuality
from simcore.uncertainty import (
    GEARBOX_WITHOUT_TRUTH,
    Z_95,
    calibration_state,
    shape_mixture,
    structural_error,
)


def _report(parameters=None, passed=True, load_signal_used=True, load_signal_note="") -> CalibrationReport:
    quality = (FitQuality("co2_params", "max |phase error| [%]", 0.5, 1.0, passed),)
    return CalibrationReport("wltp_h", parameters or {}, quality, {}, load_signal_used=load_signal_used,
                             load_signal_note=load_signal_note)


def test_the_calibration_state_follows_the_report():
    held = calibration_state(_report(), "manual")
    assert held == CalibrationState("manual", shape_terms_at_priors=True) and held.flags == ("shape_terms_at_priors",)
    informed = {"co2_b_identification": 0.9, "co2_c_identification": 0.3, "co2_a_identification": 0.1}
    assert not calibration_state(_report(informed), "manual").shape_terms_at_priors
    uninformed = {"co2_b_identification": 0.9, "co2_c_identification": 1.2}
    assert calibration_state(_report(uninformed), "manual").shape_terms_at_priors
    assert calibration_state(_report(informed, passed=False, load_signal_used=False, load_signal_note="its idle is off"),
                             "cvt").flags == ("quality_check_failed", "load_signal_left_out")
    # a test without the column has no signal to leave out
    assert calibration_state(_report(load_signal_used=False), "manual").flags == ("shape_terms_at_priors",)


def test_each_state_with_a_term_widens_the_structural_error_in_variance():
    table = {"combined": {"manual": 1.0, "automatic": 2.0, "quality_check_failed": 3.0, "shape_terms_at_priors": 0.0}}
    assert structural_error(CalibrationState("manual"), table).pct == {"combined": 1.0}
    failed = structural_error(CalibrationState("manual", shape_terms_at_priors=True, quality_check_failed=True), table)
    assert failed.pct["combined"] == pytest.approx(np.hypot(1.0, 3.0))
    assert failed.widened_by == ("quality_check_failed",)  # a state estimated at zero widens nothing
    # a state the table has no term for (too few values) adds nothing; a gearbox type without one takes the largest
    no_signal = structural_error(CalibrationState("cvt", load_signal_left_out=True), table)
    assert no_signal.pct["combined"] == 2.0 and no_signal.widened_by == (GEARBOX_WITHOUT_TRUTH,)


def test_a_calibration_that_failed_a_check_is_widened_in_every_phase_by_the_shipped_term():
    from simcore.uncertainty import STRUCTURAL_ERROR_PCT

    for gearbox in ("manual", "automatic"):
        clean = structural_error(CalibrationState(gearbox))
        failed = structural_error(CalibrationState(gearbox, quality_check_failed=True))
        assert failed.widened_by == ("quality_check_failed",)
        for phase, pct in failed.pct.items():
            term = STRUCTURAL_ERROR_PCT[phase]["quality_check_failed"]
            assert term > 2.0
            assert pct == pytest.approx(np.hypot(clean.pct[phase], term))


def _predicted(co2_g_km: float, udc_g_km: float, sigma_g_km: float, shares: dict[str, float]) -> CycleResult:
    def uncertainty(value: float, phases: dict) -> CycleUncertainty:
        return CycleUncertainty((value - Z_95 * sigma_g_km, value + Z_95 * sigma_g_km), sigma_g_km, shares, 0.5 * sigma_g_km,
                                phases=phases)

    times = np.arange(5.0)
    return CycleResult("nedc_h", co2_g_km, {"udc": udc_g_km}, 1.0, {"times_s": times, "co2_g_s": np.full(5, co2_g_km)},
                       fuel_l_100km=co2_g_km / 25.0,
                       uncertainty=uncertainty(co2_g_km, {"udc": uncertainty(udc_g_km, {})}))


def test_two_map_shapes_are_weighed_into_one_prediction():
    blended = _predicted(150.0, 190.0, 2.0, {"co2_parameters": 0.25, "structural": 0.75})
    official = _predicted(140.0, 180.0, 4.0, {"co2_parameters": 0.5, "structural": 0.5})
    mixed = shape_mixture([(0.75, blended), (0.25, official)])
    assert mixed.co2_g_km == pytest.approx(147.5) and mixed.phases_g_km["udc"] == pytest.approx(187.5)
    assert mixed.fuel_l_100km == pytest.approx(147.5 / 25.0)
    np.testing.assert_allclose(mixed.series["co2_g_s"], 147.5)
    variance = 0.75 * 4.0 + 0.25 * 16.0
    assert mixed.uncertainty.sigma_g_km == pytest.approx(np.sqrt(variance))
    assert mixed.uncertainty.interval_g_km == pytest.approx((147.5 - Z_95 * np.sqrt(variance), 147.5 + Z_95 * np.sqrt(variance)))
    assert mixed.uncertainty.variance_shares == pytest.approx({"co2_parameters": (0.75 + 2.0) / 7.0, "structural": (2.25 + 2.0) / 7.0})
    assert mixed.uncertainty.phases["udc"].interval_g_km[0] == pytest.approx(187.5 - Z_95 * np.sqrt(variance))
    assert shape_mixture([(1.0, official)]) is official
