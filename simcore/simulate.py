"""The forward chain for one cycle: vehicle → wheels → final drive → gearbox → clutch/converter → engine.

Everything that does not depend on the engine's thermal and electrical state is computed once,
vectorised, over the whole trace. The coupled per-second state — coolant temperature, start-stop and
battery state of charge — is one tight loop over plain floats. The heat that drives the coolant
depends on the fuel flow, which depends on the coolant temperature through friction: the loop evaluates
each second's fuel at that second's temperature (see ``_engine_state_loop``), so one pass suffices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simcore.clutch_tc import SlipModel, coupling_power_in_kw, slip_speed_rpm
from simcore.co2 import (
    CO2Parameters,
    EngineMapContext,
    co2_rate_g_s,
    fuel_consumption_l_100km,
    fuel_rate_at_friction_g_s,
    fuel_rate_g_s,
)
from simcore.cycles import phase_distances_km, phase_integrals
from simcore.electrics import (
    ElectricsModel,
    alternator_delivered_current_a,
    alternator_power_kw,
    charging,
    state_of_charge_step_pct,
)
from simcore.engine import (
    IdleModel,
    auxiliary_power_kw,
    coupled_engine_speed_rpm,
    engine_inertia_power_kw,
    engine_speed_rpm,
)
from simcore.final_drive import final_drive_efficiency, final_drive_power_in_kw
from simcore.gearbox import (
    GearboxLossParameters,
    gearbox_loss_kw,
    gearbox_power_in_kw,
    gearbox_speed_in_rpm,
    gearbox_temperature_c,
)
from simcore.gearshift.automatic import ShiftLimits, feasible_gears, predict_gears
from simcore.gearshift.cvt import CVTModel
from simcore.start_stop import StartStopModel, engine_step, moving_off, standstill_durations_s
from simcore.thermal import ThermalModel, coolant_step_c
from simcore.types import CycleConditions, CycleResult, VehicleSpec
from simcore.uncertainty import CalibrationUncertainty
from simcore.vehicle import acceleration_ms2, motive_power_kw

# Below this speed [rpm per idle speed] a gear is not used for driving (the box shifts down).
MIN_DRIVING_SPEED_IDLE_RATIO = 1.05


@dataclass(frozen=True)
class VehicleModel:
    """All calibrated submodels of one vehicle (one WLTP test), ready to predict any cycle."""

    spec: VehicleSpec
    dynamic_radius_m: float
    gear_ratios: tuple[float, ...]
    speed_velocity_ratios: np.ndarray  # [rpm/(km/h)] index 0 = neutral
    idle: IdleModel
    slip: SlipModel
    shifting: ShiftLimits | None
    thermal: ThermalModel
    electrics: ElectricsModel
    start_stop: StartStopModel
    co2: CO2Parameters
    engine_map: EngineMapContext
    full_load_speeds_rpm: np.ndarray
    full_load_powers_kw: np.ndarray
    gearbox_losses: GearboxLossParameters = GearboxLossParameters()
    cvt: CVTModel | None = None  # a CVT has no gears: its variator model gives the engine speed
    uncertainty: CalibrationUncertainty | None = None  # what the calibration knows of its own errors


@dataclass(frozen=True)
class Driveline:
    """The kinematics and mechanical power of a trace, independent of the engine's state."""

    acceleration_ms2: np.ndarray
    wheel_power_kw: np.ndarray
    gears: np.ndarray
    gearbox_speed_rpm: np.ndarray
    coupled_speed_rpm: np.ndarray  # engine speed when running and coupled, before idle limits
    disengaged: np.ndarray  # neutral, clutch open or standstill: the engine idles
    gearbox_power_in_kw: np.ndarray  # power at the gearbox input (0 where disengaged)


