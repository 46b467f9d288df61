"""Engine speed, idle, full load, auxiliaries and inertia against hand calculations."""

import math

import numpy as np
import pytest

from simcore.engine import (
    IdleModel,
    auxiliary_power_kw,
    brake_mean_effective_pressure_bar,
    coupled_engine_speed_rpm,
    engine_inertia_power_kw,
    engine_speed_rpm,
    full_load_curve,
    full_load_power_kw,
    mean_piston_speed_ms,
)


def test_cold_idle_raise():
    idle = IdleModel(hot_idle_rpm=800.0, cold_limit_c=45.0, cold_raise_rpm_per_k=4.0)
    np.testing.assert_allclose(idle.idle_speed_rpm(np.array([20.0, 45.0, 90.0])), [900.0, 800.0, 800.0])


def test_full_load_curve_reaches_rated_power_at_rated_speed():
    for ignition in ("positive", "compression"):
        curve = full_load_curve(ignition, 85.0, 3750.0)
        assert full_load_power_kw(np.array([3750.0]), curve)[0] == pytest.approx(85.0)
        assert np.max(curve[1]) == pytest.approx(85.0)
    declared = full_load_curve("compression", 85.0, 3750.0, (1000.0, 2000.0, 4000.0), (20.0, 60.0, 85.0))
    np.testing.assert_allclose(full_load_power_kw(np.array([1500.0, 500.0, 5000.0]), declared), [40.0, 20.0, 85.0])


def test_engine_speed_follows_the_gearbox_but_never_drops_below_idle():
    gearbox = np.array([2000.0, 500.0, 2000.0, 300.0])
    disengaged = np.array([False, False, True, False])
    launching = np.array([False, False, False, True])
    coupled = coupled_engine_speed_rpm(gearbox, 0.0, launching, launch_speed_rpm=1100.0)
    np.testing.assert_allclose(coupled, [2000.0, 500.0, 2000.0, 1100.0])
    speed = engine_speed_rpm(coupled, np.full(4, 800.0), disengaged)
    np.testing.assert_allclose(speed, [2000.0, 800.0, 800.0, 1100.0])
    with_slip = coupled_engine_speed_rpm(np.array([1500.0]), np.array([120.0]))
    np.testing.assert_allclose(engine_speed_rpm(with_slip, np.array([800.0]), np.array([False])), [1620.0])


def test_auxiliary_power_by_hand():
    # 1.5 l: 0.175·1.5 + 0.2021 = 0.4646 N·m at 2000 rpm = 209.44 rad/s → 97.3 W, + 21.3 W.
    torque_nm = 0.175 * 1.5 + 0.2021
    expected_kw = torque_nm * 2000.0 * 2.0 * math.pi / 60.0 / 1000.0 + 0.0213
    np.testing.assert_allclose(auxiliary_power_kw(np.array([2000.0, 0.0]), 1500.0), [expected_kw, 0.0])


def test_piston_speed_and_bmep_by_hand():
    # Stroke 84 mm, 3000 rpm: 2 strokes per revolution, 0.168 m · 50 rev/s = 8.4 m/s.
    assert mean_piston_speed_ms(np.array([3000.0]), 84.0)[0] == pytest.approx(8.4)
    # 30 kW at 2000 rpm in 1.5 l: W per cycle = 30 kW / (2000/120 cycles/s) = 1800 J; / 1.5e-3 m³ = 12 bar.
    bmep = brake_mean_effective_pressure_bar(np.array([30.0, 5.0]), np.array([2000.0, 0.0]), 1500.0)
    np.testing.assert_allclose(bmep, [12.0, 0.0])


def test_engine_inertia_power():
    times = np.arange(0.0, 10.0)
    assert np.all(engine_inertia_power_kw(np.full(10, 2000.0), times, 1500.0) == 0.0)
    # 100 rpm/s ramp: I = 0.05 kg·m²/l · 1.5 l, P = I·ω·dω/dt.
    speed = 1000.0 + 100.0 * times
    omega = speed * 2.0 * math.pi / 60.0
    expected_kw = 0.075 * omega * (100.0 * 2.0 * math.pi / 60.0) / 1000.0
    np.testing.assert_allclose(engine_inertia_power_kw(speed, times, 1500.0), expected_kw, rtol=1e-12)
