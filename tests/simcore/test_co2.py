"""The extended Willans fuel map against hand calculations in SI units."""

import math
from dataclasses import replace

import numpy as np
import pytest

from simcore.co2 import (
    MAP_PARAMETERS,
    CO2Parameters,
    EngineMapContext,
    co2_rate_g_s,
    fuel_consumption_l_100km,
    fuel_mean_effective_pressure_bar,
    fuel_rate_and_gradient_at_points_g_s,
    fuel_rate_at_points_g_s,
    fuel_rate_g_s,
    operating_points,
    temperature_factor,
    temperature_ratio,
)
from simcore.types import Technologies

CAPACITY_CC = 1500.0
STROKE_MM = 80.0
LHV_KJ_KG = 43000.0
CO2_PER_FUEL = 3.16
TRG_C = 90.0

# Efficiency 0.4, friction 1.5 bar, no speed or load dependence.
SIMPLE = CO2Parameters(a=0.4, b=0.0, c=0.0, a2=0.0, l=-1.5, l2=0.0, t=2.0, trg_c=TRG_C)
# A full set with curvature terms (diesel-like).
FULL = CO2Parameters(a=0.39, b=0.0286, c=-0.00196, a2=-0.0012, l=-1.55, l2=-0.0076, t=2.5, trg_c=TRG_C)


NO_TECHNOLOGIES = Technologies()


def context(
    technologies: Technologies = NO_TECHNOLOGIES, ignition_type: str = "compression", idle_fuel_g_s: float | None = None
) -> EngineMapContext:
    return EngineMapContext(
        capacity_cc=CAPACITY_CC,
        stroke_mm=STROKE_MM,
        lower_heating_value_kj_kg=LHV_KJ_KG,
        co2_per_fuel_g_per_g=CO2_PER_FUEL,
        max_bmep_bar=20.0,
        max_piston_speed_ms=12.0,
        ignition_type=ignition_type,
        technologies=technologies,
        idle_speed_rpm=800.0,
        idle_fuel_g_s=idle_fuel_g_s,
    )


def fuel_at(power_kw, speed_rpm, coolant_c=TRG_C, params=SIMPLE, ctx=None) -> float:
    ctx = ctx or context()
    return float(fuel_rate_g_s(np.array([power_kw]), np.array([speed_rpm]), np.array([coolant_c]), params, ctx)[0])


def bmep_bar_by_hand(power_kw: float, speed_rpm: float) -> float:
    # Four-stroke: one power stroke per two revolutions, bmep = P / (V · n / 2).
    volume_m3 = CAPACITY_CC * 1e-6
    cycles_per_s = speed_rpm / 60.0 / 2.0
    return power_kw * 1000.0 / (volume_m3 * cycles_per_s) / 1e5


def test_willans_fuel_at_a_hand_computed_operating_point():
    power_kw, speed_rpm = 20.0, 2000.0
    bmep = bmep_bar_by_hand(power_kw, speed_rpm)  # 8 bar
    piston_speed = 2.0 * STROKE_MM / 1000.0 * speed_rpm / 60.0  # 5.33 m/s (a b=c=0 map ignores it)
    assert bmep == pytest.approx(8.0)
    assert piston_speed == pytest.approx(16.0 / 3.0)
    fmep = (bmep - SIMPLE.l) / SIMPLE.a  # θ = 1: bmep = a·fmep + l
    fuel_power_kw = fmep * 1e5 * CAPACITY_CC * 1e-6 * speed_rpm / 120.0 / 1000.0
    expected_fuel_g_s = fuel_power_kw / LHV_KJ_KG * 1000.0
    assert fmep == pytest.approx(23.75)
    assert expected_fuel_g_s == pytest.approx(1.38081, rel=1e-5)
    assert fuel_at(power_kw, speed_rpm) == pytest.approx(expected_fuel_g_s, rel=1e-12)
    # Brake efficiency = P / fuel power = 20 / 59.375.
    assert power_kw / (fuel_at(power_kw, speed_rpm) * LHV_KJ_KG / 1000.0) == pytest.approx(20.0 / 59.375)


@pytest.mark.parametrize("coolant_c", [20.0, 60.0, 90.0])
@pytest.mark.parametrize("power_kw,speed_rpm", [(2.0, 1000.0), (15.0, 1800.0), (45.0, 2600.0), (70.0, 3800.0)])
def test_fmep_solves_the_quadratic_willans_equation(power_kw, speed_rpm, coolant_c):
    bmep = bmep_bar_by_hand(power_kw, speed_rpm)
    n = 2.0 * STROKE_MM / 1000.0 * speed_rpm / 60.0
    theta = min((coolant_c + 273.0) / (TRG_C + 273.0), 1.0)
    friction_factor = theta ** (-FULL.t)
    fmep = float(fuel_mean_effective_pressure_bar(np.array([bmep]), np.array([n]), np.array([friction_factor]), FULL)[0])
    substituted = (
        (FULL.a + FULL.b * n + FULL.c * n * n) * fmep
        + (FULL.a2 + FULL.b2 * n) * fmep**2
        + (FULL.l + FULL.l2 * n * n) * friction_factor
    )
    assert substituted == pytest.approx(bmep, rel=1e-10, abs=1e-12)
    # The physical root: fuel energy exceeds the brake work.
    assert fmep > bmep


