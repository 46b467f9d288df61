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
  error in v4, is a warning here: the model extends the curve down to idle. The current sign rule
  and the physical bounds of each sample are data-quality checks (``quality.py``, ``plausibility.py``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from app.inputs.errors import InputError, InputWarning
from app.inputs.excel import CYCLE_KEYS, WLTP_SERIES_COLUMNS
from app.inputs.schema import FAMILY_ID_FORMAT, CaseInput, ExtraCycle, NedcTest, WltpTest
from simcore import cycles
from simcore.engine import full_load_extended_to_idle

Locate = Callable[..., str]
COMPRESSION_FUELS = {"diesel", "biodiesel"}
UNBOUNDED_VELOCITY_KMH = 200.0  # stands for ">150" or not given: above every class limit
NEDC_TRACE_TOLERANCE_KMH = 2.0
NEDC_SAMPLES = int(cycles.NEDC_PHASE_BOUNDS_S[-1]) + 1


# Series of the v3 TA mandatory list that the official demo carries: required in TA mode. The OBD
# engine load is on that list too but missing from the demo's WLTP-H, so it stays a warning.
TA_SERIES = {
    "obd_velocity_kmh": "OBD velocity (obd_velocities)",
    "alternator_current_a": "alternator current (alternator_currents)",
    "battery_current_a": "service battery current (service_battery_currents)",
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
            path = f"engineering.{_engineering_path(name)}"
            findings.error(path, name, "ta_whitelist",
                           f"{name} is not an input the regulation allows in type-approval mode "
                           "(remove it, or use declaration/engineering mode).")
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


def _engineering_path(name: str) -> str:
    if name == "fuel_density_g_l":
        return name
    if name.startswith("extra_cycles["):
        return "extra_cycles"
    return f"other_inputs.{name}"


VEHICLE_SECTIONS = ("wltp_h", "nedc_h", "wltp_l", "nedc_l")
"""The sections of the two vehicles of a family: a vehicle is its WLTP test and its NEDC."""


def series_column(cycle: str, name: str) -> str:
    """The template's column of a WLTP series, as a person finds it: ``WLTP-H!engine_speeds_out``."""
    return f"{cycle}!{WLTP_SERIES_COLUMNS[name]}"


def check_vehicles(present: dict[str, bool], findings: Findings) -> None:
    """A family is vehicle H, vehicle L or both (the regulation allows an interpolation family of one
    vehicle), each with its WLTP test (to calibrate on) and its NEDC (to predict); ``present`` tells
    for each of ``VEHICLE_SECTIONS`` whether the input gives it."""
    if not present["wltp_h"] and not present["wltp_l"]:
        findings.error("wltp_h", None, "vehicle_required",
                       "A family needs the WLTP test and the NEDC of vehicle H, of vehicle L, or of both (a "
                       "one-vehicle family); the input gives no WLTP-H or WLTP-L test.")
        return
    for vehicle in ("H", "L"):
        wltp, nedc = f"wltp_{vehicle.lower()}", f"nedc_{vehicle.lower()}"
        if present[wltp] and not present[nedc]:
            findings.error(nedc, None, "vehicle_pair",
                           f"WLTP-{vehicle} is given but not NEDC-{vehicle} (its inertia class and road load): "
                           f"vehicle {vehicle} needs both to be correlated.")
        elif present[nedc] and not present[wltp]:
            findings.error(wltp, None, "vehicle_pair",
                           f"NEDC-{vehicle} is given but no WLTP-{vehicle} test to calibrate its model on: "
                           f"vehicle {vehicle} needs both to be correlated.")


def check_mandatory(case: CaseInput, mode: str, findings: Findings) -> None:
    """TA requirements (errors) and the v3 mandatory items the model identifies or defaults (warnings)."""
    ta = mode == "ta"
    if ta and case.vehicle_family_id is None:
        findings.error("vehicle_family_id", None, "ta_required",
                       f"The vehicle family id (flag.vehicle_family_id) is required in type-approval mode; "
                       f"format {FAMILY_ID_FORMAT}.")
    declared_required = "NEDC-H" if case.nedc_h is not None else "NEDC-L"
    required_test = case.nedc_tests().get(declared_required)
    if ta and required_test is not None and required_test.declared_co2_g_km is None:
        family = "" if declared_required == "NEDC-H" else " of this one-vehicle family (vehicle L only)"
        findings.error(f"{CYCLE_KEYS[declared_required]}.declared_co2_g_km", None, "ta_required",
                       f"The declared {declared_required} CO2 value{family} (target declared_co2_emission_value, "
                       f"{declared_required}) is required in type-approval mode.")
    technologies = case.technologies
    if technologies.has_periodically_regenerating_systems and (
        technologies.ki_multiplicative is None and technologies.ki_additive_g_km is None
    ):
        message = ("A periodically regenerating system is declared but no Ki factor "
                   "(ki_multiplicative or ki_additive) is given")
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
                               message + "; they are mandatory in type-approval mode.")
            else:
                findings.warn(f"{key}.series.gears", "identified", message + "; gears are identified from the "
                              "engine speed to velocity ratio.")
        for name, label in TA_SERIES.items():
            if getattr(test.series, name) is None:
                message = f"{cycle}: no {label} series"
                if ta:
                    findings.error(f"{key}.series.{name}", None, "ta_required",
                                   message + "; it is mandatory in type-approval mode (v3 TA list).")
                else:
                    findings.warn(f"{key}.series.{name}", "missing_series", message + "; the model does without it.")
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
        findings.error(f"{base}.times_s", times.size, "cycle_length", f"{extra.name}: at least 2 samples are needed.")
        return
    _check_times(f"{base}.times_s", times, times.size, extra.name, findings)
    for name in ("velocity_kmh", "gears"):
        values = getattr(extra, name)
        if values is None:
            continue
        if values.size != times.size:
            findings.error(f"{base}.{name}", values.size, "same_length",
                           f"{extra.name}: {name} has {values.size} samples but times has {times.size}.")
        elif _finite(f"{base}.{name}", values, findings) and (values < 0).any():
            index = int(np.flatnonzero(values < 0)[0])
            findings.error(f"{base}.{name}", values[index].item(), "non_negative",
                           f"{extra.name}: {name} must be ≥ 0.", index)
    bounds = extra.phase_bounds_s
    if len(bounds) != len(extra.phase_names) + 1:
        findings.error(f"{base}.phase_bounds_s", len(bounds), "phase_bounds",
                       f"{extra.name}: {len(extra.phase_names)} phases need {len(extra.phase_names) + 1} bounds.")
    elif np.any(np.diff(bounds) <= 0) or bounds[0] < times[0] or bounds[-1] > times[-1]:
        findings.error(f"{base}.phase_bounds_s", bounds, "phase_bounds",
                       f"{extra.name}: phase bounds must ascend within the trace ({times[0]:g}-{times[-1]:g} s).")


def _check_times(path: str, times: np.ndarray, expected_samples: int | None, cycle_name: str,
                 findings: Findings) -> bool:
    """1 Hz from 0 s, ascending, no gaps, the cycle's length (unless ``None``). Returns whether the
    time base is sound."""
    sound = True
    bad = np.flatnonzero(~np.isfinite(times))
    if bad.size:
        findings.error(path, times[bad[0]].item(), "finite", f"Time is not a number at sample {bad[0]}.", bad[0])
        return False
    if times.size and abs(times[0]) > 1e-6:
        findings.error(path, times[0].item(), "starts_at_zero", f"Times must start at 0 s, not {times[0]:g} s.", 0)
        sound = False
    steps = np.diff(times)
    backwards = np.flatnonzero(steps <= 0)
    if backwards.size:
        index = int(backwards[0]) + 1
        findings.error(path, times[index].item(), "ascending",
                       f"Times are not ascending: {times[index]:g} s follows {times[index - 1]:g} s "
                       f"at sample {index} ({backwards.size} such places).", index)
        return False
    off_grid = np.flatnonzero(np.abs(steps - 1.0) > 1e-6)
    if off_grid.size:
        index = int(off_grid[0]) + 1
        findings.error(path, times[index].item(), "sampling_1hz",
                       f"Series must be sampled at 1 Hz without gaps: {times[index - 1]:g} s is followed by "
                       f"{times[index]:g} s ({off_grid.size} irregular steps).", index)
        sound = False
    if expected_samples is not None and times.size != expected_samples:
        span = f" ({times[0]:g}-{times[-1]:g} s)" if times.size else ""
        findings.error(path, times.size, "cycle_length",
                       f"The series has {times.size} samples{span} but the {cycle_name} "
                       f"needs {expected_samples} (0-{expected_samples - 1} s at 1 Hz).")
        sound = False
    return sound


def _check_wltp_series(cycle: str, key: str, test: WltpTest, expected_samples: int, cycle_name: str,
                       findings: Findings) -> None:
    series = test.series
    base = f"{key}.series"
    _check_times(f"{base}.times_s", series.times_s, expected_samples, cycle_name, findings)
    if series.velocity_kmh is None and series.obd_velocity_kmh is None:
        findings.error(f"{base}.velocity_kmh", None, "required",
                       f"{cycle}: a velocity series is required (dyno velocities or OBD velocities).")
    lower_bounds = {"velocity_kmh": 0.0, "obd_velocity_kmh": -1.0, "engine_speed_rpm": 0.0, "gears": 0.0,
                    "engine_load_pct": 0.0}
    for name in type(series).model_fields:
        values = getattr(series, name)
        if values is None or name == "times_s":
            continue
        path = f"{base}.{name}"
        if values.size != series.times_s.size:
            findings.error(path, values.size, "same_length",
                           f"{cycle}: {name} has {values.size} samples but times has {series.times_s.size}.")
            continue
        if not _finite(path, values, findings):
            continue
        floor = lower_bounds.get(name)
        if floor is not None:
            below = np.flatnonzero(values < floor)
            if below.size:
                findings.error(path, values[below[0]].item(), "non_negative",
                               f"{cycle}: {series_column(cycle, name)} must be ≥ {floor:g}; {values[below[0]]:g} at "
                               f"{series.times_s[below[0]]:g} s, sample {below[0]} ({below.size} samples below).",
                               int(below[0]))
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
            findings.error(path, values.size, "same_length",
                           f"{cycle}: {name} has {values.size} samples but times has {trace.times_s.size}.")
        elif _finite(path, values, findings) and (values < 0).any():
            index = int(np.flatnonzero(values < 0)[0])
            findings.error(path, values[index].item(), "non_negative", f"{cycle}: {name} must be ≥ 0.", index)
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
                       f"{cycle}: NEDC gears may only be given for a manual gearbox, not for "
                       f"{case.drivetrain.gearbox_type}.")


