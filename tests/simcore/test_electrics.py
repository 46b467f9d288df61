"""Alternator and battery: SOC integration and alternator power by hand, the state-of-charge strategy and its
calibration."""

import numpy as np
import pytest

from simcore.calibrate.electrics import calibrate_electrics
from simcore.electrics import (
    WLTP_INITIAL_SOC_PCT,
    ElectricsModel,
    alternator_delivered_current_a,
    alternator_power_kw,
    charging,
    state_of_charge_step_pct,
)
from simcore.types import Electrics

MODEL = ElectricsModel(
    load_current_a=25.0,
    running_current_a=32.0,
    recuperation_current_a=60.0,
    alternator_voltage_v=14.0,
    alternator_efficiency=0.7,
    battery_capacity_ah=36.0,
    has_energy_recuperation=True,
)


def integrate_soc(soc_pct, current_a, seconds, capacity_ah):
    for _ in range(seconds):
        soc_pct = state_of_charge_step_pct(soc_pct, current_a, capacity_ah)
    return soc_pct


def test_one_amp_hour_into_a_36_ah_battery_is_2_78_percent():
    assert integrate_soc(50.0, 1.0, 3600, 36.0) == pytest.approx(50.0 + 100.0 / 36.0, rel=1e-9)
    assert integrate_soc(50.0, -2.0, 1800, 36.0) == pytest.approx(50.0 - 100.0 / 36.0, rel=1e-9)
    # 10 A for 90 s in a 70 Ah battery: 0.25 Ah = 0.357 %.
    assert state_of_charge_step_pct(80.0, 10.0, 70.0, dt_s=90.0) == pytest.approx(80.0 + 25.0 / 70.0)


def test_state_of_charge_stays_within_0_and_100_percent():
    assert integrate_soc(99.9, 50.0, 600, 36.0) == 100.0
    assert integrate_soc(0.1, -50.0, 600, 36.0) == 0.0


def test_alternator_current_in_each_state():
    assert alternator_delivered_current_a(MODEL, engine_on=False, braking=True, battery_full=False) == 0.0
    assert alternator_delivered_current_a(MODEL, engine_on=True, braking=True, battery_full=False) == 60.0
    assert alternator_delivered_current_a(MODEL, engine_on=True, braking=False, battery_full=False) == 32.0
    # A full battery takes no charge: the alternator covers the load only.
    assert alternator_delivered_current_a(MODEL, engine_on=True, braking=False, battery_full=True) == 25.0
    no_recuperation = ElectricsModel(**{**MODEL.__dict__, "has_energy_recuperation": False})
    assert alternator_delivered_current_a(no_recuperation, engine_on=True, braking=True, battery_full=False) == 32.0


def test_alternator_power_by_hand():
    # 30 A · 14 V = 420 W electric; at 70 % efficiency 600 W mechanical.
    np.testing.assert_allclose(alternator_power_kw(np.array([30.0, 0.0]), MODEL), [0.6, 0.0])


STRATEGY = ElectricsModel(**{**MODEL.__dict__, "running_current_a": 0.0, "charging_current_a": 40.0,
                             "charge_from_soc_pct": 86.0, "charge_to_soc_pct": 88.0})


def test_the_state_of_charge_strategy_charges_below_one_level_until_it_rises_above_the_other():
    assert not charging(STRATEGY, 87.0, was_charging=False) and charging(STRATEGY, 85.9, was_charging=False)
    assert charging(STRATEGY, 87.9, was_charging=True) and not charging(STRATEGY, 88.0, was_charging=True)
    assert not charging(MODEL, 10.0, was_charging=True)  # no strategy: the running current at every SOC
    on = dict(engine_on=True, braking=False, battery_full=False)
    assert alternator_delivered_current_a(STRATEGY, **on) == 0.0
    assert alternator_delivered_current_a(STRATEGY, **on, is_charging=True) == 40.0


def measured_test(model: ElectricsModel, seconds: int = 1800, braking_every_s: int = 20):
    """Currents of a test driven by ``model`` from the WLTP's initial SOC (CO2MPAS signs), and the braking seconds."""
    braking = (np.arange(seconds) % braking_every_s) == 0
    soc, is_charging, delivered = WLTP_INITIAL_SOC_PCT, False, []
    for brake in braking:
        is_charging = charging(model, soc, is_charging)
        current = alternator_delivered_current_a(model, True, bool(brake), soc >= 100.0, is_charging)
        soc = state_of_charge_step_pct(soc, current - model.load_current_a, model.battery_capacity_ah)
        delivered.append(current)
    delivered = np.asarray(delivered)
    return -delivered, delivered - model.load_current_a, braking


SPEC = Electrics(alternator_nominal_voltage_v=14.0, alternator_nominal_power_kw=2.0, battery_capacity_ah=36.0,
                 alternator_efficiency=0.7, has_energy_recuperation=True)


def test_the_calibration_reads_the_strategy_off_a_test_that_shows_it():
    alternator, battery, braking = measured_test(STRATEGY)
    fitted, _ = calibrate_electrics(SPEC, alternator, battery, np.ones(alternator.size, dtype=bool), braking)
    assert fitted.charging_current_a == pytest.approx(40.0) and fitted.running_current_a == pytest.approx(0.0)
    assert fitted.charge_from_soc_pct == pytest.approx(86.0, abs=0.3)
    assert fitted.charge_to_soc_pct == pytest.approx(88.0, abs=0.3)
    # The same box predicted from a full battery (the NEDC's 99 %) lets the battery carry the load.
    assert alternator_delivered_current_a(fitted, True, False, False, charging(fitted, 99.0, False)) == 0.0


def test_a_test_charging_at_one_level_or_without_regard_to_the_charge_has_no_strategy():
    alternator, battery, braking = measured_test(MODEL)
    on = np.ones(alternator.size, dtype=bool)
    fitted, _ = calibrate_electrics(SPEC, alternator, battery, on, braking)
    assert fitted.charging_current_a is None and fitted.running_current_a == pytest.approx(32.0)
    # Two levels that alternate by the minute, whatever the charge: the SOC does not tell them apart.
    by_the_minute = np.where((np.arange(alternator.size) // 60) % 2 == 0, 0.0, -40.0)
    fitted, _ = calibrate_electrics(SPEC, by_the_minute, -by_the_minute - 25.0, on, braking)
    assert fitted.charging_current_a is None
