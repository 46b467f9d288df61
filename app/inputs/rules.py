"""Validation rules beyond the field types: modes, mandatory inputs, time series, and the hard rules.

* Vehicles: a family is vehicle H, vehicle L or both (one-vehicle families are allowed), each with
  its WLTP test and its NEDC (``check_vehicles``).
* Modes (model notes §1.5): ``ta`` rejects every input outside the regulatory whitelist (§1.4) by
  name and requires the vehicle family id; ``declaration`` drops those inputs with a warning;
  ``engineering`` keeps them.
* Mandatory inputs: what simcore cannot run without is required in every mode (the schema's required
  fields). The v3 TA mandatory list (§1.6) also names inputs the model can identify or default: LHV,
  carbon content, ignition type, idle speed, idle fuel consumption, number of cylinders, gear ratios,
  the T1 map, alternator voltage and efficiency, initial temperature. The official demo
  (``co2mpas_conventional_ta.xlsx``, a valid TA input for the official 4.x tool) lacks all of them,
  so they are **warnings** ("default applied" / "identified") in every mode rather than TA errors.
  Kept as TA errors from the v3 list: the family id, the NEDC-H declared value (NEDC-L's in a family
  of vehicle L alone), the theoretical WLTP gears of a manual gearbox (of that same vehicle), Ki for a vehicle with a periodically regenerating system, and the OBD
  velocity and current series (``TA_SERIES``).
* Time series: 1 Hz, ascending, starting at 0 s, no gaps, finite, the length of the vehicle's WLTC,
  velocities ≥ 0 (OBD velocity ≥ −1 km/h, the CO2MPAS tolerance for sensor noise), bag phases
  contiguous.
* Hard rules (§1.6): cylinder deactivation ⇔ ≥ 2 active-cylinder ratios; Ki > 1 needs a periodically
  regenerating system; multiplicative and additive Ki are exclusive; NEDC gears only for manual;
  lean burn only and SCR never with positive ignition (VVA with compression ignition: a warning, as in
  v4); no torque converter with a manual gearbox. An idle speed below the T1 map's first speed, an
  error in v4, is a warning here: the model extends the curve down to idle. A map below whose first
  speed a WLTP test runs more than ``MAX_SHARE_BELOW_FULL_LOAD_MAP`` of its seconds is an error: the
  extension would stand in for the curve where the vehicle drives. The current sign rule and the
  physical bounds of each sample are data-quality checks (``quality.py``, ``plausibility.py``).

Each error's message says what is wrong with the value found and never names its place, which the
locator gives (``errors.py``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from app.inputs.errors import InputError, InputWarning, shown
from app.inputs.excel import CYCLE_KEYS
from app.inputs.schema import FAMILY_ID_FORMAT, CaseInput, EngineeringInputs, ExtraCycle, NedcTest, WltpTest
from simcore import cycles
from simcore.engine import full_load_extended_to_idle

Locate = Callable[..., str]
COMPRESSION_FUELS = {"diesel", "biodiesel"}
UNBOUNDED_VELOCITY_KMH = 200.0  # stands for ">150" or not given: above every class limit
NEDC_TRACE_TOLERANCE_KMH = 2.0
NEDC_SAMPLES = int(cycles.NEDC_PHASE_BOUNDS_S[-1]) + 1

MAX_SHARE_BELOW_FULL_LOAD_MAP = 0.25
"""The largest share of a WLTP test's running seconds (engine speed above 0) that may lie below the T1
map's first speed, where the model extends the curve at the torque of that first point.