def test_temperature_factor_by_hand():
    factor = temperature_factor(np.array([20.0, 90.0, 110.0]), FULL)
    np.testing.assert_allclose(factor, [(293.0 / 363.0) ** -2.5, 1.0, 1.0])


def test_cold_engine_burns_more_than_hot():
    hot = fuel_at(10.0, 1500.0, coolant_c=90.0)
    cold = fuel_at(10.0, 1500.0, coolant_c=25.0)
    assert cold > hot
    # b = c = a2 = 0: fmep = (bmep − l·θ^−t) / a, the extra fuel is friction only.
    bmep = bmep_bar_by_hand(10.0, 1500.0)
    ratio = (bmep - SIMPLE.l * (298.0 / 363.0) ** -SIMPLE.t) / (bmep - SIMPLE.l)
    assert cold / hot == pytest.approx(ratio, rel=1e-12)
    # No temperature exponent, no cold penalty.
    flat = CO2Parameters(**{**SIMPLE.__dict__, "t": 0.0})
    assert fuel_at(10.0, 1500.0, 25.0, flat) == pytest.approx(fuel_at(10.0, 1500.0, 90.0, flat))


def test_no_fuel_below_the_motoring_drag_and_the_map_between_it_and_zero_power():
    # The motored engine absorbs −l bar of bmep: P0 = l · n · V / 1.2e6 kW (negative).
    drag_kw = SIMPLE.l * 2000.0 * CAPACITY_CC / 1.2e6
    assert fuel_at(drag_kw - 0.5, 2000.0) == 0.0
    assert fuel_at(drag_kw, 2000.0) == pytest.approx(0.0, abs=1e-12)
    # A gentle deceleration needs less braking than the motored engine gives: the driver keeps some throttle.
    gentle = fuel_at(0.5 * drag_kw, 2000.0)
    bmep = bmep_bar_by_hand(0.5 * drag_kw, 2000.0)
    expected = (bmep - SIMPLE.l) / SIMPLE.a * 1e5 * CAPACITY_CC * 1e-6 * 2000.0 / 120.0 / LHV_KJ_KG
    assert gentle > 0.0 and gentle == pytest.approx(expected, rel=1e-12)


def test_idling_burns_the_declared_idle_fuel_raised_like_the_friction_when_cold():
    ctx = context(idle_fuel_g_s=0.1)
    speed = np.array([800.0, 800.0, 900.0, 800.0])
    coolant = np.array([TRG_C, 25.0, TRG_C, TRG_C])
    idling = np.array([True, True, True, False])
    fuel = fuel_rate_g_s(np.full(4, 0.3), speed, coolant, SIMPLE, ctx, idling)
    assert fuel[0] == pytest.approx(0.1)
    assert fuel[1] == pytest.approx(0.1 * (298.0 / 363.0) ** -SIMPLE.t)
    assert fuel[2] == pytest.approx(0.1 * 900.0 / 800.0)  # a cold engine's raised idle: friction power ∝ speed
    assert fuel[3] == pytest.approx(fuel_at(0.3, 800.0))  # driving at idle speed follows the map
    # Without a declared idle consumption idling follows the map too.
    assert fuel_rate_g_s(np.full(4, 0.3), speed, coolant, SIMPLE, context(), idling)[0] == pytest.approx(fuel_at(0.3, 800.0))


def test_no_fuel_with_the_engine_off():
    fuel = fuel_rate_g_s(np.array([0.0, 5.0, -3.0]), np.zeros(3), np.full(3, 50.0), FULL, context())
    assert np.all(fuel == 0.0)


def test_co2_from_fuel_and_consumption_by_hand():
    np.testing.assert_allclose(co2_rate_g_s(np.array([0.0, 1.0, 2.5]), context()), [0.0, 3.16, 7.9])
    # 120 g CO2/km ÷ 3.16 g CO2/g fuel = 37.97 g fuel/km; ÷ 832 g/l = 0.04564 l/km.
    assert fuel_consumption_l_100km(120.0, 3.16, 832.0) == pytest.approx(120.0 / 3.16 / 832.0 * 100.0)
    assert fuel_consumption_l_100km(120.0, 2.74, None) is None


# Low load / low speed (inside every region) and high load (outside every region but VVA's).
INSIDE = (6.0, 1200.0)  # bmep 4 bar of 20, piston speed 3.2 m/s of 12
OUTSIDE_LOAD = (60.0, 2400.0)  # bmep 20 bar = 100 % of the maximum
OUTSIDE_SPEED = (20.0, 4000.0)  # piston speed 10.7 m/s = 89 % of the maximum


