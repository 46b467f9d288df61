"""The regulatory input model: one interpolation family's WLTP tests, NEDC targets and vehicle data.

This is the canonical form of an input (the JSON form of the API is exactly this model), whichever
format it arrived in. Units are part of every field name. Field bounds are physical plausibility
ranges: CO2MPAS itself only checks signs (model notes §1.2), so the bounds here are deliberately
wide and meant to catch typing and unit mistakes, not to judge a vehicle.

Time series are 1-D float numpy arrays from the reader to simcore (JSON: arrays of numbers). Their
content rules (1 Hz, ascending, finite, cycle length…) live in ``rules.py`` so that every problem is
reported at once with its index.
"""

from __future__ import annotations

import numbers
import re
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    JsonValue,
    WithJsonSchema,
    field_validator,
)
from pydantic_core import core_schema

from app.inputs.errors import shown
from simcore.fuels import canonical_fuel_type
from simcore.wheels import TyreCodeError, parse_tyre_code

MAX_SERIES_LENGTH = 20_000
"""No test of interest is longer than a WLTC (1800 s) or an extra cycle of a few hours at 1 Hz."""

# Official formats of the vehicle (interpolation) family id, model notes §1.2: the v1.7 form
# IP-nn-WMI-yyyy-nnnn (also RL/RM/PR families) and the v2+ form IP-<2..15>-<3>-<0|1>.
FAMILY_ID_PATTERNS = (
    re.compile(r"^(IP|RL|RM|PR)-\d{2}-\w{2,3}-\d{4}-\d{4}$"),
    re.compile(r"^IP-[A-Z0-9_]{2,15}-[A-Z0-9_]{3}-[01]$"),
)
FAMILY_ID_FORMAT = "IP-nn-XXX-yyyy-nnnn (or RL/RM/PR-…), or IP-<2-15 chars>-<3 chars>-<0|1>"

# Names of the template and of CO2MPAS's fuel table that mean a simcore fuel type.
_FUEL_ALIASES = {"biomethane": "NG", "ng or biomethane": "NG", "e85": "ethanol", "ethanol(e85)": "ethanol"}


_PLAIN_NUMBER_TYPES = frozenset((float, int))


def _as_float_array(value: Any) -> np.ndarray:
    """A 1-D float array from a list of numbers or a numeric numpy array (the readers' and Python
    callers' form); a clear error otherwise.

    Booleans and strings are refused even though numpy would convert them: a "1" in a speed column
    is a broken file, not a speed. NaN and inf pass here and are reported with their index by the
    series rules.
    """
    if isinstance(value, np.ndarray):
        if value.ndim != 1:
            raise ValueError(f"an array of shape {value.shape} is not a 1-D series")
        if value.dtype.kind not in "iuf":
            raise ValueError(f"an array of {value.dtype} is not a series of numbers")
        return _within_length(value.astype(float, copy=False))
    if isinstance(value, list | tuple):
        # checking the set of element types is >10 times faster than isinstance on each element (a case
        # has ~40 000 samples); anything but floats and ints (bool is an int) gets the full check
        if not set(map(type, value)) <= _PLAIN_NUMBER_TYPES:
            for index, item in enumerate(value):
                if isinstance(item, bool) or not isinstance(item, numbers.Real):
                    raise ValueError(f"{shown(item)} at [{index}] is not a number")
        array = np.asarray(value, dtype=float)
        if array.ndim != 1:
            raise ValueError("a nested list is not a flat list of numbers")
        return _within_length(array)
    raise ValueError(f"{shown(value)} is not a list of numbers")


def _json_numbers_as_array(values: list[float]) -> np.ndarray:
    return _within_length(np.asarray(values, dtype=float))


def _within_length(array: np.ndarray) -> np.ndarray:
    if array.size > MAX_SERIES_LENGTH:
        raise ValueError(f"{array.size} samples are more than the limit of {MAX_SERIES_LENGTH}")
    return array


def _array_to_list(array: np.ndarray) -> list[float]:
    return array.tolist()


class _SeriesSchema:
    """How pydantic reads and writes a ``Series``.

    From JSON, pydantic-core checks the numbers itself while it parses them (strict: a boolean or a
    string is no number; NaN and inf pass, as above), about 1 ms less per case than checking the
    parsed list in Python; an input refused this way is read again from Python objects
    (``jsonform.build_case``), where ``_as_float_array`` says what is wrong in one message a series.
    """

    @classmethod
    def __get_pydantic_core_schema__(cls, source: Any, handler: Any) -> core_schema.CoreSchema:
        json_numbers = core_schema.list_schema(core_schema.float_schema(strict=True, allow_inf_nan=True))
        return core_schema.json_or_python_schema(
            json_schema=core_schema.no_info_after_validator_function(_json_numbers_as_array, json_numbers),
            python_schema=core_schema.no_info_plain_validator_function(_as_float_array),
            # a Python dump keeps the arrays (written by orjson's numpy encoder, ~10 times faster than lists)
            serialization=core_schema.plain_serializer_function_ser_schema(
                _array_to_list, return_schema=core_schema.list_schema(core_schema.float_schema()), when_used="json"
            ),
        )