Below the first speed the curve is a guess, harmless where the engine idles (no load, the curve unused)
and a guess at the vehicle's behaviour where it drives. An engine without start-stop idles for 13 % of
the WLTC (its standstills) and more while the car coasts declutched: in the demo, the 24 dev cases and
the JRC demos, the seconds within 10 % of the idle speed are at most 19.9 % of the running seconds
(jrc-demo-5; dev case 023: 19.8 %; with start-stop 3-12 %). The official demo-5, whose map starts at
900 rpm for an 800 rpm idle, the gap the official tool reads too, leaves 20.0 % below it (361 of
1801 s), nearly all idling. 25 % is that idle share and 5 % more, a minute and a half of a 30-minute
test driven on an extrapolated curve; a map from 1500 rpm leaves 66 % of demo-5's seconds below it,
from 1300 rpm 41 %, from 1200 rpm 29 %."""


# Series of the v3 TA mandatory list that the official demo carries: required in TA mode. The OBD
# engine load is on that list too but missing from the demo's WLTP-H, so it stays a warning.
TA_SERIES = {
    "obd_velocity_kmh": ("OBD velocity", "obd_velocities"),
    "alternator_current_a": ("alternator current", "alternator_currents"),
    "battery_current_a": ("service battery current", "service_battery_currents"),
}


class Findings:
    """Errors and warnings collected by the rules, with the locator that names their place."""

    def __init__(self, locate: Locate):
        self.locate = locate
        self.errors: list[InputError] = []
        self.warnings: list[InputWarning] = []

    def error(self, path: str, value: object, rule: str, message: str, index: int | None = None) -> None:
        self.errors.append(InputError(self.locate(path, index), value, rule, message))

    def warn(self, path: str, code: str, message: str, value: float | None = None, index: int | None = None) -> None:
        self.warnings.append(InputWarning(self.locate(path, index), code, message, value))


def apply_mode(case: CaseInput, mode: str, findings: Findings) -> CaseInput:
    """Reject (ta), drop (declaration) or keep (engineering) the inputs outside the whitelist."""
    extra = case.engineering
    names = extra.names() if extra is not None else []
    if not names:
        return case.model_copy(update={"engineering": None}) if extra is not None else case
    if mode == "ta":
        for name in names:
            value = _engineering_value(extra, name)
            findings.error(f"engineering.{_engineering_path(name)}", value, "ta_whitelist",
                           f"{shown(value)} is given for an input the regulation does not allow in type-approval "
                           "mode; remove it, or use declaration or engineering mode.")
        return case
    if mode == "declaration":
        findings.warn("engineering", "dropped_input",
                      f"Inputs outside the declaration whitelist were dropped: {', '.join(names)}.")
        return case.model_copy(update={"engineering": None})
    unused = sorted(extra.other_inputs)
    if unused:
        findings.warn("engineering.other_inputs", "unused_input",
                      f"Engineering inputs this model does not use: {', '.join(unused)}.")
    return case


def _engineering_value(extra: EngineeringInputs, name: str) -> object:
    """What the input gave for one of ``extra.names()``: a number, text, or a structure by its size."""
    if name == "fuel_density_g_l":
        return extra.fuel_density_g_l
    if name.startswith("extra_cycles["):
        return name.removeprefix("extra_cycles[").removesuffix("]")
    value = extra.other_inputs[name]
    return shown(value) if isinstance(value, dict | list) else value


def _engineering_path(name: str) -> str:
    if name == "fuel_density_g_l":
        return name
    if name.startswith("extra_cycles["):
        return "extra_cycles"
    return f"other_inputs.{name}"


VEHICLE_SECTIONS = ("wltp_h", "nedc_h", "wltp_l", "nedc_l")
"""The sections of the two vehicles of a family: a vehicle is its WLTP test and its NEDC."""


def check_vehicles(present: dict[str, bool], findings: Findings) -> None:
    """A family is vehicle H, vehicle L or both (the regulation allows an interpolation family of one
    vehicle), each with its WLTP test (to calibrate on) and its NEDC (to predict); ``present`` tells
    for each of ``VEHICLE_SECTIONS`` whether the input gives it."""
    if not present["wltp_h"] and not present["wltp_l"]:
        findings.error("wltp_h", None, "vehicle_required",
                       "no WLTP test is given: a family needs the WLTP test and the NEDC of vehicle H, of vehicle "
                       "L, or of both (a one-vehicle family).")
        return
    for vehicle in ("H", "L"):
        wltp, nedc = f"wltp_{vehicle.lower()}", f"nedc_{vehicle.lower()}"
        if present[wltp] and not present[nedc]:
            findings.error(nedc, None, "vehicle_pair",
                           f"missing, while the WLTP test of vehicle {vehicle} is given: the vehicle needs its NEDC "
                           "(inertia class and road load) as well to be correlated.")
        elif present[nedc] and not present[wltp]:
            findings.error(wltp, None, "vehicle_pair",
                           f"missing, while the NEDC of vehicle {vehicle} is given: the vehicle needs its WLTP test "
                           "as well, to calibrate its model on.")


def check_mandatory(case: CaseInput, mode: str, findings: Findings) -> None:
    """TA requirements (errors) and the v3 mandatory items the model identifies or defaults (warnings)."""
    ta = mode == "ta"
    if ta and case.vehicle_family_id is None:
        findings.error("vehicle_family_id", None, "ta_required",
                       f"a vehicle family id is required in type-approval mode (format {FAMILY_ID_FORMAT}).")
    declared_required = "NEDC-H" if case.nedc_h is not None else "NEDC-L"
    required_test = case.nedc_tests().get(declared_required)
    if ta and required_test is not None and required_test.declared_co2_g_km is None:
        family = "" if declared_required == "NEDC-H" else ", of this family of vehicle L alone,"
        findings.error(f"{CYCLE_KEYS[declared_required]}.declared_co2_g_km", None, "ta_required",
                       f"the declared NEDC CO2 value{family} is required in type-approval mode.")
    technologies = case.technologies
    if technologies.has_periodically_regenerating_systems and (
        technologies.ki_multiplicative is None and technologies.ki_additive_g_km is None
    ):
        message = "A periodically regenerating system is declared but no Ki factor (multiplicative or additive)"
        if ta:
            findings.error("technologies.ki_multiplicative", None, "ta_required", message + ".")
        else:
            findings.warn("technologies.ki_multiplicative", "default_applied", message + "; Ki = 1 is used.")
    calibrating_cycle = "WLTP-H" if case.wltp_h is not None else "WLTP-L"
    for cycle, test in case.wltp_tests().items():
        key = CYCLE_KEYS[cycle]
        if case.drivetrain.gearbox_type == "manual" and test.series.gears is None:
            message = (f"{cycle}: the theoretical WLTP gears (target.calibration.gears) of a manual gearbox "
                       "are not given")
            if ta and cycle == calibrating_cycle:
                findings.error(f"{key}.series.gears", None, "ta_required",
                               "the theoretical WLTP gears of a manual gearbox are required in type-approval mode.")
            else:
                findings.warn(f"{key}.series.gears", "identified", message + "; gears are identified from the "
                              "engine speed to velocity ratio.")
        for name, (words, template_id) in TA_SERIES.items():
            if getattr(test.series, name) is None:
                if ta:
                    findings.error(f"{key}.series.{name}", None, "ta_required",
                                   f"the {words} series is required in type-approval mode (v3 TA list).")
                else:
                    findings.warn(f"{key}.series.{name}", "missing_series",
                                  f"{cycle}: no {words} ({template_id}) series; the model does without it.")
        if test.series.engine_load_pct is None:
            findings.warn(f"{key}.series.engine_load_pct", "missing_series",
                          f"{cycle}: no OBD calculated engine load (co2_normalization_references); the fuel "
                          "map is fitted on the bags alone, its speed and load shape held at its priors.")
        if test.initial_temperature_c is None:
            findings.warn(f"{key}.initial_temperature_c", "default_applied",
                          f"{cycle}: no initial temperature (calibration.initial_temperature); 23 °C is used.")
    _default_warnings(case, findings)


def _default_warnings(case: CaseInput, findings: Findings) -> None:
    fuel, engine, drivetrain, electrics = case.fuel, case.engine, case.drivetrain, case.electrics
    defaults = [
        ("fuel.lower_heating_value_kj_kg", fuel.lower_heating_value_kj_kg,
         f"no fuel lower heating value; the {fuel.fuel_type} table value is used"),
        ("fuel.carbon_content_pct", fuel.carbon_content_pct,
         f"no fuel carbon content; the {fuel.fuel_type} table value is used"),
        ("engine.ignition_type", engine.ignition_type, f"no ignition type; it follows from the fuel ({fuel.fuel_type})"),
        ("engine.n_cylinders", engine.n_cylinders, "no number of cylinders; 4 is assumed"),
        ("electrics.alternator_nominal_voltage_v", electrics.alternator_nominal_voltage_v,
         "no alternator nominal voltage; the service battery nominal voltage is used"),
        ("electrics.alternator_efficiency", electrics.alternator_efficiency,
         "no alternator efficiency; the CO2MPAS default 0.67 is used"),
    ]
    identified = [
        ("engine.idle_speed_rpm", engine.idle_speed_rpm, "no idle speed; it is identified from the WLTP data"),
        ("engine.idle_fuel_consumption_g_s", engine.idle_fuel_consumption_g_s,
         "no idle fuel consumption; it is identified by the CO2 calibration"),
        ("drivetrain.gear_ratios", drivetrain.gear_ratios or None,
         "no gear box ratios; they are identified from the engine speed to velocity ratio"),
        ("engine.full_load_speeds_rpm", engine.full_load_speeds_rpm or None,
         "no full-load (T1) map; the normalised curve of the ignition type scaled to the rated power is used"),
    ]
    if case.technologies.has_start_stop and case.technologies.start_stop_activation_time_s is None:
        defaults.append(("technologies.start_stop_activation_time_s", None,
                         "start-stop without an activation time; 30 s is used"))
    for path, value, message in defaults:
        if value is None:
            findings.warn(path, "default_applied", message[0].upper() + message[1:] + ".")
    for path, value, message in identified:
        if value is None:
            findings.warn(path, "identified", message[0].upper() + message[1:] + ".")


def expected_wltc_class(case: CaseInput, test: WltpTest) -> str:
    """The WLTC class of the vehicle (GTR 15 Annex 1 §2) from the rated power and the mass in running
    order (the test mass when that is missing) and the declared maximum velocity range."""
    mass = test.road_load.mass_running_order_kg or test.road_load.test_mass_kg
    power_to_mass = cycles.power_to_mass_ratio_w_per_kg(case.engine.max_power_kw, mass)
    return cycles.wltc_class(power_to_mass, maximum_velocity_kmh(test) or UNBOUNDED_VELOCITY_KMH)


def maximum_velocity_kmh(test: WltpTest) -> float | None:
    """The declared maximum speed, where the input gives one below the open-ended ">150" range."""
    velocity_range = test.maximum_velocity_range
    return None if velocity_range in (None, ">150") else float(velocity_range)


def check_series(case: CaseInput, findings: Findings) -> None:
    """The WLTP series and the NEDC traces: sampling, order, gaps, finiteness, length, signs, phases."""
    for cycle, test in case.wltp_tests().items():
        key = CYCLE_KEYS[cycle]
        wltc = cycles.wltc(expected_wltc_class(case, test))
        _check_wltp_series(cycle, key, test, len(wltc.times_s), wltc.name, findings)
    for cycle, test in case.nedc_tests().items():
        if test.trace is not None:
            _check_nedc_trace(case, cycle, CYCLE_KEYS[cycle], test, findings)
    if case.engineering is not None:
        for index, extra in enumerate(case.engineering.extra_cycles):
            _check_extra_cycle(f"engineering.extra_cycles.{index}", extra, findings)


def _check_extra_cycle(base: str, extra: ExtraCycle, findings: Findings) -> None:
    """An engineering cycle: any length, otherwise the same series rules; phases inside the trace."""
    times = extra.times_s
    if times.size < 2:
        findings.error(f"{base}.times_s", times.size, "cycle_length",
                       f"{times.size} sample(s) are too few: a cycle needs at least 2.")
        return
    _check_times(f"{base}.times_s", times, times.size, extra.name, findings)
    for name in ("velocity_kmh", "gears"):
        values = getattr(extra, name)
        if values is None:
            continue
        if values.size != times.size:
            _unequal_length(f"{base}.{name}", values, times, findings)
        elif _finite(f"{base}.{name}", values, findings):
            _at_least(f"{base}.{name}", values, 0.0, times, findings)
    bounds = extra.phase_bounds_s
    if len(bounds) != len(extra.phase_names) + 1:
        findings.error(f"{base}.phase_bounds_s", len(bounds), "phase_bounds",
                       f"{len(bounds)} bounds for {len(extra.phase_names)} phases: they need "
                       f"{len(extra.phase_names) + 1}.")
    elif np.any(np.diff(bounds) <= 0) or bounds[0] < times[0] or bounds[-1] > times[-1]:
        findings.error(f"{base}.phase_bounds_s", bounds, "phase_bounds",
                       f"{bounds} do not ascend within the trace ({times[0]:g}-{times[-1]:g} s), as phase bounds "
                       "must.")


def _check_times(path: str, times: np.ndarray, expected_samples: int | None, cycle_name: str,
                 findings: Findings) -> bool:
    """1 Hz from 0 s, ascending, no gaps, the cycle's length (unless ``None``). Returns whether the
    time base is sound."""
    sound = True
    bad = np.flatnonzero(~np.isfinite(times))
    if bad.size:
        findings.error(path, times[bad[0]].item(), "finite", f"{times[bad[0]]:g} is not a time in seconds.", bad[0])
        return False
    if times.size and abs(times[0]) > 1e-6:
        findings.error(path, times[0].item(), "starts_at_zero", f"Times must start at 0 s, not {times[0]:g} s.", 0)
        sound = False
    steps = np.diff(times)
    backwards = np.flatnonzero(steps <= 0)
    if backwards.size:
        index = int(backwards[0]) + 1
        findings.error(path, times[index].item(), "ascending",
                       f"{times[index]:g} s follows {times[index - 1]:g} s: times must ascend "
                       f"({backwards.size} such place{'s' if backwards.size > 1 else ''}).", index)
        return False
    off_grid = np.flatnonzero(np.abs(steps - 1.0) > 1e-6)
    if off_grid.size:
        index = int(off_grid[0]) + 1
        findings.error(path, times[index].item(), "sampling_1hz",
                       f"{times[index]:g} s follows {times[index - 1]:g} s: series must be sampled at 1 Hz without "
                       f"gaps ({off_grid.size} irregular step{'s' if off_grid.size > 1 else ''}).", index)
        sound = False
    if expected_samples is not None and times.size != expected_samples:
        span = f" ({times[0]:g}-{times[-1]:g} s)" if times.size else ""
        findings.error(path, times.size, "cycle_length",
                       f"{times.size} samples{span}, but the {cycle_name} needs {expected_samples} "
                       f"(0-{expected_samples - 1} s at 1 Hz).")
        sound = False
    return sound


def _check_wltp_series(cycle: str, key: str, test: WltpTest, expected_samples: int, cycle_name: str,
                       findings: Findings) -> None:
    series = test.series
    base = f"{key}.series"
    _check_times(f"{base}.times_s", series.times_s, expected_samples, cycle_name, findings)
    if series.velocity_kmh is None and series.obd_velocity_kmh is None:
        findings.error(f"{base}.velocity_kmh", None, "required",
                       "a velocity series is required (the dyno velocities or the OBD velocities).")
    lower_bounds = {"velocity_kmh": 0.0, "obd_velocity_kmh": -1.0, "engine_speed_rpm": 0.0, "gears": 0.0,
                    "engine_load_pct": 0.0}
    for name in type(series).model_fields:
        values = getattr(series, name)
        if values is None or name == "times_s":
            continue
        path = f"{base}.{name}"
        if values.size != series.times_s.size:
            _unequal_length(path, values, series.times_s, findings)
            continue
        if not _finite(path, values, findings):
            continue
        floor = lower_bounds.get(name)
        if floor is not None:
            _at_least(path, values, floor, series.times_s, findings)
    if series.gears is not None and np.isfinite(series.gears).all():
        _check_integers(f"{base}.gears", series.gears, findings)
    if series.bag_phases is not None and np.isfinite(series.bag_phases).all():
        _check_phases_contiguous(f"{base}.bag_phases", series.bag_phases, findings)


def _check_nedc_trace(case: CaseInput, cycle: str, key: str, test: NedcTest, findings: Findings) -> None:
    trace = test.trace
    base = f"{key}.trace"
    _check_times(f"{base}.times_s", trace.times_s, NEDC_SAMPLES, "NEDC", findings)
    for name in ("velocity_kmh", "gears"):
        values = getattr(trace, name)
        if values is None:
            continue
        path = f"{base}.{name}"
        if values.size != trace.times_s.size:
            _unequal_length(path, values, trace.times_s, findings)
        elif _finite(path, values, findings):
            _at_least(path, values, 0.0, trace.times_s, findings)
    if trace.times_s.size == NEDC_SAMPLES and trace.velocity_kmh.size == NEDC_SAMPLES:
        deviation = min(
            float(np.abs(trace.velocity_kmh - cycles.nedc(kind).velocity_kmh).max()) for kind in ("manual", "automatic")
        )
        if deviation > NEDC_TRACE_TOLERANCE_KMH:
            findings.warn(f"{base}.velocity_kmh", "nedc_trace_differs",
                          f"{cycle}: the velocity trace differs from the theoretical NEDC by up to {deviation:.1f} km/h; "
                          "the prediction runs on the theoretical NEDC.", round(deviation, 2))
    if trace.gears is not None and case.drivetrain.gearbox_type != "manual":
        findings.error(f"{base}.gears", case.drivetrain.gearbox_type, "nedc_gears_manual_only",
                       f"NEDC gears may only be given for a manual gearbox, and this one is "
                       f"{case.drivetrain.gearbox_type}.")


def _finite(path: str, values: np.ndarray, findings: Findings) -> bool:
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        findings.error(path, values[bad[0]].item(), "finite",
                       f"{values[bad[0]]:g} is no measured value: every second needs a finite number ({bad.size} "
                       f"such sample{'s' if bad.size > 1 else ''}).", int(bad[0]))
        return False
    return True


def _unequal_length(path: str, values: np.ndarray, times: np.ndarray, findings: Findings) -> None:
    findings.error(path, values.size, "same_length",
                   f"{values.size} samples, but the times have {times.size}: a series needs one value per second.")


def _at_least(path: str, values: np.ndarray, floor: float, times: np.ndarray, findings: Findings) -> None:
    """The first sample below ``floor``, with its time, and how many are."""
    below = np.flatnonzero(values < floor)
    if below.size:
        first = int(below[0])
        findings.error(path, values[first].item(), "non_negative",
                       f"{values[first]:g} at {times[first]:g} s is below {floor:g}, the lowest value allowed "
                       f"({below.size} such sample{'s' if below.size > 1 else ''}).", first)


def _check_integers(path: str, values: np.ndarray, findings: Findings) -> None:
    fractional = np.flatnonzero(values != np.round(values))
    if fractional.size:
        findings.error(path, values[fractional[0]].item(), "integer",
                       f"{values[fractional[0]]:g} is not a whole number, as gears are.", int(fractional[0]))


def _check_phases_contiguous(path: str, phases: np.ndarray, findings: Findings) -> None:
    """Each bag label must form one contiguous block (CO2MPAS ``check_phases_separated``)."""
    if not phases.size:
        return  # an empty series: its length is the error (cycle_length)
    starts = np.concatenate(([0], np.flatnonzero(np.diff(phases) != 0) + 1))
    labels = phases[starts]
    seen: set[float] = set()
    for start, label in zip(starts, labels, strict=True):
        if label in seen:
            findings.error(path, label.item(), "bag_phases_contiguous",
                           f"bag phase {label:g} starts again here: each phase must be one contiguous block.",
                           int(start))
            return
        seen.add(label)


def check_raw_time_bases(document: dict, findings: Findings) -> None:
    """The time-base rules on a document that failed the schema, so that a person also learns about
    unsorted or gapped times in the same pass (the cycle length needs the vehicle data: not checked)."""
    for key in ("wltp_h", "wltp_l", "wltp_m", "nedc_h", "nedc_l"):
        section = document.get(key)
        if not isinstance(section, dict):
            continue
        holder = "series" if key.startswith("wltp") else "trace"
        series = section.get(holder)
        times = series.get("times_s") if isinstance(series, dict) else None
        try:
            array = np.asarray(times, dtype=float) if times is not None else None
        except (TypeError, ValueError):
            continue  # the schema error already names it
        if array is not None and array.ndim == 1 and array.size > 1:
            _check_times(f"{key}.{holder}.times_s", array, None, key, findings)


def check_hard_rules(case: CaseInput, findings: Findings) -> None:
    """The consistency rules of the model notes §1.6 and the coherence of the vehicle data."""
    technologies, engine, drivetrain = case.technologies, case.engine, case.drivetrain
    ignition = ignition_type(case)
    fuel_ignition = "compression" if case.fuel.fuel_type in COMPRESSION_FUELS else "positive"
    if engine.ignition_type is not None and engine.ignition_type != fuel_ignition:
        findings.error("engine.ignition_type", engine.ignition_type, "ignition_matches_fuel",
                       f"{engine.ignition_type} ignition does not fit the fuel, {case.fuel.fuel_type}, which burns "
                       f"with {fuel_ignition} ignition.")
    ratios = technologies.active_cylinder_ratios
    if technologies.has_cylinder_deactivation and len(ratios) < 2:
        findings.error("technologies.active_cylinder_ratios", ratios, "cylinder_deactivation_ratios",
                       f"{ratios} are too few: cylinder deactivation is declared, which needs at least 2 "
                       "active-cylinder ratios.")
    if not technologies.has_cylinder_deactivation and len(ratios) >= 2:
        findings.error("technologies.has_cylinder_deactivation", False, "cylinder_deactivation_ratios",
                       f"false, but {len(ratios)} active-cylinder ratios are given: declare cylinder deactivation, "
                       "or give no ratios.")
    ki_multiplicative = technologies.ki_multiplicative
    if ki_multiplicative is not None and ki_multiplicative > 1 and not technologies.has_periodically_regenerating_systems:
        findings.error("technologies.ki_multiplicative", ki_multiplicative, "ki_needs_regeneration",
                       f"{ki_multiplicative:g} is above 1, which needs a periodically regenerating system, and none "
                       "is declared.")
    if technologies.ki_additive_g_km and not technologies.has_periodically_regenerating_systems:
        findings.error("technologies.ki_additive_g_km", technologies.ki_additive_g_km, "ki_needs_regeneration",
                       f"{technologies.ki_additive_g_km:g} g/km needs a periodically regenerating system, and none "
                       "is declared.")
    if (ki_multiplicative or 1.0) > 1 and (technologies.ki_additive_g_km or 0.0) > 0:
        findings.error("technologies.ki_additive_g_km", technologies.ki_additive_g_km, "ki_exclusive",
                       f"{technologies.ki_additive_g_km:g} g/km is given beside a multiplicative Ki of "
                       f"{ki_multiplicative:g}: give one of them, not both.")
    rules = [
        (technologies.has_lean_burn and ignition != "positive", "technologies.has_lean_burn", "lean_burn_positive_only",
         f"true, but lean burn is only possible with positive ignition, and this engine has {ignition} ignition."),
        (technologies.has_selective_catalytic_reduction and ignition == "positive",
         "technologies.has_selective_catalytic_reduction", "scr_not_positive",
         "true, but selective catalytic reduction (SCR) is not allowed with positive ignition."),
        (drivetrain.gearbox_type == "manual" and drivetrain.has_torque_converter,
         "drivetrain.has_torque_converter", "no_torque_converter_manual",
         "true, but a manual gearbox cannot have a torque converter."),
    ]
    for broken, path, rule, message in rules:
        if broken:
            findings.error(path, True, rule, message)
    if technologies.has_variable_valve_actuation and ignition != "positive":
        findings.warn("technologies.has_variable_valve_actuation", "vva_compression",
                      "Variable valve actuation is declared for a compression-ignition engine; its CO2 effect "
                      "is modelled for positive ignition only.")
    _check_full_load_and_ratios(case, findings)


def _check_full_load_and_ratios(case: CaseInput, findings: Findings) -> None:
    engine, drivetrain = case.engine, case.drivetrain
    speeds, powers = engine.full_load_speeds_rpm, engine.full_load_powers_kw
    if len(speeds) != len(powers):
        findings.error("engine.full_load_powers_kw", len(powers), "same_length",
                       f"{len(powers)} powers for {len(speeds)} speeds: the T1 map needs one power per speed.")
    elif speeds:
        if len(speeds) < 3:
            findings.error("engine.full_load_speeds_rpm", len(speeds), "full_load_points",
                           f"{len(speeds)} point{'s are' if len(speeds) > 1 else ' is'} too few: a full-load curve "
                           "needs at least 3.")
        steps = np.diff(speeds)
        if (steps <= 0).any():
            index = int(np.flatnonzero(steps <= 0)[0]) + 1
            findings.error("engine.full_load_speeds_rpm", speeds[index], "ascending",
                           f"{speeds[index]:g} rpm follows {speeds[index - 1]:g} rpm: full-load speeds must ascend.")
        if not _check_full_load_covers_the_tests(case, findings) and engine.idle_speed_rpm is not None and (
            engine.idle_speed_rpm < speeds[0] and len(powers) == len(speeds)
        ):
            idle_power_kw = full_load_extended_to_idle(speeds, powers, engine.idle_speed_rpm)[1][0]
            findings.warn("engine.full_load_speeds_rpm", "extrapolated",
                          f"The idle speed {engine.idle_speed_rpm:g} rpm lies below the T1 map's first speed "
                          f"{speeds[0]:g} rpm: the full-load curve is extended down to idle at the torque of its "
                          f"first point ({idle_power_kw:.2f} kW at idle).", round(idle_power_kw, 3))
    if engine.idle_speed_rpm is not None and engine.idle_speed_rpm >= engine.speed_at_max_power_rpm:
        findings.error("engine.idle_speed_rpm", engine.idle_speed_rpm, "idle_below_rated_speed",
                       f"{engine.idle_speed_rpm:g} rpm is not below the speed at rated power, "
                       f"{engine.speed_at_max_power_rpm:g} rpm, as an idle speed must be.")
    final_single, final_per_gear = drivetrain.final_drive_ratio, drivetrain.final_drive_ratios
    if final_single is None and not final_per_gear:
        findings.error("drivetrain.final_drive_ratio", None, "required",
                       "a final drive ratio is required (or final_drive_ratios, one per gear).")
    elif final_single is not None and final_per_gear:
        findings.error("drivetrain.final_drive_ratios", final_per_gear, "final_drive_exclusive",
                       f"{final_per_gear} are given beside a single final drive ratio of {final_single:g}: give one "
                       "of them, not both.")
    elif final_per_gear and len(set(final_per_gear)) > 1:
        findings.error("drivetrain.final_drive_ratios", final_per_gear, "unsupported",
                       f"{final_per_gear} differ from gear to gear, which this model does not support.")
    if final_per_gear and drivetrain.gear_ratios and len(final_per_gear) != len(drivetrain.gear_ratios):
        findings.error("drivetrain.final_drive_ratios", len(final_per_gear), "same_length",
                       f"{len(final_per_gear)} final drive ratios for {len(drivetrain.gear_ratios)} gears: one per "
                       "gear is needed.")
    if drivetrain.gearbox_type == "cvt" and drivetrain.gear_ratios:
        findings.error("drivetrain.gear_ratios", drivetrain.gear_ratios, "cvt_no_gears",
                       f"{drivetrain.gear_ratios} are given, but a CVT has no fixed gear ratios.")
    for cycle, test in case.wltp_tests().items():
        road_load = test.road_load
        if road_load.mass_running_order_kg is not None and road_load.test_mass_kg < road_load.mass_running_order_kg:
            findings.error(f"{cycle.lower().replace('-', '_')}.road_load.test_mass_kg", road_load.test_mass_kg,
                           "test_mass_at_least_running_order",
                           f"{road_load.test_mass_kg:g} kg is below the mass in running order, "
                           f"{road_load.mass_running_order_kg:g} kg, which a test mass must reach.")


def _check_full_load_covers_the_tests(case: CaseInput, findings: Findings) -> bool:
    """An error for each WLTP test that runs more than ``MAX_SHARE_BELOW_FULL_LOAD_MAP`` of its seconds
    below the T1 map's first speed; whether there was one. A test whose engine speeds the series rules
    refuse is left to them."""
    first_speed_rpm = case.engine.full_load_speeds_rpm[0]
    uncovered = False
    for cycle, test in case.wltp_tests().items():
        speeds = test.series.engine_speed_rpm
        if speeds.size != test.series.times_s.size or not np.isfinite(speeds).all():
            continue
        running = speeds[speeds > 0]
        below = running[running < first_speed_rpm]
        if running.size and below.size > MAX_SHARE_BELOW_FULL_LOAD_MAP * running.size:
            uncovered = True
            findings.error(
                "engine.full_load_speeds_rpm", first_speed_rpm, "full_load_covers_test",
                f"{first_speed_rpm:g} rpm, the T1 map's first speed, leaves {below.size / running.size:.0%} of the "
                f"{cycle} test's running seconds ({below.size} of {running.size} s, at {below.min():g} to "
                f"{first_speed_rpm:g} rpm) below the curve, more than the "
                f"{MAX_SHARE_BELOW_FULL_LOAD_MAP:.0%} that idling explains; give the full-load curve down to the idle "
                "speed.",
            )  # fmt: skip
    return uncovered


def ignition_type(case: CaseInput) -> str:
    """The declared ignition type, or the one the fuel implies."""
    if case.engine.ignition_type is not None:
        return case.engine.ignition_type
    return "compression" if case.fuel.fuel_type in COMPRESSION_FUELS else "positive"


def validate_case(case: CaseInput, mode: str, findings: Findings) -> CaseInput:
    """Run every rule; returns the case as the mode keeps it (errors and warnings go to ``findings``)."""
    check_vehicles({key: getattr(case, key) is not None for key in VEHICLE_SECTIONS}, findings)
    case = apply_mode(case, mode, findings)
    check_mandatory(case, mode, findings)
    check_series(case, findings)
    check_hard_rules(case, findings)
    return case
