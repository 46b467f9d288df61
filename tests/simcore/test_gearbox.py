"""Driveline between wheels and engine: final drive, gearbox speeds, losses and temperature, clutch and converter."""

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from simcore.clutch_tc import (
    LOCKUP_VELOCITY_KMH,
    SlipModel,
    coupling_power_in_kw,
    slip_speed_rpm,
    torque_converter_efficiency,
)
from simcore.final_drive import final_drive_efficiency, final_drive_power_in_kw
from simcore.gearbox import (
    GearboxLossParameters,
    gearbox_loss_kw,
    gearbox_power_in_kw,
    gearbox_speed_in_rpm,
    gearbox_temperature_c,
    speed_velocity_ratios_rpm_per_kmh,
)

LOSSES = GearboxLossParameters()


def test_speed_velocity_ratio_by_hand():
    # 36 km/h = 10 m/s on a 0.3 m radius: 33.33 rad/s = 318.31 rpm at the wheel, × 4 final drive, × gear.
    svr = speed_velocity_ratios_rpm_per_kmh((3.0, 1.0), 4.0, 0.3)
    wheel_rpm = 10.0 / 0.3 * 60.0 / (2.0 * math.pi)
    assert svr[0] == 0.0
    assert 36.0 * svr[1] == pytest.approx(wheel_rpm * 4.0 * 3.0, rel=1e-12)
    assert 36.0 * svr[2] == pytest.approx(1273.2395, rel=1e-7)


def test_gearbox_speed_is_zero_in_neutral():
    svr = speed_velocity_ratios_rpm_per_kmh((3.0, 1.0), 4.0, 0.3)
    speeds = gearbox_speed_in_rpm(np.array([36.0, 36.0, 36.0]), np.array([0, 1, 2]), svr)
    np.testing.assert_allclose(speeds, [0.0, 36.0 * svr[1], 36.0 * svr[2]])


def test_final_drive_by_hand():
    np.testing.assert_allclose(final_drive_power_in_kw(np.array([9.8, -9.8, 0.0])), [10.0, -9.604, 0.0])


def test_gearbox_loss_at_one_point_by_hand():
    power_out_kw, speed_rpm = 20.0, 2000.0
    omega = speed_rpm * 2.0 * math.pi / 60.0
    torque_out = power_out_kw * 1000.0 / omega
    hot_loss = LOSSES.hot_k0_nm + LOSSES.hot_k1_nm_per_krpm * 2.0 + LOSSES.hot_k2 * torque_out
    cold_loss = LOSSES.cold_k0_nm + LOSSES.cold_k1_nm_per_krpm * 2.0 + LOSSES.cold_k2 * torque_out
    hot = gearbox_power_in_kw(np.array([power_out_kw]), np.array([speed_rpm]), np.array([90.0]))[0]
    cold = gearbox_power_in_kw(np.array([power_out_kw]), np.array([speed_rpm]), np.array([20.0]))[0]
    assert hot == pytest.approx((torque_out + hot_loss) * omega / 1000.0, rel=1e-12)
    assert cold == pytest.approx((torque_out + cold_loss) * omega / 1000.0, rel=1e-12)
    # Half way between the cold (40 °C) and hot (80 °C) references the loss is the mean of both.
    middle = gearbox_power_in_kw(np.array([power_out_kw]), np.array([speed_rpm]), np.array([60.0]))[0]
    assert middle == pytest.approx(0.5 * (hot + cold), rel=1e-12)


def operating_grid():
    power = np.linspace(-30.0, 60.0, 19)
    speed = np.linspace(800.0, 4500.0, 12)
    p, n = np.meshgrid(power, speed)
    return p.ravel(), n.ravel()


