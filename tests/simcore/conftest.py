"""A complete vehicle model built by hand, and the cycle conditions to drive it on.

The vehicle is a plausible 1.5 l turbo-diesel compact car with a 6-speed manual box. Every submodel
parameter is written out here (none is calibrated), so that the tests exercise ``simulate`` on a model
whose physics they know. The CO2 parameters are the official tool's initial guesses for diesel engines.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from simcore import cycles
from simcore.clutch_tc import SlipModel
from simcore.co2 import CO2Parameters, EngineMapContext
from simcore.correlate import conditions_on_cycle
from simcore.electrics import ElectricsModel
from simcore.engine import IdleModel, full_load_curve
from simcore.fuels import fuel_properties
from simcore.gearshift.automatic import ShiftLimits
from simcore.simulate import VehicleModel
from simcore.start_stop import StartStopModel
from simcore.thermal import ThermalModel
from simcore.types import (
    CycleConditions,
    Drivetrain,
    Electrics,
    Engine,
    RoadLoad,
    Technologies,
    VehicleSpec,
)
from simcore.wheels import dynamic_rolling_radius_m

GEAR_RATIOS = (3.73, 2.05, 1.32, 0.97, 0.76, 0.63)
FINAL_DRIVE_RATIO = 3.56
TYRE_CODE = "205/55R16 91V"
CAPACITY_CC = 1499.0
STROKE_MM = 84.0
IDLE_RPM = 800.0
MAX_POWER_KW = 85.0
SPEED_AT_MAX_POWER_RPM = 3750.0
THERMOSTAT_C = 90.0

WLTP_ROAD_LOAD = RoadLoad(test_mass_kg=1450.0, f0_n=120.0, f1_n_per_kmh=0.45, f2_n_per_kmh2=0.032, n_dyno_axes=1)
NEDC_ROAD_LOAD = RoadLoad(test_mass_kg=1360.0, f0_n=95.0, f1_n_per_kmh=0.0, f2_n_per_kmh2=0.035, n_dyno_axes=1)


def speed_velocity_ratios_by_hand(dynamic_radius_m: float) -> np.ndarray:
    """Engine-side speed per km/h for each gear (index 0 = neutral): v/3.6 / r → rad/s → rpm × ratios."""
    wheel_rpm_per_kmh = (1.0 / 3.6) / dynamic_radius_m * 60.0 / (2.0 * math.pi)
    return np.array([0.0] + [wheel_rpm_per_kmh * ratio * FINAL_DRIVE_RATIO for ratio in GEAR_RATIOS])


def build_diesel_model() -> VehicleModel:
    fuel = fuel_properties("diesel")
    technologies = Technologies(has_start_stop=True, start_stop_activation_time_s=30.0)
    spec = VehicleSpec(
        fuel=fuel,
        engine=Engine(
            ignition_type="compression",
            is_turbo=True,
            capacity_cc=CAPACITY_CC,
            stroke_mm=STROKE_MM,
            max_power_kw=MAX_POWER_KW,
            speed_at_max_power_rpm=SPEED_AT_MAX_POWER_RPM,
            n_cylinders=4,
            idle_speed_rpm=IDLE_RPM,
        ),
        drivetrain=Drivetrain(
            gearbox_type="manual", final_drive_ratio=FINAL_DRIVE_RATIO, tyre_code=TYRE_CODE, gear_ratios=GEAR_RATIOS
        ),
        electrics=Electrics(alternator_nominal_voltage_v=14.0, alternator_nominal_power_kw=2.0, battery_capacity_ah=70.0),
        technologies=technologies,
    )
    radius = dynamic_rolling_radius_m(TYRE_CODE)
    full_load_speeds, full_load_powers = full_load_curve("compression", MAX_POWER_KW, SPEED_AT_MAX_POWER_RPM)
    # bmep [bar] = 1200 · P [kW] / (n [rpm] · V [l]) for a four-stroke engine.
    max_bmep_bar = float(np.max(1200.0 * full_load_powers / (full_load_speeds * CAPACITY_CC / 1000.0)))
    return VehicleModel(
        spec=spec,
        dynamic_radius_m=radius,
        gear_ratios=GEAR_RATIOS,
        speed_velocity_ratios=speed_velocity_ratios_by_hand(radius),
        idle=IdleModel(hot_idle_rpm=IDLE_RPM, cold_limit_c=45.0, cold_raise_rpm_per_k=4.0),
        slip=SlipModel(kind="clutch", launch_speed_rpm=1100.0),
        # Up-shift at 20, 35, 50, 65, 80 km/h (about 1600-2000 rpm), down-shift 5-10 km/h lower.
        shifting=ShiftLimits("CMV", up_kmh=(20.0, 35.0, 50.0, 65.0, 80.0, math.inf),
                             down_kmh=(0.0, 12.0, 27.0, 42.0, 57.0, 72.0)),
        # Waste heat of about 20 kW warms the block from 23 °C to the thermostat in about 10 min.
        thermal=ThermalModel(k_heat_k_per_kj=0.0055, k_loss_per_s=0.0008, thermostat_c=THERMOSTAT_C),
        electrics=ElectricsModel(
            load_current_a=25.0,
            running_current_a=32.0,
            recuperation_current_a=60.0,
            alternator_voltage_v=14.0,
            alternator_efficiency=0.67,
            battery_capacity_ah=70.0,
        ),
        start_stop=StartStopModel(enabled=True, activation_time_s=30.0, stop_delay_s=2.0),
        co2=CO2Parameters(a=0.391197, b=0.028604, c=-0.00196, a2=-0.0012, l=-1.55291, l2=-0.0076, t=2.5,
                          trg_c=THERMOSTAT_C),
        engine_map=EngineMapContext(
            capacity_cc=CAPACITY_CC,
            stroke_mm=STROKE_MM,
            lower_heating_value_kj_kg=fuel.lower_heating_value_kj_kg,
            co2_per_fuel_g_per_g=fuel.co2_per_fuel_g_per_g,
            max_bmep_bar=max_bmep_bar,
            max_piston_speed_ms=float(np.max(full_load_speeds)) * 2.0 * STROKE_MM / 1000.0 / 60.0,
            ignition_type="compression",
            technologies=technologies,
            idle_speed_rpm=IDLE_RPM,
        ),
        full_load_speeds_rpm=full_load_speeds,
        full_load_powers_kw=full_load_powers,
    )


def conditions_for(
    cycle: cycles.Cycle, road_load: RoadLoad, initial_temperature_c: float, initial_soc_pct: float = 90.0
) -> CycleConditions:
    return conditions_on_cycle(cycle, cycle.name, road_load, initial_temperature_c, initial_soc_pct, cycle.gears, None)


@pytest.fixture(scope="session")
def diesel_model() -> VehicleModel:
    return build_diesel_model()


@pytest.fixture(scope="session")
def nedc_manual_cycle() -> cycles.Cycle:
    return cycles.nedc("manual", len(GEAR_RATIOS))


@pytest.fixture(scope="session")
def nedc_conditions(nedc_manual_cycle) -> CycleConditions:
    """The type-approval NEDC: R83 6-speed schedule, 25 °C start, SOC 99 %."""
    return conditions_for(nedc_manual_cycle, NEDC_ROAD_LOAD, 25.0, 99.0)


@pytest.fixture(scope="session")
def wltc_conditions() -> CycleConditions:
    """WLTC class 3b from 23 °C, gears from the model's shifting limits."""
    return conditions_for(cycles.wltc("3b"), WLTP_ROAD_LOAD, 23.0)
