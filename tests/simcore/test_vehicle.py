"""Longitudinal dynamics against hand calculations and energy conservation."""

import math

import numpy as np
import pytest

from simcore import cycles, vehicle
from simcore.types import RoadLoad

ROAD_LOAD = RoadLoad(test_mass_kg=1500.0, f0_n=100.0, f1_n_per_kmh=0.5, f2_n_per_kmh2=0.03, n_dyno_axes=1)


def with_changes(road_load: RoadLoad, **changes) -> RoadLoad:
    return RoadLoad(**{**road_load.__dict__, **changes})


def cycle_power_kw(cycle: cycles.Cycle, road_load: RoadLoad) -> np.ndarray:
    acceleration = vehicle.acceleration_ms2(cycle.times_s, cycle.velocity_kmh)
    return vehicle.motive_power_kw(cycle.velocity_kmh, acceleration, road_load)


def trapezoid_kj(times_s, power_kw) -> float:
    total = 0.0
    for i in range(1, len(times_s)):
        total += 0.5 * (power_kw[i] + power_kw[i - 1]) * (times_s[i] - times_s[i - 1])
    return total


def test_acceleration_of_a_constant_ramp_and_standstill():
    times = np.arange(0.0, 21.0)
    velocity = np.concatenate([np.zeros(5), 3.6 * 0.8 * np.arange(1.0, 11.0), np.full(6, 28.8)])
    acceleration = vehicle.acceleration_ms2(times, velocity)
    np.testing.assert_allclose(acceleration[6:14], 0.8)
    assert np.all(acceleration[:4] == 0.0) and np.all(acceleration[-4:] == 0.0)


def test_acceleration_with_uneven_time_steps():
    times = np.array([0.0, 0.5, 2.0, 2.5, 4.0])
    velocity = 3.6 * 1.5 * times  # 1.5 m/s² throughout
    np.testing.assert_allclose(vehicle.acceleration_ms2(times, velocity), 1.5)


def test_acceleration_is_zero_where_the_car_stands_on_a_real_cycle():
    cycle = cycles.wltc("3b")
    acceleration = vehicle.acceleration_ms2(cycle.times_s, cycle.velocity_kmh)
    v = cycle.velocity_kmh
    standing = (v == 0) & (np.roll(v, 1) == 0) & (np.roll(v, -1) == 0)
    assert standing.sum() > 100 and np.all(acceleration[standing] == 0.0)


@pytest.mark.parametrize(
    ("times", "velocity", "message"),
    [
        ([0.0, 1.0], [0.0], "shape"),
        ([0.0, 1.0, 1.0], [0.0, 1.0, 2.0], "increasing"),
        ([0.0], [0.0], "2 samples"),
    ],
)
def test_acceleration_rejects_bad_input(times, velocity, message):
    with pytest.raises(ValueError, match=message):
        vehicle.acceleration_ms2(np.array(times), np.array(velocity))


def test_inertial_factor_is_1_5_percent_per_dyno_axis():
    assert [vehicle.inertial_factor(n) for n in (0, 1, 2)] == pytest.approx([0.0, 0.015, 0.03])
    with pytest.raises(ValueError, match="n_dyno_axes=-1"):
        vehicle.inertial_factor(-1)
    with pytest.raises(ValueError, match="n_dyno_axes=1.5"):
        vehicle.inertial_factor(1.5)


def test_motive_force_and_power_at_a_hand_computed_point():
    # 100 km/h, 0.5 m/s²: 100 + 0.5·100 + 0.03·100² + 1500·1.015·0.5 = 1211.25 N; ·100/3.6 W = 33.646 kW.
    force = vehicle.motive_force_n(np.array([100.0]), np.array([0.5]), ROAD_LOAD)
    power = vehicle.motive_power_kw(np.array([100.0]), np.array([0.5]), ROAD_LOAD)
    assert force[0] == pytest.approx(1211.25)
    assert power[0] == pytest.approx(1211.25 * 100 / 3.6 / 1000)