def test_gearbox_costs_power_driving_and_on_overrun():
    power_out, speed = operating_grid()
    for temperature in (20.0, 60.0, 90.0):
        power_in = gearbox_power_in_kw(power_out, speed, np.full(power_out.size, temperature))
        assert np.all(power_in > power_out)
        driving = power_out > 0.0
        assert np.all(power_in[driving] >= power_out[driving])
        # On overrun less power reaches the engine than the wheels feed back.
        overrun = power_out < 0.0
        assert np.all(np.abs(np.minimum(power_in[overrun], 0.0)) < np.abs(power_out[overrun]))


def test_cold_gearbox_loses_more_than_hot():
    power_out, speed = operating_grid()
    cold = gearbox_power_in_kw(power_out, speed, np.full(power_out.size, 25.0))
    hot = gearbox_power_in_kw(power_out, speed, np.full(power_out.size, 90.0))
    assert np.all(gearbox_loss_kw(cold, power_out) > gearbox_loss_kw(hot, power_out))


def test_nothing_is_transmitted_in_neutral():
    assert gearbox_power_in_kw(np.array([10.0]), np.array([0.0]), np.array([90.0]))[0] == 0.0


def gearbox_temperature_by_loop(loss_kw, initial_c, ambient_c, params, max_c, dt_s=1.0):
    """Explicit Euler of dT/dt = f·P/C − h·(T − T_amb), h = 1/(C·(T_max − T_amb)), without the cap."""
    h = 1.0 / (params.heat_capacity_kj_k * (max_c - ambient_c))
    temperature = initial_c
    series = []
    for loss in loss_kw:
        series.append(temperature)
        temperature += (params.thermal_management_factor * loss / params.heat_capacity_kj_k
                        - h * (temperature - ambient_c)) * dt_s
    return np.array(series)


def test_gearbox_temperature_equals_a_plain_loop_of_its_ode():
    rng = np.random.default_rng(7)
    loss = np.clip(rng.normal(0.4, 0.3, 1800), 0.0, None)  # 0.4 kW mean: settles below the 90 °C cap
    params = GearboxLossParameters(heat_capacity_kj_k=10.0, thermal_management_factor=0.8)
    closed_form = gearbox_temperature_c(loss, 23.0, 23.0, params)
    loop = gearbox_temperature_by_loop(loss, 23.0, 23.0, params, 90.0)
    assert loop.max() < 90.0
    np.testing.assert_allclose(closed_form, loop, rtol=1e-9)
    assert closed_form[-1] > 40.0  # it does warm up


def test_gearbox_temperature_is_to_the_bit_the_first_order_filter_it_replaced():
    """The recurrence was solved by scipy.signal.lfilter; the loop that replaced it rounds each step the
    same way, so the model's results did not change by a bit."""
    rng = np.random.default_rng(30)
    for _ in range(300):
        loss = np.clip(rng.normal(rng.uniform(0.0, 2.0), 0.5, int(rng.integers(1, 2000))), 0.0, None)
        params = GearboxLossParameters(heat_capacity_kj_k=rng.uniform(2.0, 20.0),
                                       thermal_management_factor=rng.uniform(0.5, 1.0))
        initial_c, ambient_c, dt_s = rng.uniform(-10.0, 95.0), rng.uniform(-10.0, 85.0), rng.choice([0.5, 1.0])
        heat = params.thermal_management_factor * loss / params.heat_capacity_kj_k
        decay = 1.0 - 1.0 / (params.heat_capacity_kj_k * (90.0 - ambient_c)) * dt_s
        excess = lfilter([1.0], [1.0, -decay], np.concatenate(([initial_c - ambient_c], heat[:-1] * dt_s)))
        np.testing.assert_array_equal(
            gearbox_temperature_c(loss, initial_c, ambient_c, params, dt_s=dt_s), np.minimum(ambient_c + excess, 90.0)
        )


def test_gearbox_temperature_is_capped_and_settles_where_designed():
    # 1 kW settles exactly at the maximum; 3 kW would exceed it and is held there.
    settled = gearbox_temperature_c(np.full(20000, 1.0), 25.0, 25.0)
    assert settled[-1] == pytest.approx(90.0, abs=0.01)
    hot = gearbox_temperature_c(np.full(5000, 3.0), 25.0, 25.0)
    assert hot.max() == 90.0
    assert np.all(np.diff(hot) >= 0.0)