@pytest.mark.parametrize(
    "technologies,ignition",
    [
        (Technologies(has_cylinder_deactivation=True, active_cylinder_ratios=(0.5,)), "compression"),
        (Technologies(has_lean_burn=True), "positive"),
        (Technologies(has_exhaust_gas_recirculation=True), "compression"),
    ],
    ids=["cylinder_deactivation", "lean_burn", "egr"],
)
def test_technology_multipliers_act_only_in_their_regions(technologies, ignition):
    plain, equipped = context(ignition_type=ignition), context(technologies, ignition)
    for point in (OUTSIDE_LOAD, OUTSIDE_SPEED):
        assert fuel_at(*point, params=FULL, ctx=equipped) == fuel_at(*point, params=FULL, ctx=plain)
    inside_plain = fuel_at(*INSIDE, params=FULL, ctx=plain)
    inside_equipped = fuel_at(*INSIDE, params=FULL, ctx=equipped)
    assert inside_equipped < inside_plain


def test_cylinder_deactivation_halves_friction_by_hand():
    # With b = c = a2 = 0 and half the cylinders, fmep = (bmep − l·0.5) / a at θ = 1.
    ctx = context(Technologies(has_cylinder_deactivation=True, active_cylinder_ratios=(0.5,)))
    bmep = bmep_bar_by_hand(*INSIDE)
    expected = (bmep - 0.5 * SIMPLE.l) / SIMPLE.a * 1e5 * CAPACITY_CC * 1e-6 * INSIDE[1] / 120.0 / LHV_KJ_KG
    assert fuel_at(*INSIDE, ctx=ctx) == pytest.approx(expected, rel=1e-12)


def test_lean_burn_is_ignored_on_a_diesel():
    ctx = context(Technologies(has_lean_burn=True), "compression")
    assert fuel_at(*INSIDE, params=FULL, ctx=ctx) == fuel_at(*INSIDE, params=FULL, ctx=context())


def test_variable_valve_actuation_acts_everywhere():
    ctx = context(Technologies(has_variable_valve_actuation=True))
    for point in (INSIDE, OUTSIDE_LOAD, OUTSIDE_SPEED):
        assert not math.isclose(fuel_at(*point, params=FULL, ctx=ctx), fuel_at(*point, params=FULL))


@pytest.mark.parametrize(("technologies", "ignition_type"), [
    (NO_TECHNOLOGIES, "compression"),
    (Technologies(has_variable_valve_actuation=True, has_exhaust_gas_recirculation=True), "positive"),
    (Technologies(has_lean_burn=True, has_cylinder_deactivation=True, active_cylinder_ratios=(0.5, 1.0)), "positive"),
    (Technologies(has_exhaust_gas_recirculation=True, has_cylinder_deactivation=True, active_cylinder_ratios=(0.5,)),
     "compression"),
])
def test_the_maps_gradient_is_its_derivative_on_every_branch(technologies, ignition_type):
    """The analytic derivative the calibration's solver takes (``fuel_rate_and_gradient_at_points_g_s``) against a
    central difference of the map itself, cold and warm, idling and driving, on every technology's branch; and the
    fuel it returns is the map's."""
    rng = np.random.default_rng(7)
    ctx = context(technologies, ignition_type, idle_fuel_g_s=0.15)
    speed = rng.uniform(700.0, 4500.0, 400)
    speed[:20] = 0.0
    power = rng.uniform(-15.0, 90.0, 400)
    idling = np.zeros(400, dtype=bool)
    idling[20:60] = True
    points = operating_points(power, speed, ctx, idling)
    theta = temperature_ratio(rng.uniform(20.0, 95.0, 400), TRG_C)
    params = replace(FULL, b2=0.0001, l1=-0.05)
    fuel, gradient = fuel_rate_and_gradient_at_points_g_s(points, theta, params, ctx, MAP_PARAMETERS)
    np.testing.assert_allclose(fuel, fuel_rate_at_points_g_s(points, theta ** -params.t, params, ctx), rtol=1e-12)
    for row, name in zip(gradient, MAP_PARAMETERS, strict=True):
        h = 1e-6 * max(abs(getattr(params, name)), 1e-2)
        up, down = (fuel_rate_at_points_g_s(points, theta ** -trial.t, trial, ctx)
                    for trial in (replace(params, **{name: getattr(params, name) + s * h}) for s in (1, -1)))
        central = (up - down) / (2.0 * h)
        smooth = np.abs(up - down) < 1e-3  # off the branch switches and the fuel cut-off's edge
        assert smooth.sum() > 300
        np.testing.assert_allclose(row[smooth], central[smooth], rtol=1e-5, atol=1e-9, err_msg=name)
