"""Alternator and battery: SOC integration and alternator power by hand."""

import numpy as np
import pytest

from simcore.electrics import (
    ElectricsModel,
    alternator_delivered_current_a,
    alternator_power_kw,
    state_of_charge_step_pct,
)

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