def test_gearbox_temperature_of_a_hot_start_stays_finite_and_capped():
    # Cell at or just below the maximum (hot-start tests): no division by zero, no overflow.
    for cell_c in (89.8, 90.0, 95.0):
        series = gearbox_temperature_c(np.full(1800, 0.5), min(cell_c, 90.0), cell_c)
        assert np.all(np.isfinite(series)) and series.max() <= 90.0
        assert series[-1] >= min(cell_c, 90.0)


def test_clutch_does_not_slip_and_transmits_power_unchanged():
    clutch = SlipModel(kind="clutch", c0_rpm=50.0, launch_speed_rpm=1100.0)
    velocity, acceleration, power = np.array([5.0, 30.0]), np.array([1.0, 0.5]), np.array([10.0, 20.0])
    assert np.all(slip_speed_rpm(clutch, velocity, acceleration, power, np.array([1, 2])) == 0.0)
    np.testing.assert_array_equal(coupling_power_in_kw(clutch, power, np.array([1200.0, 2000.0]), np.array([1200.0, 2000.0])), power)


def test_torque_converter_slips_below_lockup_and_costs_power():
    converter = SlipModel(kind="torque_converter", c0_rpm=100.0, c_power_rpm_per_kw=5.0, c_accel_rpm_per_ms2=50.0)
    velocity = np.array([0.0, 20.0, LOCKUP_VELOCITY_KMH + 10.0, LOCKUP_VELOCITY_KMH + 10.0])
    acceleration = np.array([0.0, 0.5, 0.1, 0.8])
    power = np.array([0.0, 10.0, 10.0, 10.0])
    slip = slip_speed_rpm(converter, velocity, acceleration, power, np.array([1, 2, 5, 5]))
    # Standstill and a locked cruise: no slip; slipping while slow or accelerating hard: c0 + cP·P + ca·a.
    np.testing.assert_allclose(slip, [0.0, 100.0 + 50.0 + 25.0, 0.0, 100.0 + 50.0 + 40.0])
    gearbox_speed = np.array([1000.0, 1500.0, 2000.0])
    engine_speed = gearbox_speed + np.array([300.0, 300.0, 0.0])  # speed ratios 0.77, 0.83, 1
    power_in = coupling_power_in_kw(converter, np.full(3, 10.0), gearbox_speed, engine_speed)
    assert power_in[0] > power_in[1] > 10.0 and power_in[2] == 10.0


def test_torque_converter_efficiency_is_a_proper_efficiency():
    ratios = np.linspace(0.0, 1.0, 101)
    efficiency = torque_converter_efficiency(ratios)
    assert np.all((efficiency > 0.0) & (efficiency <= 1.0))
    # Torque multiplication: efficiency above the speed ratio while slipping.
    slipping = (ratios > 0.05) & (ratios < 0.87)
    assert np.all(efficiency[slipping] > ratios[slipping])


def test_a_coupled_converter_loses_its_slip_power():
    """Above the coupling point the torque passes unchanged: efficiency = speed ratio, continuous at the
    coupling point, 1 only when locked."""
    coupled = np.array([0.87, 0.9, 0.95, 0.99, 1.0])
    np.testing.assert_allclose(torque_converter_efficiency(coupled), coupled)
    below, above = torque_converter_efficiency(np.array([0.87 - 1e-9, 0.87]))
    assert below == pytest.approx(above, abs=1e-6)


def test_four_driven_wheels_lose_two_points_more_than_two():
    assert final_drive_efficiency(2) == pytest.approx(0.98)
    assert final_drive_efficiency(4) == pytest.approx(0.96)
    with pytest.raises(ValueError, match="n_wheel_drive=3 must be 2 or 4"):
        final_drive_efficiency(3)