def test_slope_adds_weight_component_and_tilts_rolling_resistance():
    slope = math.atan(0.05)  # 5 % grade
    force = vehicle.road_load_force_n(np.array([50.0]), ROAD_LOAD, slope)
    expected = 100 * math.cos(slope) + 0.5 * 50 + 0.03 * 2500 + 1500 * 9.81 * math.sin(slope)
    assert force[0] == pytest.approx(expected)
    slopes = np.array([0.0, slope])
    np.testing.assert_allclose(
        vehicle.road_load_force_n(np.array([50.0, 50.0]), ROAD_LOAD, slopes), [200.0, expected]
    )


def test_rolling_resistance_only_while_moving():
    np.testing.assert_allclose(
        vehicle.road_load_force_n(np.array([0.0, 0.1]), ROAD_LOAD), [0.0, 100.0 + 0.05 + 0.0003]
    )


@pytest.mark.parametrize("cycle", [cycles.nedc("manual"), cycles.wltc("3b")], ids=["NEDC", "WLTC"])
def test_zero_power_at_standstill(cycle):
    steep = with_changes(ROAD_LOAD, f0_n=300.0)
    acceleration = vehicle.acceleration_ms2(cycle.times_s, cycle.velocity_kmh)
    power = vehicle.motive_power_kw(cycle.velocity_kmh, acceleration, steep, slope_rad=0.1)
    standing = cycle.velocity_kmh == 0
    assert standing.any() and np.all(power[standing] == 0.0)
    assert np.all(power[~standing] != 0.0)


@pytest.mark.parametrize(
    "cycle", [cycles.nedc("manual"), cycles.wltc("3b"), cycles.wltc("1")], ids=["NEDC", "WLTC3b", "WLTC1"]
)
@pytest.mark.parametrize("n_dyno_axes", [1, 2])
def test_motive_energy_over_a_cycle_equals_the_road_load_work(cycle, n_dyno_axes):
    # The car starts and ends at rest, so the kinetic energy returns to zero and all the work at
    # the wheels goes into the road load  f0 + f1·v + f2·v² (while moving).
    road_load = with_changes(ROAD_LOAD, n_dyno_axes=n_dyno_axes)
    v = cycle.velocity_kmh
    road_load_power_kw = [
        ((100.0 if speed > 0 else 0.0) + 0.5 * speed + 0.03 * speed * speed) * speed / 3.6 / 1000
        for speed in v
    ]
    expected_kj = trapezoid_kj(cycle.times_s, road_load_power_kw)
    assert trapezoid_kj(cycle.times_s, cycle_power_kw(cycle, road_load)) == pytest.approx(
        expected_kj, rel=1e-9
    )


def test_motive_energy_of_a_launch_adds_the_kinetic_energy():
    times = np.arange(0.0, 301.0)
    velocity = np.minimum(times * 0.5, 100.0)  # 0.5 km/h per s up to 100 km/h, then hold
    acceleration = vehicle.acceleration_ms2(times, velocity)
    power = vehicle.motive_power_kw(velocity, acceleration, ROAD_LOAD)
    road_load_kj = trapezoid_kj(
        times, [(100.0 * (s > 0) + 0.5 * s + 0.03 * s * s) * s / 3600 for s in velocity]
    )
    kinetic_kj = 0.5 * 1500 * 1.015 * (100 / 3.6) ** 2 / 1000
    assert trapezoid_kj(times, power) == pytest.approx(road_load_kj + kinetic_kj, rel=1e-3)


def test_power_rises_with_mass_and_f0():
    cycle = cycles.wltc("3b")
    base = cycle_power_kw(cycle, ROAD_LOAD)
    heavier = cycle_power_kw(cycle, with_changes(ROAD_LOAD, test_mass_kg=1800.0))
    more_rolling = cycle_power_kw(cycle, with_changes(ROAD_LOAD, f0_n=150.0))
    positive_kj = [trapezoid_kj(cycle.times_s, np.maximum(p, 0.0)) for p in (base, heavier, more_rolling)]
    assert positive_kj[1] > positive_kj[0] and positive_kj[2] > positive_kj[0]
    moving = cycle.velocity_kmh > 0
    assert np.all(more_rolling[moving] > base[moving])