def predict_driveline(
    model: VehicleModel, conditions: CycleConditions, clutch_disengaged: np.ndarray | None = None
) -> Driveline:
    """Gears, speeds and the power demanded at the gearbox input for a speed trace (vectorised)."""
    times = np.asarray(conditions.times_s, dtype=float)
    velocity = np.asarray(conditions.velocity_kmh, dtype=float)
    acceleration = acceleration_ms2(times, velocity)
    wheel_power = motive_power_kw(velocity, acceleration, conditions.road_load)
    gearbox_out = final_drive_power_in_kw(wheel_power, final_drive_efficiency(conditions.road_load.n_wheel_drive))
    if model.cvt is not None:
        gears = (velocity > 0.0).astype(int)
        gearbox_speed = model.cvt.engine_speed_rpm(velocity, acceleration, wheel_power)
    else:
        if conditions.gears is not None:
            gears = np.clip(np.asarray(conditions.gears, dtype=int), 0, len(model.gear_ratios))
        else:
            gears = predict_automatic_gears(model, velocity, wheel_power, gearbox_out, conditions.name)
        gearbox_speed = gearbox_speed_in_rpm(velocity, gears, model.speed_velocity_ratios)
    disengaged = (gears == 0) | (velocity <= 0.0)
    if clutch_disengaged is not None:
        disengaged |= np.asarray(clutch_disengaged, dtype=bool)
    hot_power = gearbox_power_in_kw(gearbox_out, gearbox_speed, np.full(times.size, 90.0), model.gearbox_losses)
    oil_temperature = gearbox_temperature_c(
        gearbox_loss_kw(hot_power, gearbox_out),
        conditions.initial_temperature_c,
        conditions.initial_temperature_c,
        model.gearbox_losses,
    )
    gearbox_in = gearbox_power_in_kw(gearbox_out, gearbox_speed, oil_temperature, model.gearbox_losses)
    gearbox_in = np.where(disengaged, 0.0, gearbox_in)
    slip = slip_speed_rpm(model.slip, velocity, acceleration, gearbox_in, gears)
    launching = (gears == 1) & (velocity > 0.0) & (acceleration > 0.0)
    launch_speed = model.slip.launch_speed_rpm if model.slip.kind == "clutch" else 0.0
    coupled = coupled_engine_speed_rpm(gearbox_speed, slip, launching, launch_speed)
    return Driveline(acceleration, wheel_power, gears, gearbox_speed, coupled, disengaged, gearbox_in)


def predict_automatic_gears(
    model: VehicleModel, velocity_kmh: np.ndarray, wheel_power_kw: np.ndarray, gearbox_power_out_kw: np.ndarray,
    cycle_name: str,
) -> np.ndarray:
    """Gears of an automatic box from its calibrated shifting model, with the full-load and minimum-speed checks."""
    if model.shifting is None:
        raise ValueError("the vehicle model has no automatic shifting model: give gears for this cycle")
    feasible = feasible_gears(
        velocity_kmh,
        gearbox_power_out_kw,
        model.speed_velocity_ratios,
        MIN_DRIVING_SPEED_IDLE_RATIO * model.idle.hot_idle_rpm,
        model.full_load_speeds_rpm,
        model.full_load_powers_kw,
    )
    cruise_correction = cycle_name.upper().startswith("NEDC") and model.spec.technologies.fuel_saving_at_strategy
    return predict_gears(model.shifting, velocity_kmh, wheel_power_kw, feasible, cruise_correction)


