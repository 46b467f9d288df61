"""The coolant energy balance: closed form against an explicit loop, and the thermostat."""

import numpy as np
import pytest

from simcore.thermal import ThermalModel, coolant_step_c, coolant_temperature_open_loop_c, heat_input_kw

MODEL = ThermalModel(k_heat_k_per_kj=0.005, k_loss_per_s=0.001, thermostat_c=90.0)


def coolant_by_loop(heat_kw, initial_c, cell_c, model, cap=True):
    """T_{k+1} = T_k + k_heat·Q_k − k_loss·(T_k − T_cell), 1 s steps, optionally held at the thermostat."""
    temperature = initial_c
    series = []
    for heat in heat_kw:
        series.append(temperature)
        temperature = temperature + model.k_heat_k_per_kj * heat - model.k_loss_per_s * (temperature - cell_c)
        if cap:
            temperature = min(temperature, model.thermostat_c)
    return np.array(series)


def test_heat_input_is_fuel_power_minus_the_weighted_brake_power():
    fuel, brake = np.array([30.0, 10.0, 5.0]), np.array([10.0, -4.0, 8.0])
    # Weight 1: the plain waste heat; motoring (negative brake power) delivers none.
    np.testing.assert_allclose(heat_input_kw(fuel, brake), [20.0, 10.0, 0.0])
    # Weight 1.5: the coolant gets less of a heavily loaded engine's fuel power, all of an idling one's.
    np.testing.assert_allclose(heat_input_kw(fuel, brake, 1.5), [15.0, 10.0, 0.0])


def test_open_loop_closed_form_equals_an_explicit_loop_below_the_thermostat():
    rng = np.random.default_rng(3)
    heat = np.clip(rng.normal(8.0, 6.0, 1800), 0.0, None)
    closed_form = coolant_temperature_open_loop_c(heat, 23.0, 23.0, MODEL)
    loop = coolant_by_loop(heat, 23.0, 23.0, MODEL, cap=False)
    assert loop.max() < MODEL.thermostat_c
    np.testing.assert_allclose(closed_form, loop, rtol=1e-9)
    assert closed_form[-1] > 50.0


def test_open_loop_on_a_long_series_does_not_overflow():
    heat = np.full(20000, 2.0)
    closed_form = coolant_temperature_open_loop_c(heat, 23.0, 23.0, MODEL)
    assert np.all(np.isfinite(closed_form))
    # Equilibrium: k_heat·Q = k_loss·(T − T_cell) → 23 + 0.005·2/0.001 = 33 °C.
    assert closed_form[-1] == pytest.approx(33.0, abs=1e-3)


def test_thermostat_caps_the_temperature():
    heat = np.full(3000, 30.0)
    for series in (
        coolant_temperature_open_loop_c(heat, 23.0, 23.0, MODEL),
        coolant_by_loop_with_step(heat, 23.0, 23.0, MODEL),
    ):
        assert series.max() == MODEL.thermostat_c
        assert np.all(np.diff(series) >= 0.0)


def coolant_by_loop_with_step(heat_kw, initial_c, cell_c, model):
    temperature, series = initial_c, []
    for heat in heat_kw:
        series.append(temperature)
        temperature = coolant_step_c(temperature, heat, cell_c, model)
    return np.array(series)


def test_the_state_loop_step_is_the_same_ode_with_the_thermostat():
    heat = np.concatenate([np.full(1200, 25.0), np.zeros(600), np.full(300, 5.0)])
    np.testing.assert_allclose(
        coolant_by_loop_with_step(heat, 25.0, 25.0, MODEL), coolant_by_loop(heat, 25.0, 25.0, MODEL), rtol=1e-12
    )
    # Once the heat stops, the engine cools from the thermostat temperature.
    series = coolant_by_loop_with_step(heat, 25.0, 25.0, MODEL)
    assert series[1199] == MODEL.thermostat_c and series[1799] < MODEL.thermostat_c - 20.0
