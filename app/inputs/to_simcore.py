"""The only bridge from the input model into simcore's types; the defaults of absent inputs live here.

Defaults (each announced as a warning by ``rules.check_mandatory``): fuel LHV and carbon content
from the fuel table, ignition from the fuel, alternator voltage = service battery voltage,
alternator efficiency 0.67, start-stop activation 30 s, initial WLTP temperature 23 °C, a torque
converter for automatic gearboxes, EGR for diesel/biodiesel, a test's driven wheels those of the
drivetrain, WLTP dyno axes 1 for a test driving 2 wheels and 2 for one driving 4 (CO2MPAS v2+), Ki = 1.
A T1 map that starts above the declared idle speed is extended down to idle (``simcore.engine``). The NEDC runs under the fixed TA boundary conditions (25 °C, SOC 99 %,
one dyno axis: model notes §7), applied by ``simcore.correlate``.
"""

from __future__ import annotations

import numpy as np

from app.inputs.rules import ignition_type, maximum_velocity_kmh
from app.inputs.schema import CaseInput, ExtraCycle, NedcTest, RoadLoadInput, WltpTest
from simcore import types
from simcore.engine import full_load_extended_to_idle
from simcore.fuels import fuel_properties

DEFAULT_WLTP_INITIAL_TEMPERATURE_C = 23.0
DEFAULT_ALTERNATOR_EFFICIENCY = 0.67
DEFAULT_START_STOP_ACTIVATION_S = 30.0
NEDC_DYNO_AXES = 1


def _road_load(road_load: RoadLoadInput, n_dyno_axes: int, n_wheel_drive: int) -> types.RoadLoad:
    return types.RoadLoad(
        test_mass_kg=road_load.test_mass_kg,
        f0_n=road_load.f0_n,
        f1_n_per_kmh=road_load.f1_n_per_kmh,
        f2_n_per_kmh2=road_load.f2_n_per_kmh2,
        n_dyno_axes=n_dyno_axes,
        mass_running_order_kg=road_load.mass_running_order_kg,
        n_wheel_drive=n_wheel_drive,
    )


def _wheel_drive(case: CaseInput, test: WltpTest | NedcTest) -> int:
    return test.n_wheel_drive or case.drivetrain.n_wheel_drive


def vehicle_spec(case: CaseInput) -> types.VehicleSpec:
    fuel, engine, drivetrain, electrics, technologies = (
        case.fuel, case.engine, case.drivetrain, case.electrics, case.technologies
    )
    density = case.engineering.fuel_density_g_l if case.engineering is not None else None
    full_load_speeds, full_load_powers = engine.full_load_speeds_rpm, engine.full_load_powers_kw
    if engine.idle_speed_rpm is not None:
        full_load_speeds, full_load_powers = full_load_extended_to_idle(
            full_load_speeds, full_load_powers, engine.idle_speed_rpm
        )
    final_drive = drivetrain.final_drive_ratio
    if final_drive is None:
        final_drive = drivetrain.final_drive_ratios[0]  # rules allow only equal per-gear values
    egr = technologies.has_exhaust_gas_recirculation
    return types.VehicleSpec(
        fuel=fuel_properties(fuel.fuel_type, fuel.lower_heating_value_kj_kg, fuel.carbon_content_pct, density),
        engine=types.Engine(
            ignition_type=ignition_type(case),
            is_turbo=engine.is_turbo,
            capacity_cc=engine.capacity_cc,
            stroke_mm=engine.stroke_mm,
            max_power_kw=engine.max_power_kw,
            speed_at_max_power_rpm=engine.speed_at_max_power_rpm,
            n_cylinders=engine.n_cylinders,
            idle_speed_rpm=engine.idle_speed_rpm,
            idle_fuel_g_s=engine.idle_fuel_consumption_g_s,
            full_load_speeds_rpm=tuple(full_load_speeds),
            full_load_powers_kw=tuple(full_load_powers),
        ),
        drivetrain=types.Drivetrain(
            gearbox_type=drivetrain.gearbox_type,
            final_drive_ratio=final_drive,
            tyre_code=drivetrain.tyre_code,
            gear_ratios=tuple(drivetrain.gear_ratios),
            has_torque_converter=(
                drivetrain.gearbox_type == "automatic"
                if drivetrain.has_torque_converter is None
                else drivetrain.has_torque_converter
            ),
            has_gearbox_thermal_management=drivetrain.has_gearbox_thermal_management,
        ),
        electrics=types.Electrics(
            alternator_nominal_voltage_v=(
                electrics.alternator_nominal_voltage_v or electrics.service_battery_nominal_voltage_v
            ),
            alternator_nominal_power_kw=electrics.alternator_nominal_power_kw,
            battery_capacity_ah=electrics.service_battery_capacity_ah,
            battery_nominal_voltage_v=electrics.service_battery_nominal_voltage_v,
            alternator_efficiency=electrics.alternator_efficiency or DEFAULT_ALTERNATOR_EFFICIENCY,
            has_energy_recuperation=technologies.has_energy_recuperation,
        ),
        technologies=types.Technologies(
            has_start_stop=technologies.has_start_stop,
            start_stop_activation_time_s=(
                DEFAULT_START_STOP_ACTIVATION_S
                if technologies.start_stop_activation_time_s is None
                else technologies.start_stop_activation_time_s
            ),
            has_variable_valve_actuation=technologies.has_variable_valve_actuation,
            has_lean_burn=technologies.has_lean_burn,
            has_cylinder_deactivation=technologies.has_cylinder_deactivation,
            active_cylinder_ratios=tuple(technologies.active_cylinder_ratios) or (1.0,),
            has_exhaust_gas_recirculation=(
                fuel.fuel_type in ("diesel", "biodiesel") if egr is None else egr
            ),
            has_selective_catalytic_reduction=technologies.has_selective_catalytic_reduction,
            has_periodically_regenerating_systems=technologies.has_periodically_regenerating_systems,
            fuel_saving_at_strategy=(
                True if technologies.fuel_saving_at_strategy is None else technologies.fuel_saving_at_strategy
            ),
        ),
    )