def _engine_state_loop(
    model: VehicleModel,
    conditions: CycleConditions,
    fuel_warm_g_s: np.ndarray,
    fuel_per_friction_g_s: np.ndarray,
    fuel_per_idle_rpm_g_s: np.ndarray,
    brake_power_kw: np.ndarray,
    braking: np.ndarray,
    standstill_s: np.ndarray,
    leaving_standstill: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The coupled per-second state: coolant [°C], engine on, alternator current [A], SOC [%].

    Each second's heat input is evaluated at that second's own coolant temperature. At a fixed operating
    point fuel is linear in the friction factor f = θ^(−t) (exactly so for a2 = 0) and, at idle, close to
    linear in the cold-idle raise Δn, so three precomputed series give it:
    fuel = fuel_warm + (f − 1) · fuel_per_friction + Δn · fuel_per_idle_rpm.
    """
    n = len(conditions.times_s)
    times = np.asarray(conditions.times_s, dtype=float).tolist()
    fuel_warm = fuel_warm_g_s.tolist()
    fuel_slope = fuel_per_friction_g_s.tolist()
    idle_slope = fuel_per_idle_rpm_g_s.tolist()
    brake = np.maximum(brake_power_kw, 0.0).tolist()
    decelerating = braking.tolist()
    still = standstill_s.tolist()
    leaving = leaving_standstill.tolist()
    ss, thermal, electrics = model.start_stop, model.thermal, model.electrics
    brake_weight = thermal.brake_power_weight
    cold_limit, cold_raise = model.idle.cold_limit_c, model.idle.cold_raise_rpm_per_k
    heating_value_mj_kg = model.engine_map.lower_heating_value_kj_kg / 1000.0
    warm_k = model.co2.trg_c + 273.0
    exponent = -model.co2.t
    cell = conditions.initial_temperature_c
    temperature = conditions.initial_temperature_c
    soc = conditions.initial_state_of_charge_pct
    on = True
    on_time = 0.0
    is_charging = False
    temperatures = [0.0] * n
    engine_on = [True] * n
    currents = [0.0] * n
    socs = [0.0] * n
    load = electrics.load_current_a
    capacity = electrics.battery_capacity_ah
    for i in range(n):
        on, on_time = engine_step(ss, times[i], still[i], leaving[i], temperature, on, on_time)
        is_charging = charging(electrics, soc, is_charging)
        delivered = alternator_delivered_current_a(electrics, on, decelerating[i], soc >= 100.0, is_charging)
        soc = state_of_charge_step_pct(soc, delivered - load, capacity)
        temperatures[i] = temperature
        engine_on[i] = on
        currents[i] = delivered
        socs[i] = soc
        heat = 0.0
        if on:
            # Conditional expressions rather than min/max: this is the per-second hot path.
            ratio = (temperature + 273.0) / warm_k
            fuel = fuel_warm[i]
            if ratio < 1.0:
                fuel += (ratio**exponent - 1.0) * fuel_slope[i]
            if temperature < cold_limit:
                fuel += cold_raise * (cold_limit - temperature) * idle_slope[i]
            heat = fuel * heating_value_mj_kg - brake_weight * brake[i]
            if heat < 0.0:
                heat = 0.0
        temperature = coolant_step_c(temperature, heat, cell, thermal)
    return (
        np.asarray(temperatures),
        np.asarray(engine_on, dtype=bool),
        np.asarray(currents),
        np.asarray(socs),
    )


def simulate(model: VehicleModel, conditions: CycleConditions, clutch_disengaged: np.ndarray | None = None) -> CycleResult:
    """Simulate one cycle with all submodels and return CO2 per phase and combined, with the 1 Hz series."""
    times = np.asarray(conditions.times_s, dtype=float)
    velocity = np.asarray(conditions.velocity_kmh, dtype=float)
    drive = predict_driveline(model, conditions, clutch_disengaged)
    standstill = standstill_durations_s(velocity)
    leaving = moving_off(velocity)
    braking = (drive.wheel_power_kw < 0.0) & (velocity > 0.0)
    capacity = model.engine_map.capacity_cc

    def engine_power_and_speed(temperature_c, on, delivered_a):
        idle = model.idle.idle_speed_rpm(temperature_c)
        speed = engine_speed_rpm(drive.coupled_speed_rpm, idle, drive.disengaged)
        speed = np.where(on, speed, 0.0)
        power = (
            coupling_power_in_kw(model.slip, drive.gearbox_power_in_kw, drive.gearbox_speed_rpm, speed)
            + auxiliary_power_kw(speed, capacity)
            + alternator_power_kw(delivered_a, model.electrics)
            + engine_inertia_power_kw(speed, times, capacity)
        )
        return speed, np.where(on, power, 0.0)

    # The state loop's fuel series: warm idle, engine on, the alternator delivering what it will while the
    # engine runs (its recuperation current while braking). The loop then switches the engine off at stops
    # and limits a full battery's charge; those change the heat input only a little. The recuperation does
    # not: its load decides whether the engine is fired or cut off while braking.
    warm = np.full(times.size, model.co2.trg_c)
    on = np.ones(times.size, dtype=bool)
    electrics = model.electrics
    recuperating = braking & electrics.has_energy_recuperation
    running = np.where(recuperating, electrics.recuperation_current_a, electrics.running_current_a)
    speed, power = engine_power_and_speed(warm, on, running)
    idle_step_rpm = 100.0
    raised = np.where(drive.disengaged, speed + idle_step_rpm, speed)
    raised_power = power + np.where(
        drive.disengaged, auxiliary_power_kw(raised, capacity) - auxiliary_power_kw(speed, capacity), 0.0
    )
    # Warm, at twice the warm friction, and at a raised idle: one evaluation of the three stacked series
    # (on a cycle's length numpy's cost is mostly per call).
    fuel_warm, fuel_double_friction, fuel_raised = fuel_rate_at_friction_g_s(
        np.stack((power, power, raised_power)),
        np.stack((speed, speed, raised)),
        np.array([[1.0], [2.0], [1.0]]),
        model.co2,
        model.engine_map,
        drive.disengaged,
    )
    fuel_per_friction = fuel_double_friction - fuel_warm
    fuel_per_idle_rpm = (fuel_raised - fuel_warm) / idle_step_rpm
    temperature, on, delivered, soc = _engine_state_loop(
        model, conditions, fuel_warm, fuel_per_friction, fuel_per_idle_rpm, power, braking, standstill, leaving
    )
    speed, power = engine_power_and_speed(temperature, on, delivered)
    fuel = fuel_rate_g_s(power, speed, temperature, model.co2, model.engine_map, drive.disengaged)
    co2 = co2_rate_g_s(fuel, model.engine_map)
    result = cycle_result(model, conditions, drive, speed, power, temperature, on, soc, fuel, co2)
    # CO2MPAS sign convention: alternator current negative while delivering, battery positive while charging.
    result.series["alternator_current_a"] = -delivered
    result.series["battery_current_a"] = delivered - model.electrics.load_current_a
    return result


def cycle_result(model, conditions, drive, speed, power, temperature, on, soc, fuel, co2) -> CycleResult:
    """Per-phase and combined figures from simulated series."""
    times = np.asarray(conditions.times_s, dtype=float)
    distances = phase_distances_km(times, conditions.velocity_kmh, conditions.phase_bounds_s)
    phase_co2_g = phase_integrals(times, co2, conditions.phase_bounds_s)
    phases = {name: float(g / km) for name, g, km in zip(conditions.phase_names, phase_co2_g, distances, strict=True)}
    combined = float(phase_co2_g.sum() / distances.sum())
    fuel_spec = model.spec.fuel
    return CycleResult(
        name=conditions.name,
        co2_g_km=combined,
        phases_g_km=phases,
        distance_km=float(distances.sum()),
        fuel_l_100km=fuel_consumption_l_100km(combined, fuel_spec.co2_per_fuel_g_per_g, fuel_spec.density_g_l),
        declared_co2_g_km=conditions.declared_co2_g_km,
        series={
            "times_s": times,
            "velocity_kmh": np.asarray(conditions.velocity_kmh, dtype=float),
            "gear": drive.gears,
            "engine_speed_rpm": speed,
            "engine_power_kw": power,
            "wheel_power_kw": drive.wheel_power_kw,
            "coolant_temperature_c": temperature,
            "state_of_charge_pct": soc,
            "engine_on": on,
            "idling": drive.disengaged & on,
            "fuel_g_s": fuel,
            "co2_g_s": co2,
        },
    )
