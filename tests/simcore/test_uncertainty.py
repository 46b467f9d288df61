"""The intervals of a predicted cycle: per phase, and widened by the calibration's state."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from app.inputs import demo_path, load_input_path
from simcore.correlate import correlate
from simcore.types import CalibrationReport, CalibrationState, FitQuality
from simcore.uncertainty import (
    GEARBOX_WITHOUT_TRUTH,
    STRUCTURAL_ERROR_PCT,
    Z_95,
    calibration_state,
    structural_error,
)


def _report(parameters=None, passed=True, load_signal_used=True) -> CalibrationReport:
    quality = (FitQuality("co2_params", "max |phase error| [%]", 0.5, 1.0, passed),)
    return CalibrationReport("wltp_h", parameters or {}, quality, {}, load_signal_used=load_signal_used)


def test_the_calibration_state_follows_the_report():
    held = calibration_state(_report(), "manual")
    assert held == CalibrationState("manual", shape_terms_at_priors=True) and held.flags == ("shape_terms_at_priors",)
    informed = {"co2_b_identification": 0.9, "co2_c_identification": 0.3, "co2_a_identification": 0.1}
    assert not calibration_state(_report(informed), "manual").shape_terms_at_priors
    uninformed = {"co2_b_identification": 0.9, "co2_c_identification": 1.2}
    assert calibration_state(_report(uninformed), "manual").shape_terms_at_priors
    assert calibration_state(_report(informed, passed=False, load_signal_used=False), "cvt").flags == (
        "quality_check_failed", "load_signal_left_out")


def test_each_state_with_a_term_widens_the_structural_error_in_variance():
    table = {"combined": {"manual": 1.0, "automatic": 2.0, "quality_check_failed": 3.0, "shape_terms_at_priors": 0.0}}
    assert structural_error(CalibrationState("manual"), table).pct == {"combined": 1.0}
    failed = structural_error(CalibrationState("manual", shape_terms_at_priors=True, quality_check_failed=True), table)
    assert failed.pct["combined"] == pytest.approx(np.hypot(1.0, 3.0))
    assert failed.widened_by == ("quality_check_failed",)  # a state estimated at zero widens nothing
    # a state the table has no term for (too few values) adds nothing; a gearbox type without one takes the largest
    no_signal = structural_error(CalibrationState("cvt", load_signal_left_out=True), table)
    assert no_signal.pct["combined"] == 2.0 and no_signal.widened_by == (GEARBOX_WITHOUT_TRUTH,)


@pytest.fixture(scope="module")
def demo_case():
    return load_input_path(demo_path(), mode="declaration").to_simcore()


def test_each_nedc_phase_has_its_own_interval_with_its_own_structural_term(demo_case):
    result = correlate(demo_case)
    gearbox = demo_case.vehicle.drivetrain.gearbox_type
    for cycle in (result.nedc_h, result.nedc_l):
        uncertainty = cycle.uncertainty
        assert set(uncertainty.phases) == {"udc", "eudc"}
        assert uncertainty.calibration_state.gearbox_type == gearbox
        for phase, phase_uncertainty in uncertainty.phases.items():
            value = cycle.phases_g_km[phase]
            low, high = phase_uncertainty.interval_g_km
            assert (low + high) / 2 == pytest.approx(value) and high - low == pytest.approx(2 * Z_95 * phase_uncertainty.sigma_g_km)
            assert phase_uncertainty.structural_sigma_g_km == pytest.approx(STRUCTURAL_ERROR_PCT[phase][gearbox] / 100 * value)
            assert sum(phase_uncertainty.variance_shares.values()) == pytest.approx(1.0)
        # the urban part, with the cold start, is less sure than the whole cycle
        assert uncertainty.phases["udc"].sigma_g_km / cycle.phases_g_km["udc"] > uncertainty.sigma_g_km / cycle.co2_g_km
    assert result.wltp_h.uncertainty.phases == {} and result.wltp_h.uncertainty.calibration_state is None


def test_ki_scales_the_phases_intervals_as_it_scales_their_values(demo_case):
    plain, scaled = correlate(demo_case), correlate(replace(demo_case, ki_multiplicative=1.05, ki_additive_g_km=2.0))
    for phase, uncertainty in plain.nedc_h.uncertainty.phases.items():
        corrected = scaled.nedc_h.uncertainty.phases[phase]
        assert corrected.interval_g_km == pytest.approx(tuple(v * 1.05 + 2.0 for v in uncertainty.interval_g_km))
        assert corrected.sigma_g_km == pytest.approx(uncertainty.sigma_g_km * 1.05)