Series = Annotated[
    np.ndarray,
    _SeriesSchema,
    WithJsonSchema({"type": "array", "items": {"type": "number"}, "maxItems": MAX_SERIES_LENGTH}),
]
"""A 1 Hz time series: a numpy float array in Python (also in ``model_dump()``), an array of numbers in JSON."""


Ratios = Annotated[list[Annotated[float, Field(gt=0, allow_inf_nan=False)]], Field(max_length=64)]


class _Model(BaseModel):
    model_config = ConfigDict(
        extra="forbid", frozen=True, arbitrary_types_allowed=True, strict=False, allow_inf_nan=False
    )


class FuelInput(_Model):
    """The test fuel. LHV and carbon content default to the fuel type's table values when absent."""

    fuel_type: str = Field(description="gasoline, diesel, LPG, NG, ethanol, biodiesel, methanol, propane")
    lower_heating_value_kj_kg: float | None = Field(None, ge=15_000, le=60_000, description="kJ/kg")
    heating_value_kwh_l: float | None = Field(None, gt=0, le=15, description="kWh/l (Table A6.App2/1)")
    carbon_content_pct: float | None = Field(None, ge=30, le=100, description="% mass")
    rcb_willans_factor_gco2_mj: float | None = Field(None, gt=0, le=400, description="g CO2/MJ")

    @field_validator("fuel_type", mode="before")
    @classmethod
    def _known_fuel(cls, value: Any) -> str:
        if not isinstance(value, str):
            raise ValueError(f"{shown(value)} is not a fuel name")
        try:
            return canonical_fuel_type(_FUEL_ALIASES.get(value.strip().lower(), value))
        except ValueError as error:  # simcore names the field, which the error's place names already
            raise ValueError(str(error).removeprefix("fuel_type ")) from None


class EngineInput(_Model):
    """The combustion engine. Idle speed, idle fuel and the full-load (T1) map are identified when absent."""

    ignition_type: Literal["positive", "compression"] | None = None
    is_turbo: bool = False
    capacity_cc: float = Field(ge=50, le=10_000)
    stroke_mm: float = Field(ge=20, le=250)
    n_cylinders: int | None = Field(None, ge=1, le=16)
    max_power_kw: float = Field(
        ge=3, le=1_000, description="rated (maximum net) power, kW; from an input without it, the T1 map's peak"
    )
    speed_at_max_power_rpm: float = Field(ge=1_000, le=12_000, description="from the T1 map's peak likewise")
    idle_speed_rpm: float | None = Field(None, ge=300, le=2_000, description="hot idle, rpm")
    idle_fuel_consumption_g_s: float | None = Field(None, gt=0, le=5, description="hot idle, S/S off, g/s")
    full_load_speeds_rpm: Annotated[
        list[Annotated[float, Field(ge=0, le=15_000)]], Field(max_length=500)
    ] = []
    full_load_powers_kw: Annotated[
        list[Annotated[float, Field(ge=-50, le=1_000)]], Field(max_length=500)
    ] = []


class DrivetrainInput(_Model):
    """Gearbox, final drive and tyres. Gear ratios are identified from the WLTP data when absent."""

    gearbox_type: Literal["manual", "automatic", "cvt"]
    gear_ratios: Ratios = []
    final_drive_ratio: float | None = Field(None, gt=0.5, le=20)
    final_drive_ratios: Ratios = []
    tyre_code: str = Field(max_length=40)
    has_torque_converter: bool | None = Field(None, description="default: true for automatic gearboxes")
    n_wheel_drive: Literal[2, 4] = Field(2, description="driven wheels of every test that does not give its own")
    has_gearbox_thermal_management: bool = False

    @field_validator("gearbox_type", mode="before")
    @classmethod
    def _lower(cls, value: Any) -> Any:
        return value.strip().lower() if isinstance(value, str) else value

    @field_validator("tyre_code")
    @classmethod
    def _iso_tyre_code(cls, value: str) -> str:
        try:
            parse_tyre_code(value)
        except TyreCodeError as error:
            raise ValueError(str(error).removeprefix("tyre_code ")) from None  # as for the fuel type
        return value.strip()


