"""The intervals of a correlation of a real input: one per NEDC phase beside the combined value's, each with
its own structural term, carried into the result document; Ki applied to them as to the values."""

from __future__ import annotations

from dataclasses import replace

import pytest
from helpers.shared_data import SHARED_DATA

from app.correlation import run_correlation
from app.inputs import demo_path, load_input_path
from simcore.correlate import correlate
from simcore.uncertainty import STRUCTURAL_ERROR_PCT, Z_95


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


def test_the_document_carries_each_phases_interval_and_what_widened_them():
    validated = load_input_path(demo_path(), mode="declaration")
    result, document = correlate(validated.to_simcore()), run_correlation(validated)
    assert document["schema"] == "co2ta.result/4"
    for cycle in ("nedc_h", "nedc_l"):
        uncertainty = getattr(result, cycle).uncertainty
        assert document[cycle]["phase_intervals_g_km"] == {
            phase: pytest.approx(list(u.interval_g_km), rel=1e-12) for phase, u in uncertainty.phases.items()}
        assert document[cycle]["phase_sigmas_g_km"] == {
            phase: pytest.approx(u.sigma_g_km, rel=1e-12) for phase, u in uncertainty.phases.items()}
        assert document[cycle]["interval_widened_by"] == list(uncertainty.widened_by)
    assert "phase_intervals_g_km" not in document["wltp_h"]


def test_a_cvt_no_truth_stands_behind_takes_the_largest_gearbox_term_and_says_so():
    cvt_case = SHARED_DATA / "co2mpas-physics-cases" / "jrc-demo-9" / "case.xlsx"
    validated = load_input_path(cvt_case, mode="declaration")
    assert validated.case.drivetrain.gearbox_type == "cvt"
    result, document = correlate(validated.to_simcore()), run_correlation(validated)
    assert "gearbox_without_truth" in document["nedc_h"]["interval_widened_by"]
    nedc = result.nedc_h
    for phase, uncertainty in (("combined", nedc.uncertainty), *nedc.uncertainty.phases.items()):
        value = nedc.co2_g_km if phase == "combined" else nedc.phases_g_km[phase]
        largest = max(STRUCTURAL_ERROR_PCT[phase][gearbox] for gearbox in ("manual", "automatic"))
        assert uncertainty.structural_sigma_g_km >= largest / 100 * value * (1 - 1e-12)
