"""The data the model consumes and produces.

Everything here is a plain frozen dataclass over floats, tuples and numpy arrays. Units are part of
every field name (``_kmh``, ``_rpm``, ``_kw``, ``_c`` for degrees Celsius, ``_g_km`` …). The input layer
(``app.inputs.to_simcore``) is the only place that builds these from files or JSON.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Literal

import numpy as np

IgnitionType = Literal["positive", "compression"]
GearboxType = Literal["manual", "automatic", "cvt"]

WLTP_PHASES = ("low", "medium", "high", "extra_high")
NEDC_PHASES = ("udc", "eudc")


@dataclass(frozen=True)
class Fuel:
    """Fuel properties.

    ``co2_per_fuel_g_per_g`` is the mass of CO2 emitted per mass of fuel burnt
    (carbon mass fraction × 44/12).
    """

    fuel_type: str
    lower_heating_value_kj_kg: float
    co2_per_fuel_g_per_g: float
    density_g_l: float | None = None


@dataclass(frozen=True)
class Engine:
    """Internal-combustion engine data as declared by the manufacturer.

    ``idle_speed_rpm`` and ``idle_fuel_g_s`` may be ``None``; calibration then identifies them from
    the WLTP measurements. ``full_load_speeds_rpm`` / ``full_load_powers_kw`` are the WLTP "T1 map";
    when empty, a normalised curve for the ignition type scaled to the rated point is used.
    """

    ignition_type: IgnitionType
    is_turbo: bool
    capacity_cc: float
    stroke_mm: float
    max_power_kw: float
    speed_at_max_power_rpm: float
    n_cylinders: int | None = None
    idle_speed_rpm: float | None = None
    idle_fuel_g_s: float | None = None
    full_load_speeds_rpm: tuple[float, ...] = ()
    full_load_powers_kw: tuple[float, ...] = ()


@dataclass(frozen=True)
class Drivetrain:
    """Gearbox, final drive and tyres.

    ``gear_ratios`` is empty when the manufacturer did not give them; calibration then identifies them
    from the ratio of engine speed to velocity. ``tyre_code`` is the ISO code of the driven axle's tyres.
    """

    gearbox_type: GearboxType
    final_drive_ratio: float
    tyre_code: str
    gear_ratios: tuple[float, ...] = ()
    has_torque_converter: bool = False
    has_gearbox_thermal_management: bool = False


@dataclass(frozen=True)
class Electrics:
    """Low-voltage electrical system."""

    alternator_nominal_voltage_v: float
    alternator_nominal_power_kw: float
    battery_capacity_ah: float
    battery_nominal_voltage_v: float = 12.0
    alternator_efficiency: float = 0.67
    has_energy_recuperation: bool = False


@dataclass(frozen=True)
class Technologies:
    """Declared technologies that change the fuel map or the operating strategy."""

    has_start_stop: bool = False
    start_stop_activation_time_s: float = 30.0
    has_variable_valve_actuation: bool = False
    has_lean_burn: bool = False
    has_cylinder_deactivation: bool = False
    active_cylinder_ratios: tuple[float, ...] = (1.0,)
    has_exhaust_gas_recirculation: bool = False
    has_selective_catalytic_reduction: bool = False
    has_periodically_regenerating_systems: bool = False
    fuel_saving_at_strategy: bool = True


@dataclass(frozen=True)
class VehicleSpec:
    """Everything about one vehicle that does not change between tests."""

    fuel: Fuel
    engine: Engine
    drivetrain: Drivetrain
    electrics: Electrics
    technologies: Technologies = field(default_factory=Technologies)


@dataclass(frozen=True)
class RoadLoad:
    """Dyno setting of one test: inertia, road-load coefficients F = f0 + f1·v + f2·v², the dyno's
    rotating axes and the wheels the vehicle drives in that test (a 4WD car may be tested 2WD)."""

    test_mass_kg: float
    f0_n: float
    f1_n_per_kmh: float
    f2_n_per_kmh2: float
    n_dyno_axes: int = 1
    mass_running_order_kg: float | None = None
    n_wheel_drive: int = 2


@dataclass(frozen=True)
class WltpMeasurement:
    """One measured WLTP test (vehicle H, L or M) at 1 Hz.

    ``bag_co2_g_km`` maps the WLTP phase names (``WLTP_PHASES``) to the measured bag values.
    Optional series are ``None`` when absent. Currents follow the CO2MPAS convention: alternator
    current negative while the alternator delivers, battery current positive while charging.
    ``maximum_velocity_kmh`` is the vehicle's declared maximum speed where known; it picks the WLTC
    class 3a or 3b of the self-prediction (unknown: 3b).
    """

    road_load: RoadLoad
    times_s: np.ndarray
    velocity_kmh: np.ndarray
    engine_speed_rpm: np.ndarray
    coolant_temperature_c: np.ndarray
    bag_co2_g_km: dict[str, float]
    initial_temperature_c: float = 23.0
    obd_velocity_kmh: np.ndarray | None = None
    gears: np.ndarray | None = None
    alternator_current_a: np.ndarray | None = None
    battery_current_a: np.ndarray | None = None
    engine_load_pct: np.ndarray | None = None
    declared_co2_g_km: float | None = None
    maximum_velocity_kmh: float | None = None


@dataclass(frozen=True)
class CycleConditions:
    """Boundary conditions of a predicted cycle.

    ``velocity_kmh`` is the 1 Hz speed trace; ``gears`` an imposed gear schedule (manual NEDC) or ``None``
    for the calibrated shifting model; ``phase_bounds_s`` the integration times, e.g. (0, 780, 1180).
    """

    name: str
    road_load: RoadLoad
    times_s: np.ndarray
    velocity_kmh: np.ndarray
    phase_names: tuple[str, ...]
    phase_bounds_s: tuple[float, ...]
    initial_temperature_c: float
    initial_state_of_charge_pct: float
    gears: np.ndarray | None = None
    declared_co2_g_km: float | None = None


@dataclass(frozen=True)
class CorrelationCase:
    """One interpolation family: the WLTP measurement and the NEDC to predict of vehicle H, of vehicle L
    or of both (a family of one vehicle), and the WLTP measurement of vehicle M."""

    vehicle: VehicleSpec
    wltp_h: WltpMeasurement | None = None
    nedc_h: RoadLoad | None = None
    wltp_l: WltpMeasurement | None = None
    nedc_l: RoadLoad | None = None
    wltp_m: WltpMeasurement | None = None
    nedc_h_declared_g_km: float | None = None
    nedc_l_declared_g_km: float | None = None
    ki_multiplicative: float = 1.0
    ki_additive_g_km: float = 0.0
    extra_cycles: tuple[CycleConditions, ...] = ()


@dataclass(frozen=True)
class CalibrationState:
    """How the calibration of one WLTP test went, as far as it tells how far the NEDC predicted from it may
    miss beyond its own errors: each flag set adds its own term to the structural error
    (``simcore.uncertainty.STRUCTURAL_ERROR_PCT``), as does a gearbox type no truth stands behind. Built from
    the calibration's report by ``simcore.uncertainty.calibration_state``; every field but the gearbox type
    is a flag."""

    gearbox_type: GearboxType
    shape_terms_at_priors: bool = False  # no shape term of the CO2 map was informed by the data
    quality_check_failed: bool = False  # a calibrated submodel missed its quality limit
    load_signal_left_out: bool = False  # the test gave an engine-load signal the calibration left out

    @classmethod
    def flag_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls) if f.name != "gearbox_type")

    @property
    def flags(self) -> tuple[str, ...]:
        """The names of the flags set."""
        return tuple(name for name in self.flag_names() if getattr(self, name))


@dataclass(frozen=True)
class CycleUncertainty:
    """A predicted value's 95 % interval [g/km], its standard deviation and the share of its variance from
    each source (``simcore.uncertainty.SOURCES``); ``structural_sigma_g_km`` is the structural source's σ.

    ``calibration_state`` is the state the structural σ was taken for (``None`` on a WLTP self-check) and
    ``widened_by`` what widened it beyond the gearbox type's term: the state's flags that carry a term, and
    ``gearbox_without_truth``. ``phases`` holds each NEDC phase's own interval (UDC, EUDC), of the same form
    without phases of its own.
    """

    interval_g_km: tuple[float, float]
    sigma_g_km: float
    variance_shares: dict[str, float]
    structural_sigma_g_km: float
    calibration_state: CalibrationState | None = None
    widened_by: tuple[str, ...] = ()
    phases: dict[str, CycleUncertainty] = field(default_factory=dict)


@dataclass(frozen=True)
class CycleResult:
    """A simulated cycle: combined and per-phase CO2 and the 1 Hz series behind them.

    ``series`` holds at least ``times_s``, ``velocity_kmh``, ``gear``, ``engine_speed_rpm``,
    ``engine_power_kw``, ``coolant_temperature_c``, ``state_of_charge_pct``, ``engine_on`` and
    ``co2_g_s``.
    """

    name: str
    co2_g_km: float
    phases_g_km: dict[str, float]
    distance_km: float
    series: dict[str, np.ndarray]
    fuel_l_100km: float | None = None
    declared_co2_g_km: float | None = None
    uncertainty: CycleUncertainty | None = None


@dataclass(frozen=True)
class FitQuality:
    """How well one calibrated submodel reproduces its measurement, against a stated limit."""

    submodel: str
    metric: str
    value: float
    limit: float
    passed: bool
    detail: str = ""  # what else failed the check, beyond its metric (the CO2 fit: parameters at their bounds)


@dataclass(frozen=True)
class CalibrationReport:
    """The outcome of calibrating all submodels on one WLTP test.

    ``parameters`` are the identified scalars (CO2 parameters a, b, c, a2, l, l2, t, idle speed,
    dynamic radius …); ``series`` holds measured and simulated WLTP series for comparison plots
    (``engine_speed_measured_rpm``, ``engine_speed_simulated_rpm``, ``coolant_measured_c``,
    ``coolant_simulated_c``, ``co2_identified_g_s``, ``co2_simulated_g_s``). ``load_signal_used`` says
    whether the engine-load column shaped the fuel map; ``load_signal_note`` why a given column was left out
    (empty where none was given or it was used).
    """

    cycle: str
    parameters: dict[str, float]
    quality: tuple[FitQuality, ...]
    series: dict[str, np.ndarray]
    warnings: tuple[str, ...] = ()
    load_signal_used: bool = True
    load_signal_note: str = ""


@dataclass(frozen=True)
class CorrelationResult:
    """The correlation of one interpolation family.

    ``nedc_h``/``nedc_l`` are the predicted NEDC values (declared-equivalent, i.e. with Ki applied);
    ``wltp_h``/``wltp_l`` the self-prediction on the theoretical WLTC; a vehicle a one-vehicle family
    lacks is ``None``. ``deviation_pct`` maps ``nedc_h``/``nedc_l`` to ``(predicted / declared − 1) · 100``,
    or ``None`` without a declared value or a prediction.
    ``failures`` lists every fit that missed its quality limit, with the reason: a non-empty tuple
    means the result must not be trusted blindly.
    """

    model_version: str
    nedc_h: CycleResult | None
    wltp_h: CycleResult | None
    calibrations: dict[str, CalibrationReport]
    deviation_pct: dict[str, float | None]
    nedc_l: CycleResult | None = None
    wltp_l: CycleResult | None = None
    wltp_m: CycleResult | None = None
    extra_cycles: tuple[CycleResult, ...] = ()
    failures: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