class ElectricsInput(_Model):
    """Low-voltage system: service battery and alternator."""

    service_battery_capacity_ah: float = Field(ge=5, le=1_000)
    service_battery_nominal_voltage_v: float = Field(12.0, ge=6, le=60)
    alternator_nominal_voltage_v: float | None = Field(
        None, ge=6, le=60, description="default: the service battery nominal voltage"
    )
    alternator_nominal_power_kw: float = Field(gt=0, le=30)
    alternator_efficiency: float | None = Field(None, gt=0, le=1, description="default 0.67")


class TechnologiesInput(_Model):
    """Declared technologies (the template's booleans) and the Ki factor of regenerating systems."""

    has_start_stop: bool = False
    start_stop_activation_time_s: float | None = Field(None, ge=0, le=1_800)
    has_energy_recuperation: bool = False
    has_engine_idle_coasting: bool = False
    has_engine_off_coasting: bool = False
    fuel_saving_at_strategy: bool | None = None
    has_periodically_regenerating_systems: bool = False
    ki_multiplicative: float | None = Field(None, ge=1, le=2)
    ki_additive_g_km: float | None = Field(None, ge=0, le=100)
    has_variable_valve_actuation: bool = False
    has_cylinder_deactivation: bool = False
    active_cylinder_ratios: Annotated[list[Annotated[float, Field(gt=0, le=1)]], Field(max_length=16)] = []
    has_lean_burn: bool = False
    has_exhaust_gas_recirculation: bool | None = Field(None, description="default: true for diesel/biodiesel")
    has_selective_catalytic_reduction: bool = False
    has_nox_storage_catalyst: bool = False
    has_particulate_filter: bool = False
    has_direct_injection: bool = False


class RoadLoadInput(_Model):
    """Dyno setting of one test: inertia (test mass, no rotating-mass correction) and F = f0 + f1·v + f2·v²."""

    test_mass_kg: float = Field(ge=400, le=5_000)
    mass_running_order_kg: float | None = Field(None, ge=300, le=5_000)
    f0_n: float = Field(ge=0, le=2_000)
    f1_n_per_kmh: float = Field(ge=-5, le=10)
    f2_n_per_kmh2: float = Field(ge=0, le=0.5)


class WltpBagCo2(_Model):
    """Measured bag CO2 per WLTP phase: uncorrected, not rounded (not RCB-corrected), g/km."""

    low: float = Field(gt=0, le=2_000)
    medium: float = Field(gt=0, le=2_000)
    high: float = Field(gt=0, le=2_000)
    extra_high: float = Field(gt=0, le=2_000)


class WltpTargets(_Model):
    """Declared and combined values of a WLTP test: compared with, never fed to the model."""

    co2_emission_value_g_km: float | None = Field(None, gt=0, le=2_000)
    corrected_co2_emission_value_g_km: float | None = Field(None, gt=0, le=2_000)
    declared_co2_emission_value_g_km: float | None = Field(None, gt=0, le=2_000)
    fuel_consumption_l_100km: float | None = Field(None, gt=0, le=100)
    fuel_consumed_l: float | None = Field(None, gt=0, le=100)


class WltpSeries(_Model):
    """The 1 Hz signals of a WLTP test.

    ``velocity_kmh`` is the dyno speed; ``obd_velocity_kmh`` the vehicle's own (at least one is
    needed). ``gears`` are the theoretical WLTP gears (manual gearboxes). Currents: alternator
    negative while delivering, battery positive while charging. ``engine_load_pct`` is the OBD
    calculated engine load. ``bag_phases`` labels each sample with its bag (one contiguous block each).
    """

    times_s: Series
    velocity_kmh: Series | None = None
    obd_velocity_kmh: Series | None = None
    engine_speed_rpm: Series
    coolant_temperature_c: Series
    gears: Series | None = None
    bag_phases: Series | None = None
    engine_load_pct: Series | None = None
    alternator_current_a: Series | None = None
    battery_current_a: Series | None = None


WheelDrive = Annotated[
    Literal[2, 4] | None,
    Field(description="driven wheels in this test (a 4WD car may be tested 2WD); default: the drivetrain's"),
]


class WltpTest(_Model):
    """One measured WLTP test (vehicle H, L or M)."""

    road_load: RoadLoadInput
    n_wheel_drive: WheelDrive = None
    n_dyno_axes: Literal[1, 2] | None = Field(None, description="default: 1 when this test drives 2 wheels, 2 for 4")
    initial_temperature_c: float | None = Field(None, ge=-30, le=50, description="default 23 °C")
    bag_co2_g_km: WltpBagCo2
    rcb_correction: bool | None = None
    has_capped_velocity: bool | None = None
    maximum_velocity_range: str | None = Field(None, max_length=10, description='"0".."150" or ">150"')
    targets: WltpTargets = WltpTargets()
    series: WltpSeries

    @field_validator("maximum_velocity_range", mode="before")
    @classmethod
    def _velocity_range(cls, value: Any) -> Any:
        if isinstance(value, bool):
            raise ValueError(f"{shown(value)} is not an integer velocity up to 150 km/h or '>150'")
        if isinstance(value, int | float) and float(value).is_integer():
            value = str(int(value))
        if isinstance(value, str):
            value = value.strip()
            if value != ">150" and not (value.isdigit() and 0 < int(value) <= 150):
                raise ValueError(f"{value!r} is not an integer velocity up to 150 km/h or '>150'")
        return value