def _measurement(case: CaseInput, test: WltpTest | None) -> types.WltpMeasurement | None:
    if test is None:
        return None
    series = test.series
    velocity = series.velocity_kmh if series.velocity_kmh is not None else series.obd_velocity_kmh
    bags = test.bag_co2_g_km
    n_wheel_drive = _wheel_drive(case, test)
    return types.WltpMeasurement(
        road_load=_road_load(test.road_load, test.n_dyno_axes or (2 if n_wheel_drive == 4 else 1), n_wheel_drive),
        times_s=series.times_s,
        velocity_kmh=velocity,
        engine_speed_rpm=series.engine_speed_rpm,
        coolant_temperature_c=series.coolant_temperature_c,
        bag_co2_g_km={"low": bags.low, "medium": bags.medium, "high": bags.high, "extra_high": bags.extra_high},
        initial_temperature_c=(
            DEFAULT_WLTP_INITIAL_TEMPERATURE_C if test.initial_temperature_c is None else test.initial_temperature_c
        ),
        obd_velocity_kmh=series.obd_velocity_kmh,
        gears=None if series.gears is None else series.gears.astype(int),
        alternator_current_a=series.alternator_current_a,
        battery_current_a=series.battery_current_a,
        engine_load_pct=series.engine_load_pct,
        declared_co2_g_km=test.targets.declared_co2_emission_value_g_km,
        maximum_velocity_kmh=maximum_velocity_kmh(test),
    )


def _extra_cycle(cycle: ExtraCycle, n_wheel_drive: int) -> types.CycleConditions:
    return types.CycleConditions(
        name=cycle.name,
        road_load=_road_load(cycle.road_load, cycle.n_dyno_axes, n_wheel_drive),
        times_s=cycle.times_s,
        velocity_kmh=cycle.velocity_kmh,
        phase_names=tuple(cycle.phase_names),
        phase_bounds_s=tuple(cycle.phase_bounds_s),
        initial_temperature_c=cycle.initial_temperature_c,
        initial_state_of_charge_pct=cycle.initial_state_of_charge_pct,
        gears=None if cycle.gears is None else np.asarray(cycle.gears).astype(int),
    )


def _nedc(case: CaseInput, test: NedcTest | None) -> types.RoadLoad | None:
    return None if test is None else _road_load(test.road_load, NEDC_DYNO_AXES, _wheel_drive(case, test))


def correlation_case(case: CaseInput) -> types.CorrelationCase:
    """The simcore case of a validated input (validate it first: this trusts the rules)."""
    extra = case.engineering.extra_cycles if case.engineering is not None else []
    technologies = case.technologies
    return types.CorrelationCase(
        vehicle=vehicle_spec(case),
        wltp_h=_measurement(case, case.wltp_h),
        nedc_h=_nedc(case, case.nedc_h),
        wltp_l=_measurement(case, case.wltp_l),
        nedc_l=_nedc(case, case.nedc_l),
        wltp_m=_measurement(case, case.wltp_m),
        nedc_h_declared_g_km=case.nedc_h.declared_co2_g_km if case.nedc_h is not None else None,
        nedc_l_declared_g_km=case.nedc_l.declared_co2_g_km if case.nedc_l is not None else None,
        ki_multiplicative=technologies.ki_multiplicative or 1.0,
        ki_additive_g_km=technologies.ki_additive_g_km or 0.0,
        extra_cycles=tuple(_extra_cycle(cycle, case.drivetrain.n_wheel_drive) for cycle in extra),
    )