def _finite(path: str, values: np.ndarray, findings: Findings) -> bool:
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        findings.error(path, str(values[bad[0]]), "finite",
                       f"Missing or non-finite value (NaN/inf) at sample {bad[0]} ({bad.size} samples).", int(bad[0]))
        return False
    return True


def _check_integers(path: str, values: np.ndarray, findings: Findings) -> None:
    fractional = np.flatnonzero(values != np.round(values))
    if fractional.size:
        findings.error(path, values[fractional[0]].item(), "integer",
                       f"Gears must be whole numbers; {values[fractional[0]]:g} at sample {fractional[0]}.",
                       int(fractional[0]))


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
                           f"Bag phase {label:g} appears again at sample {start}: each phase must be one "
                           "contiguous block.", int(start))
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
                       f"Ignition type {engine.ignition_type} does not fit the fuel {case.fuel.fuel_type} "
                       f"({fuel_ignition} ignition).")
    ratios = technologies.active_cylinder_ratios
    if technologies.has_cylinder_deactivation and len(ratios) < 2:
        findings.error("technologies.active_cylinder_ratios", ratios, "cylinder_deactivation_ratios",
                       "Cylinder deactivation is declared, so at least 2 active-cylinder ratios are needed "
                       f"(got {len(ratios)}).")
    if not technologies.has_cylinder_deactivation and len(ratios) >= 2:
        findings.error("technologies.has_cylinder_deactivation", False, "cylinder_deactivation_ratios",
                       f"{len(ratios)} active-cylinder ratios are given but cylinder deactivation is not declared.")
    ki_multiplicative = technologies.ki_multiplicative
    if ki_multiplicative is not None and ki_multiplicative > 1 and not technologies.has_periodically_regenerating_systems:
        findings.error("technologies.ki_multiplicative", ki_multiplicative, "ki_needs_regeneration",
                       f"Ki = {ki_multiplicative:g} > 1 requires a periodically regenerating system "
                       "(has_periodically_regenerating_systems).")
    if technologies.ki_additive_g_km and not technologies.has_periodically_regenerating_systems:
        findings.error("technologies.ki_additive_g_km", technologies.ki_additive_g_km, "ki_needs_regeneration",
                       "An additive Ki requires a periodically regenerating system.")
    if (ki_multiplicative or 1.0) > 1 and (technologies.ki_additive_g_km or 0.0) > 0:
        findings.error("technologies.ki_additive_g_km", technologies.ki_additive_g_km, "ki_exclusive",
                       "Give either a multiplicative Ki (> 1) or an additive Ki (> 0), not both.")
    rules = [
        (technologies.has_lean_burn and ignition != "positive", "technologies.has_lean_burn", "lean_burn_positive_only",
         "Lean burn is only possible with positive ignition."),
        (technologies.has_selective_catalytic_reduction and ignition == "positive",
         "technologies.has_selective_catalytic_reduction", "scr_not_positive",
         "Selective catalytic reduction (SCR) is not allowed with positive ignition."),
        (drivetrain.gearbox_type == "manual" and drivetrain.has_torque_converter,
         "drivetrain.has_torque_converter", "no_torque_converter_manual",
         "A manual gearbox cannot have a torque converter."),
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
                       f"The T1 map has {len(speeds)} speeds but {len(powers)} powers.")
    elif speeds:
        if len(speeds) < 3:
            findings.error("engine.full_load_speeds_rpm", len(speeds), "full_load_points",
                           "A full-load curve needs at least 3 points.")
        steps = np.diff(speeds)
        if (steps <= 0).any():
            index = int(np.flatnonzero(steps <= 0)[0]) + 1
            findings.error("engine.full_load_speeds_rpm", speeds[index], "ascending",
                           f"Full-load speeds must be ascending; {speeds[index]:g} rpm follows {speeds[index - 1]:g}.")
        if engine.idle_speed_rpm is not None and engine.idle_speed_rpm < speeds[0] and len(powers) == len(speeds):
            idle_power_kw = full_load_extended_to_idle(speeds, powers, engine.idle_speed_rpm)[1][0]
            findings.warn("engine.full_load_speeds_rpm", "extrapolated",
                          f"The idle speed {engine.idle_speed_rpm:g} rpm lies below the T1 map's first speed "
                          f"{speeds[0]:g} rpm: the full-load curve is extended down to idle at the torque of its "
                          f"first point ({idle_power_kw:.2f} kW at idle).", round(idle_power_kw, 3))
    if engine.idle_speed_rpm is not None and engine.idle_speed_rpm >= engine.speed_at_max_power_rpm:
        findings.error("engine.idle_speed_rpm", engine.idle_speed_rpm, "idle_below_rated_speed",
                       "The idle speed must be below the speed at rated power.")
    final_single, final_per_gear = drivetrain.final_drive_ratio, drivetrain.final_drive_ratios
    if final_single is None and not final_per_gear:
        findings.error("drivetrain.final_drive_ratio", None, "required",
                       "A final drive ratio is required (final_drive_ratio, or final_drive_ratios per gear).")
    elif final_single is not None and final_per_gear:
        findings.error("drivetrain.final_drive_ratios", final_per_gear, "final_drive_exclusive",
                       "Give final_drive_ratio or final_drive_ratios, not both.")
    elif final_per_gear and len(set(final_per_gear)) > 1:
        findings.error("drivetrain.final_drive_ratios", final_per_gear, "unsupported",
                       "Different final drive ratios per gear are not supported by this model.")
    if final_per_gear and drivetrain.gear_ratios and len(final_per_gear) != len(drivetrain.gear_ratios):
        findings.error("drivetrain.final_drive_ratios", len(final_per_gear), "same_length",
                       f"{len(final_per_gear)} final drive ratios for {len(drivetrain.gear_ratios)} gears.")
    if drivetrain.gearbox_type == "cvt" and drivetrain.gear_ratios:
        findings.error("drivetrain.gear_ratios", drivetrain.gear_ratios, "cvt_no_gears",
                       "A CVT has no fixed gear ratios.")
    for cycle, test in case.wltp_tests().items():
        road_load = test.road_load
        if road_load.mass_running_order_kg is not None and road_load.test_mass_kg < road_load.mass_running_order_kg:
            findings.error(f"{cycle.lower().replace('-', '_')}.road_load.test_mass_kg", road_load.test_mass_kg,
                           "test_mass_at_least_running_order",
                           f"{cycle}: the test mass {road_load.test_mass_kg:g} kg is below the mass in running "
                           f"order {road_load.mass_running_order_kg:g} kg.")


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