class NedcTrace(_Model):
    """A speed trace given for an NEDC (template sheets ``NEDC-H``/``NEDC-L``); gears only for manual."""

    times_s: Series
    velocity_kmh: Series
    gears: Series | None = None


class NedcTest(_Model):
    """An NEDC to predict: its dyno setting (inertia class, road load) and the declared value."""

    road_load: RoadLoadInput
    n_wheel_drive: WheelDrive = None
    declared_co2_g_km: float | None = Field(None, gt=0, le=2_000, description="Ki- and ATCT-corrected")
    trace: NedcTrace | None = None


class ExtraCycle(_Model):
    """Engineering mode only: another cycle to simulate with the calibrated models."""

    name: str = Field(min_length=1, max_length=40)
    road_load: RoadLoadInput
    times_s: Series
    velocity_kmh: Series
    phase_names: Annotated[list[str], Field(min_length=1, max_length=20)]
    phase_bounds_s: Annotated[list[float], Field(min_length=2, max_length=21)]
    initial_temperature_c: float = Field(ge=-30, le=50)
    initial_state_of_charge_pct: float = Field(ge=0, le=100)
    n_dyno_axes: Literal[1, 2] = 1
    gears: Series | None = None


class EngineeringInputs(_Model):
    """Inputs the regulation does not allow (model notes §1.4): rejected in TA mode, dropped in
    declaration mode, used in engineering mode (results are then marked as engineering results).

    ``other_inputs`` keeps any other model input by its CO2MPAS name (e.g. ``co2_params``,
    ``initial_state_of_charge``); this model has no use for them and says so in a warning.
    """

    fuel_density_g_l: float | None = Field(None, ge=300, le=1_200)
    extra_cycles: Annotated[list[ExtraCycle], Field(max_length=10)] = []
    other_inputs: Annotated[dict[str, JsonValue], Field(max_length=500)] = {}

    def names(self) -> list[str]:
        """The names of the inputs actually given, for messages."""
        given = ["fuel_density_g_l"] if self.fuel_density_g_l is not None else []
        given += [f"extra_cycles[{cycle.name}]" for cycle in self.extra_cycles]
        return given + sorted(self.other_inputs)


class CaseInput(_Model):
    """One interpolation family: vehicle data, and the WLTP test and the NEDC to predict of vehicle H, of
    vehicle L, or of both. A one-vehicle family gives H or L alone (the other one's sections null);
    each vehicle given needs both its WLTP test and its NEDC. Vehicle M: its WLTP test only."""

    input_version: str | None = Field(None, max_length=20)
    vehicle_family_id: str | None = Field(None, max_length=40, description=FAMILY_ID_FORMAT)
    fuel: FuelInput
    engine: EngineInput
    drivetrain: DrivetrainInput
    electrics: ElectricsInput
    technologies: TechnologiesInput = TechnologiesInput()
    wltp_h: WltpTest | None = None
    wltp_l: WltpTest | None = None
    wltp_m: WltpTest | None = None
    nedc_h: NedcTest | None = None
    nedc_l: NedcTest | None = None
    engineering: EngineeringInputs | None = None

    @field_validator("vehicle_family_id", mode="before")
    @classmethod
    def _official_family_id(cls, value: Any) -> Any:
        if value is None:
            return None
        if not isinstance(value, str):
            raise ValueError(f"{shown(value)} is not text in the format {FAMILY_ID_FORMAT}")
        value = value.strip()
        if not any(pattern.match(value) for pattern in FAMILY_ID_PATTERNS):
            raise ValueError(f"{value!r} is not an official vehicle family id ({FAMILY_ID_FORMAT})")
        return value

    def wltp_tests(self) -> dict[str, WltpTest]:
        """The WLTP tests present, by cycle name (``WLTP-H`` …)."""
        tests = {"WLTP-H": self.wltp_h, "WLTP-L": self.wltp_l, "WLTP-M": self.wltp_m}
        return {name: test for name, test in tests.items() if test is not None}

    def nedc_tests(self) -> dict[str, NedcTest]:
        tests = {"NEDC-H": self.nedc_h, "NEDC-L": self.nedc_l}
        return {name: test for name, test in tests.items() if test is not None}
