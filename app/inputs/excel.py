"""Reader of the official CO2MPAS input workbook, input versions 2.x, 3.x and 4.x.

Layout (model notes §1.1, the demo and the blank template in ``shared/data/co2mpas-demo``):

* ``Inputs.mt``: column B the parameter id, C the value for all cycles, D–H one column per cycle
  (WLTP-H, WLTP-L, WLTP-M, NEDC-H, NEDC-L), found from the header row. Column A holds labels (some
  are formulas) and is ignored. Ids may carry a ``target`` prefix (declared and combined values), a
  stage prefix (``calibration.initial_temperature``), a scope (``flag.``, ``dice.``, ``plan.``…),
  trailing spaces (``'has_selective_catalytic_reduction '``) or, in older templates, a cycle suffix
  (``vehicle_mass WLTP-H``) that restricts the value to that cycle. Versions 2 and 3 have an ``Inputs``
  sheet (ids in B, the value in C, a ``Name | Value`` header) with a cycle suffix on every per-cycle
  id, the older names of ``VEHICLE_ALIASES`` and no rated power (``derived.py`` takes it from the T1
  map). A cycle whose sheet and ids are empty is not a test of the workbook: a family of vehicle L
  alone leaves WLTP-H and NEDC-H empty.
* Vector values are references to helper sheets, e.g. ``#gear_box_ratios!B3:..:D["vector","empty"]``:
  the column from that cell down to the first empty cell (an empty vector is allowed).
* Time-series sheets ``WLTP-H``, ``WLTP-L``, ``WLTP-M``, ``NEDC-H``, ``NEDC-L``: row 2 holds the ids,
  data run from row 3 to the first empty time.

A value without a cycle column is broadcast to every cycle present that accepts it, as CO2MPAS does.
Ids outside the regulatory whitelist (model notes §1.4) are collected under ``engineering`` so that
the mode rules can reject (TA), drop (declaration) or keep (engineering) them by name.

Uploaded files are untrusted: the zip directory is checked before any part is inflated (entry
count, total uncompressed size, compression ratio), and every cell is type-checked. The cells are read
by ``app.inputs.xlsx`` (the zip and the sheets' XML, without openpyxl).
"""

from __future__ import annotations

import io
import re
import zipfile
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.inputs.errors import CellRef, InputError, InputWarning, Locator
from app.inputs.xlsx import Workbook, XlsxError, column_letters, column_number

MAX_ZIP_ENTRIES = 2_000
MAX_UNCOMPRESSED_BYTES = 200 * 1024 * 1024
MAX_COMPRESSION_RATIO = 100.0
"""Worksheet XML compresses about 5-15× (the demo: at most 10×); a bomb compresses thousands of times."""
RATIO_CHECK_MIN_BYTES = 1024 * 1024

WLTP_CYCLES = ("WLTP-H", "WLTP-L", "WLTP-M")
NEDC_CYCLES = ("NEDC-H", "NEDC-L")
CYCLES = WLTP_CYCLES + NEDC_CYCLES
CYCLE_KEYS = {name: name.lower().replace("-", "_") for name in CYCLES}

EXCEL_ERROR_VALUES = {"#N/A", "#VALUE!", "#REF!", "#DIV/0!", "#NUM!", "#NAME?", "#NULL!", "#GETTING_DATA"}

# Template id -> model path, for data that belong to the vehicle (the same in every cycle).
VEHICLE_FIELDS: dict[str, str] = {
    "input_version": "input_version",
    "vehicle_family_id": "vehicle_family_id",
    "fuel_type": "fuel.fuel_type",
    "engine_fuel_lower_heating_value": "fuel.lower_heating_value_kj_kg",
    "fuel_heating_value": "fuel.heating_value_kwh_l",
    "fuel_carbon_content_percentage": "fuel.carbon_content_pct",
    "rcb_correction_willans": "fuel.rcb_willans_factor_gco2_mj",
    "ignition_type": "engine.ignition_type",
    "engine_is_turbo": "engine.is_turbo",
    "engine_capacity": "engine.capacity_cc",
    "engine_stroke": "engine.stroke_mm",
    "engine_n_cylinders": "engine.n_cylinders",
    "engine_max_power": "engine.max_power_kw",
    "engine_speed_at_max_power": "engine.speed_at_max_power_rpm",
    "idle_engine_speed_median": "engine.idle_speed_rpm",
    "engine_idle_fuel_consumption": "engine.idle_fuel_consumption_g_s",
    "full_load_speeds": "engine.full_load_speeds_rpm",
    "full_load_powers": "engine.full_load_powers_kw",
    "gear_box_type": "drivetrain.gearbox_type",
    "gear_box_ratios": "drivetrain.gear_ratios",
    "final_drive_ratio": "drivetrain.final_drive_ratio",
    "final_drive_ratios": "drivetrain.final_drive_ratios",
    "tyre_code": "drivetrain.tyre_code",
    "has_torque_converter": "drivetrain.has_torque_converter",
    "n_wheel_drive": "drivetrain.n_wheel_drive",
    "has_gear_box_thermal_management": "drivetrain.has_gearbox_thermal_management",
    "service_battery_capacity": "electrics.service_battery_capacity_ah",
    "service_battery_nominal_voltage": "electrics.service_battery_nominal_voltage_v",
    "alternator_nominal_voltage": "electrics.alternator_nominal_voltage_v",
    "alternator_nominal_power": "electrics.alternator_nominal_power_kw",
    "alternator_efficiency": "electrics.alternator_efficiency",
    "has_start_stop": "technologies.has_start_stop",
    "start_stop_activation_time": "technologies.start_stop_activation_time_s",
    "has_energy_recuperation": "technologies.has_energy_recuperation",
    "has_engine_idle_coasting": "technologies.has_engine_idle_coasting",
    "has_engine_off_coasting": "technologies.has_engine_off_coasting",
    "fuel_saving_at_strategy": "technologies.fuel_saving_at_strategy",
    "has_periodically_regenerating_systems": "technologies.has_periodically_regenerating_systems",
    "ki_multiplicative": "technologies.ki_multiplicative",
    "ki_additive": "technologies.ki_additive_g_km",
    "engine_has_variable_valve_actuation": "technologies.has_variable_valve_actuation",
    "engine_has_cylinder_deactivation": "technologies.has_cylinder_deactivation",
    "active_cylinder_ratios": "technologies.active_cylinder_ratios",
    "has_lean_burn": "technologies.has_lean_burn",
    "has_exhausted_gas_recirculation": "technologies.has_exhaust_gas_recirculation",
    "has_selective_catalytic_reduction": "technologies.has_selective_catalytic_reduction",
    "has_nox_storage_catalyst": "technologies.has_nox_storage_catalyst",
    "has_particulate_filter": "technologies.has_particulate_filter",
    "has_direct_injection": "technologies.has_direct_injection",
}
VEHICLE_ALIASES = {
    "battery_capacity": "service_battery_capacity",
    "battery_voltage": "service_battery_nominal_voltage",
    "ki_factor": "ki_multiplicative",
    "engine_max_speed_at_max_power": "engine_speed_at_max_power",
}

# Settings of one test that the older template gives per cycle, filled in or not: a value given for
# a cycle does not make that cycle a test of the workbook. ``n_wheel_drive`` without a cycle is the
# drivetrain's (the default of every test).
TEST_SETTINGS = {"n_wheel_drive", "n_dyno_axes"}
# Template id -> path inside a cycle, for ids every test has (WLTP and NEDC).
ROAD_LOAD_FIELDS = {
    "test_mass": "road_load.test_mass_kg",
    "vehicle_mass": "road_load.test_mass_kg",
    "vehicle_mass_running_order": "road_load.mass_running_order_kg",
    "f0": "road_load.f0_n",
    "f1": "road_load.f1_n_per_kmh",
    "f2": "road_load.f2_n_per_kmh2",
}
# Ids allowed only on the measured WLTP tests (the "calibration only" whitelist of §1.4).
WLTP_ONLY_FIELDS = {
    "initial_temperature": "initial_temperature_c",
    "n_dyno_axes": "n_dyno_axes",
    "co2_emission_low": "bag_co2_g_km.low",
    "co2_emission_medium": "bag_co2_g_km.medium",
    "co2_emission_high": "bag_co2_g_km.high",
    "co2_emission_extra_high": "bag_co2_g_km.extra_high",
    "rcb_correction": "rcb_correction",
    "has_capped_velocity": "has_capped_velocity",
    "maximum_velocity_range": "maximum_velocity_range",
}
WLTP_TARGETS = {
    "co2_emission_value": "targets.co2_emission_value_g_km",
    "corrected_co2_emission_value": "targets.corrected_co2_emission_value_g_km",
    "declared_co2_emission_value": "targets.declared_co2_emission_value_g_km",
    "fuel_consumption_value": "targets.fuel_consumption_l_100km",
    "fuel_consumption_liters_value": "targets.fuel_consumed_l",
}
NEDC_TARGETS = {"declared_co2_emission_value": "declared_co2_g_km"}

WLTP_SERIES = {
    "times": "times_s",
    "velocities": "velocity_kmh",
    "obd_velocities": "obd_velocity_kmh",
    "gears": "gears",
    "target.calibration.gears": "gears",
    "bag_phases": "bag_phases",
    "engine_speeds_out": "engine_speed_rpm",
    "engine_coolant_temperatures": "coolant_temperature_c",
    "co2_normalization_references": "engine_load_pct",
    "alternator_currents": "alternator_current_a",
    "service_battery_currents": "battery_current_a",
    "battery_currents": "battery_current_a",
}
NEDC_SERIES = {"times": "times_s", "velocities": "velocity_kmh", "gears": "gears"}
WLTP_SERIES_COLUMNS = {field: template_id for template_id, field in reversed(WLTP_SERIES.items())}
"""Model field -> the current template's id of its column (the first of its names above)."""

# Template ids this model does not use; allowed in every mode, reported when they hold a value.
UNUSED_TEMPLATE_PREFIXES = ("hs_", "kco2_", "motor_", "drive_battery_", "planetary_", "asm_margin")
UNUSED_TEMPLATE_IDS = {"initial_drive_battery_state_of_charge", "drive_battery_nominal_voltage"}
UNUSED_SERIES = {
    "fuel_consumptions",
    "fuel_consumptions_liters",
    "vehicle_fuel_consumptions",
    "drive_battery_voltages",
    "drive_battery_currents",
    "dcdc_converter_currents",
}
ALLOWED_FLAGS = {"input_version", "vehicle_family_id"}
ENGINEERING_FIELDS = {"fuel_density": "fuel_density_g_l"}
SCOPES = {"flag", "dice", "meta", "plan", "config", "base"}
STAGES = {"input", "calibration", "prediction", "precondition"}

_REFERENCE = re.compile(
    r"^#(?P<sheet>[^!]+)!(?P<column>[A-Z]{1,3})(?P<row>\d+)"
    r"(?::(?:\.\.(?::?\(?[DR]\)?)?|(?P<end_column>[A-Z]{1,3})(?P<end_row>\d+)))?"
)


@dataclass
class WorkbookCase:
    """What the reader got out of a workbook: the case in its JSON form (series as numpy arrays),
    where each value came from, and the problems found while reading."""

    document: dict[str, Any]
    locator: Locator
    errors: list[InputError] = field(default_factory=list)
    warnings: list[InputWarning] = field(default_factory=list)
    unreadable: set[str] = field(default_factory=set)
    """Model paths of series whose cells were refused (already reported in ``errors``)."""


@dataclass(frozen=True)
class TemplateId:
    """A parsed parameter id: its name, scope (flag, dice, …), whether it is a target, and a cycle suffix."""

    raw: str
    name: str
    scope: str | None
    target: bool
    cycle: str | None


def check_zip_container(data: bytes) -> list[InputError]:
    """Refuse a file that is not a sound xlsx zip or that would expand beyond the limits.

    Only the zip directory is read: nothing is decompressed here.
    """
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except (zipfile.BadZipFile, ValueError, OSError) as error:
        return [InputError("file", len(data), "xlsx_container",
                           f"{len(data)} bytes are no readable xlsx workbook (a truncated or damaged zip: {error}).")]
    entries = archive.infolist()
    if len(entries) > MAX_ZIP_ENTRIES:
        return [InputError("file", len(entries), "zip_entries",
                           f"The workbook has {len(entries)} parts, more than the limit of {MAX_ZIP_ENTRIES}.")]
    total = sum(entry.file_size for entry in entries)
    if total > MAX_UNCOMPRESSED_BYTES:
        return [InputError("file", total, "zip_uncompressed_size",
                           f"The workbook would expand to {total} bytes ({total / 2**20:.0f} MiB), more than the limit of "
                           f"{MAX_UNCOMPRESSED_BYTES / 2**20:.0f} MiB (zip bomb guard).")]
    for entry in entries:
        ratio = entry.file_size / max(entry.compress_size, 1)
        if entry.file_size >= RATIO_CHECK_MIN_BYTES and ratio > MAX_COMPRESSION_RATIO:
            return [InputError(f"file:{entry.filename}", round(ratio), "zip_compression_ratio",
                               f"Part {entry.filename!r} is compressed {ratio:.0f}:1, more than the limit of "
                               f"{MAX_COMPRESSION_RATIO:.0f}:1 (zip bomb guard).")]
    names = {entry.filename for entry in entries}
    if "xl/workbook.xml" not in names:
        return [InputError("file", None, "xlsx_container",
                           "The zip file is not an xlsx workbook (it has no xl/workbook.xml).")]
    return []


def parse_template_id(raw: str) -> TemplateId:
    """Split an ``Inputs`` id such as ``'target declared_co2_emission_value NEDC-H'`` into its parts."""
    text = " ".join(raw.split())
    target = False
    if text.lower().startswith("target ") or text.lower().startswith("target."):
        target, text = True, text[7:]
    cycle = None
    head, _, tail = text.rpartition(" ")
    if head and tail.upper().replace("_", "-") in CYCLES:
        cycle, text = tail.upper().replace("_", "-"), head
    scope = None
    while "." in text:
        prefix, rest = text.split(".", 1)
        prefix = prefix.lower()
        if prefix in SCOPES:
            scope = prefix
        elif prefix == "target":
            target = True
        elif prefix not in STAGES:
            break
        text = rest
    return TemplateId(raw=raw, name=text.strip(), scope=scope, target=target, cycle=cycle)


def _clean(value: Any) -> Any:
    if isinstance(value, str):
        value = value.strip()
        return value or None
    return value


ScalarItem = tuple[TemplateId, str | None, Any, CellRef]
"""One value of the scalar sheet: its id, its cycle (``None``: all cycles), the value and its cell."""


class _Reader:
    """One pass over one workbook; collects the document, cell references, errors and warnings."""

    def __init__(self, workbook: Workbook):
        self.workbook = workbook
        self.cells: dict[str, CellRef] = {}
        self.errors: list[InputError] = []
        self.warnings: list[InputWarning] = []
        self.document: dict[str, Any] = {}
        self.engineering: dict[str, Any] = {}
        self.engineering_cells: dict[str, CellRef] = {}
        self.unreadable: set[str] = set()

    # -- small helpers ---------------------------------------------------------------------------------

    def error(self, loc: str, value: Any, rule: str, message: str) -> None:
        self.errors.append(InputError(loc, value, rule, message))

    def warn(self, loc: str, code: str, message: str, value: float | None = None) -> None:
        self.warnings.append(InputWarning(loc, code, message, value))

    def put(self, path: str, value: Any, cell: CellRef) -> None:
        target = self.document
        *parents, leaf = path.split(".")
        for part in parents:
            target = target.setdefault(part, {})
        if leaf in target and not _same(target[leaf], value):
            previous = self.cells.get(path)
            self.error(cell.at(), value, "conflicting_values",
                       f"{_display(value)!r} here, but {_display(target[leaf])!r} at "
                       f"{f'{previous.sheet}!{previous.column}{previous.row}' if previous else 'another cell'}: "
                       "a value must be the same "
                       "for every cycle it applies to.")
            return
        target[leaf] = value
        self.cells.setdefault(path, cell)

    def put_engineering(self, name: str, value: Any, cell: CellRef) -> None:
        if name in ENGINEERING_FIELDS:
            self.engineering[ENGINEERING_FIELDS[name]] = value
            self.engineering_cells[f"engineering.{ENGINEERING_FIELDS[name]}"] = cell
        else:
            self.engineering.setdefault("other_inputs", {})[name] = _jsonable(value)
            self.engineering_cells[f"engineering.other_inputs.{name}"] = cell

    # -- cells ---------------------------------------------------------------------------------------------

    def scalar(self, value: Any, cell: CellRef) -> Any:
        """A cell value as the model wants it: helper-sheet references resolved, Excel errors refused."""
        value = _clean(value)
        if isinstance(value, str):
            if value.upper() in EXCEL_ERROR_VALUES:
                self.error(cell.at(), value, "formula_error",
                           f"the Excel error {value} is no value; enter one.")
                return None
            if value.startswith("#"):
                return self.vector(value, cell)
        return value

    def vector(self, reference: str, cell: CellRef) -> list[Any] | None:
        match = _REFERENCE.match(reference)
        if match is None:
            self.error(cell.at(), reference, "reference",
                       f"{reference!r} is not a sheet reference like '#T1_map!A3:..:D'.")
            return None
        sheet = match["sheet"].strip("'")
        if sheet not in self.workbook.sheetnames:
            self.error(cell.at(), reference, "missing_sheet",
                       f"{reference!r} refers to a sheet the workbook does not have.")
            return None
        column = column_number(match["column"])
        first_row = int(match["row"])
        last_row = int(match["end_row"]) if match["end_row"] else None
        values: list[Any] = []
        rows = self.workbook.rows(sheet, min_row=first_row, max_row=last_row, min_col=column, max_col=column)
        for offset, (value,) in enumerate(rows):
            value = _clean(value)
            if value is None:
                break
            if isinstance(value, bool) or not isinstance(value, int | float):
                self.error(f"{sheet}!{match['column']}{first_row + offset} {cell.template_id}", value,
                           "number", f"{value!r} is not a number.")
                return None
            values.append(value)
        return values

    # -- the scalar sheet --------------------------------------------------------------------------------

    def read_inputs(self, sheet_name: str) -> tuple[dict[str, set[str]], list[ScalarItem]]:
        """Read the scalar sheet: per cycle the ids given explicitly for it, and every value given,
        those for one cycle first (a value for all cycles only fills the cycles that lack one)."""
        rows = self.workbook.rows(sheet_name, max_col=12)
        id_column, value_columns, first_row = _inputs_layout(rows)
        explicit: dict[str, set[str]] = {name: set() for name in CYCLES}
        per_cycle: list[ScalarItem] = []
        broadcast: list[ScalarItem] = []
        for row_number, row in enumerate(rows[first_row:], start=first_row + 1):
            raw = row[id_column] if id_column < len(row) else None
            if not isinstance(raw, str) or not raw.strip():
                continue
            template_id = parse_template_id(raw)
            for column, column_cycle in value_columns.items():
                if column >= len(row) or _clean(row[column]) is None:
                    continue
                cycle = column_cycle or template_id.cycle
                cell = CellRef(sheet_name, column_letters(column + 1), row_number,
                               template_id.name + (f" [{cycle}]" if cycle else ""))
                value = self.scalar(row[column], cell)
                if value is None:
                    continue
                if cycle is None:
                    broadcast.append((template_id, None, value, cell))
                else:
                    per_cycle.append((template_id, cycle, value, cell))
                    if template_id.name not in TEST_SETTINGS:
                        explicit[cycle].add(template_id.name)
        return explicit, per_cycle + broadcast

    def assign(self, template_id: TemplateId, cycle: str | None, value: Any, cell: CellRef,
               present: set[str]) -> None:
        name = template_id.name
        if template_id.target:
            self.assign_target(name, cycle, value, cell, present)
            return
        if template_id.scope in ("plan", "config") or (
            template_id.scope == "flag" and name not in ALLOWED_FLAGS
        ):
            self.put_engineering(f"{template_id.scope}.{name}", value, cell)
            return
        if template_id.scope == "dice":
            if name == "input_type" and str(value).strip().lower() not in ("pure ice", "ice"):
                self.error(cell.at(), value, "unsupported_powertrain",
                           f"{value!r} is not a conventional (pure ICE) vehicle, the only kind this service "
                           "correlates.")
            return
        if template_id.scope == "meta":
            self.warn(cell.at(), "unused_input", f"{template_id.raw.strip()} is not used by this model.")
            return
        name = VEHICLE_ALIASES.get(name, name)
        if cycle is not None and cycle not in present:
            # only a test setting can name a cycle the workbook does not test (the older template has a
            # row for each cycle, filled in or not)
            self.warn(cell.at(), "unused_input",
                      f"{name} = {_display(value)!r} is given for {cycle}, which the workbook does not test; "
                      "it is ignored.")
        elif name == "n_wheel_drive" and cycle is not None:
            self.put(f"{CYCLE_KEYS[cycle]}.n_wheel_drive", value, cell)
        elif name in VEHICLE_FIELDS:
            self.put(VEHICLE_FIELDS[name], value, cell)
        elif name in ROAD_LOAD_FIELDS or name in WLTP_ONLY_FIELDS:
            wltp_only = name in WLTP_ONLY_FIELDS
            sub_path = WLTP_ONLY_FIELDS.get(name) or ROAD_LOAD_FIELDS[name]
            if cycle is None:
                for each in sorted(present):
                    path = f"{CYCLE_KEYS[each]}.{sub_path}"
                    if (each in WLTP_CYCLES or not wltp_only) and path not in self.cells:
                        self.put(path, value, cell)
            elif cycle in NEDC_CYCLES and wltp_only:
                # e.g. an NEDC initial temperature: a model input the regulation does not allow (§1.4).
                self.put_engineering(f"{name} {cycle}", value, cell)
            else:
                self.put(f"{CYCLE_KEYS[cycle]}.{sub_path}", value, cell)
        elif name.startswith(UNUSED_TEMPLATE_PREFIXES) or name in UNUSED_TEMPLATE_IDS:
            if value == []:
                return
            self.warn(cell.at(), "unused_input",
                      f"{name} = {_display(value)!r} is a template input this model does not use; it is ignored.")
        else:
            self.put_engineering(name if cycle is None else f"{name} {cycle}", value, cell)

    def assign_target(self, name: str, cycle: str | None, value: Any, cell: CellRef, present: set[str]) -> None:
        cycles = [cycle] if cycle else sorted(present)
        for each in cycles:
            table = WLTP_TARGETS if each in WLTP_CYCLES else NEDC_TARGETS
            path = f"{CYCLE_KEYS[each]}.{table.get(name)}"
            if name in table and (cycle is not None or path not in self.cells):
                self.put(path, value, cell)
        # Other targets (hybrid ranges, charge-sustaining values…) are comparison data of other models.

    # -- time series ---------------------------------------------------------------------------------------

    def read_series(self, sheet_name: str, table: dict[str, str]) -> dict[str, np.ndarray]:
        header_rows = self.workbook.rows(sheet_name, max_row=3)
        if len(header_rows) < 3 or header_rows[2] is None or not header_rows[2] or header_rows[2][0] is None:
            return {}
        ids = [_clean(value) for value in header_rows[1]]
        ids = [value if isinstance(value, str) else None for value in ids]
        width = max((index + 1 for index, value in enumerate(ids) if value), default=0)
        if not width or ids[0] is None or parse_template_id(ids[0]).name != "times":
            found = ids[0] if ids else None
            self.error(f"{sheet_name}!A2", found, "series_header",
                       f"{'nothing' if found is None else repr(found)} is here instead of 'times', the first of "
                       "the series ids row 2 must hold.")
            return {}
        columns = self.workbook.series(sheet_name, SERIES_FIRST_ROW, width)
        series: dict[str, np.ndarray] = {}
        for index, raw in enumerate(ids[:width]):
            if raw is None:
                continue
            template_id = parse_template_id(raw)
            if template_id.target and raw.strip() not in table:
                continue  # target series (engineering comparisons) are never model inputs
            key = raw.strip() if raw.strip() in table else template_id.name
            cell = CellRef(sheet_name, column_letters(index + 1), SERIES_FIRST_ROW, template_id.raw.strip())
            if key not in table:
                if columns.has_values(index):
                    if template_id.name in UNUSED_SERIES or template_id.cycle:
                        self.warn(cell.at(), "unused_input",
                                  f"Series {template_id.raw.strip()} is not used by this model; it is ignored.")
                    else:
                        self.put_engineering(f"{template_id.name} {sheet_name}", "<series>", cell)
                continue
            array = self.column_array(columns.values(index), cell)
            self.cells[table[key]] = cell
            if array is not None:
                series[table[key]] = array
            elif columns.has_values(index):
                self.unreadable.add(table[key])
        return series

    def column_array(self, values: np.ndarray | tuple, cell: CellRef) -> np.ndarray | None:
        if isinstance(values, np.ndarray):
            return values
        kinds = set(map(type, values))
        if kinds <= {int, float}:
            return np.array(values, dtype=float)
        if kinds == {type(None)}:
            return None
        for offset, value in enumerate(values):
            if value is None:
                self.error(cell.at(offset), None, "series_gap",
                           "an empty cell inside the series: every second needs a value.")
                return None
            if isinstance(value, bool) or not isinstance(value, int | float):
                shown = value.strip() if isinstance(value, str) else value
                rule = "formula_error" if isinstance(shown, str) and shown.upper() in EXCEL_ERROR_VALUES else "number"
                self.error(cell.at(offset), shown, rule, f"{shown!r} is not a number.")
                return None
        return None


SERIES_FIRST_ROW = 3


def read_workbook(data: bytes) -> WorkbookCase:
    """Read a CO2MPAS input workbook (bytes) into the JSON form of ``CaseInput``.

    Never raises for a bad file: the problems are returned in ``errors`` (container, sheets, cells).
    """
    container_errors = check_zip_container(data)
    if container_errors:
        return WorkbookCase({}, Locator(), container_errors)
    try:
        return _read(Workbook(data))
    except InputReadAbort as abort:
        return WorkbookCase({}, Locator(), [abort.error])
    except (XlsxError, KeyError, ValueError, TypeError, IndexError, SyntaxError, zipfile.BadZipFile, EOFError,
            OSError, zlib.error) as error:  # a damaged part found while reading it (SyntaxError: XML ParseError)
        return WorkbookCase({}, Locator(), [InputError("file", None, "xlsx_unreadable",
                                                       f"The workbook cannot be read: {type(error).__name__}: {error}"
                                                       + ("" if str(error).endswith(".") else "."))])


class InputReadAbort(Exception):
    """A problem that stops reading (no scalar sheet): nothing more can be said about the file."""

    def __init__(self, error: InputError):
        self.error = error
        super().__init__(error.message)


def _read(workbook: Workbook) -> WorkbookCase:
    reader = _Reader(workbook)
    inputs_sheet = next((name for name in ("Inputs.mt", "Inputs") if name in workbook.sheetnames), None)
    if inputs_sheet is None:
        raise InputReadAbort(InputError("sheet Inputs.mt", None, "missing_sheet",
                                        "missing, and no 'Inputs' sheet either: this is not the CO2MPAS input "
                                        f"template, whose scalar sheet it is (the workbook's sheets are "
                                        f"{', '.join(workbook.sheetnames)})."))
    explicit, scalar_items = reader.read_inputs(inputs_sheet)
    wltp_series: dict[str, dict[str, np.ndarray]] = {}
    for cycle in WLTP_CYCLES:
        if cycle in workbook.sheetnames:
            wltp_series[cycle] = reader.read_series(cycle, WLTP_SERIES)
            _keep_cells(reader, CYCLE_KEYS[cycle] + ".series", WLTP_SERIES.values())
    present = {cycle for cycle in WLTP_CYCLES if wltp_series.get(cycle) or explicit[cycle]}
    present |= {cycle for cycle in NEDC_CYCLES if explicit[cycle]}
    for template_id, cycle, value, cell in scalar_items:
        reader.assign(template_id, cycle, value, cell, present)
    for cycle in WLTP_CYCLES:
        if cycle in present:
            reader.document.setdefault(CYCLE_KEYS[cycle], {})["series"] = wltp_series.get(cycle, {})
        if cycle in present and cycle not in workbook.sheetnames:
            reader.error(f"sheet {cycle}", None, "missing_sheet",
                         f"missing, while {inputs_sheet} gives values for this test: its time series are needed.")
            reader.unreadable.add(f"{CYCLE_KEYS[cycle]}.series")
    for cycle in NEDC_CYCLES:
        if cycle in present and cycle in workbook.sheetnames:
            trace = reader.read_series(cycle, NEDC_SERIES)
            _keep_cells(reader, CYCLE_KEYS[cycle] + ".trace", NEDC_SERIES.values())
            if "velocity_kmh" in trace:
                reader.document.setdefault(CYCLE_KEYS[cycle], {})["trace"] = trace
            elif "gears" in trace:
                reader.error(reader.cells[CYCLE_KEYS[cycle] + ".trace.gears"].at(), None, "nedc_trace",
                             "no velocities are given beside these.")
    if "prediction.WLTP" in workbook.sheetnames:
        rows = workbook.rows("prediction.WLTP", min_row=3, max_row=3, max_col=6)
        if rows and any(value is not None for value in rows[0]):
            reader.warn("prediction.WLTP!A3", "unused_input",
                        "The prediction.WLTP sheet is not used: the WLTP self-check runs on the theoretical WLTC.")
    if reader.engineering:
        reader.document["engineering"] = reader.engineering
    reader.cells.update(reader.engineering_cells)
    template_names = _template_names(inputs_sheet)
    return WorkbookCase(reader.document, Locator(reader.cells, template_names), reader.errors, reader.warnings,
                        reader.unreadable)


def _keep_cells(reader: _Reader, prefix: str, fields) -> None:
    """Re-key the series cells just read (stored by field name) under their cycle's model path."""
    for name in set(fields):
        if name in reader.cells:
            reader.cells[f"{prefix}.{name}"] = reader.cells.pop(name)
        if name in reader.unreadable:
            reader.unreadable.remove(name)
            reader.unreadable.add(f"{prefix}.{name}")


def _inputs_layout(rows: list[tuple]) -> tuple[int, dict[int, str | None], int]:
    """Find the id column, the value columns (column index -> cycle, ``None`` for all cycles) and the
    first data row from the header: ``Name | ALL | WLTP-H …`` (version 4), ``Name | Value`` (versions 2
    and 3, whose ids carry their cycle); without a header: ids in B, values in C."""
    for row_index, row in enumerate(rows[:10]):
        labels = [str(value).strip().upper() if isinstance(value, str) else "" for value in row]
        if "ALL" in labels:
            all_column = labels.index("ALL")
            columns: dict[int, str | None] = {all_column: None}
            for index, label in enumerate(labels):
                if label.replace("_", "-") in CYCLES:
                    columns[index] = label.replace("_", "-")
            return max(all_column - 1, 0), columns, row_index + 1
        if labels[1:3] == ["NAME", "VALUE"]:
            return 1, {2: None}, row_index + 1
    return 1, {2: None}, 0


def _template_names(sheet: str) -> dict[str, str]:
    """Model path -> template id, to name a missing value the way the template does."""
    names = {path: f"{sheet} {'flag.' if template_id in ALLOWED_FLAGS else ''}{template_id}"
             for template_id, path in VEHICLE_FIELDS.items()}
    for cycle, key in CYCLE_KEYS.items():
        tables = [ROAD_LOAD_FIELDS] + ([WLTP_ONLY_FIELDS] if cycle in WLTP_CYCLES else [])
        for table in tables:
            for template_id, sub_path in table.items():
                names.setdefault(f"{key}.{sub_path}", f"{sheet} {template_id} [{cycle}]")
        targets = WLTP_TARGETS if cycle in WLTP_CYCLES else NEDC_TARGETS
        for template_id, sub_path in targets.items():
            names[f"{key}.{sub_path}"] = f"{sheet} target {template_id} [{cycle}]"
        names[f"{key}.series"] = f"sheet {cycle}"
        names[key] = f"{sheet} [{cycle}] and sheet {cycle}"
        names[f"{key}.n_wheel_drive"] = f"{sheet} n_wheel_drive [{cycle}]"
        for template_id, field_name in WLTP_SERIES.items():
            names.setdefault(f"{key}.series.{field_name}", f"{cycle}!{template_id}")
    return names


def _same(left: Any, right: Any) -> bool:
    if isinstance(left, list) or isinstance(right, list):
        return list(left) == list(right) if isinstance(left, list) and isinstance(right, list) else False
    return left == right


def _display(value: Any) -> Any:
    return value if not isinstance(value, list) else f"[{', '.join(map(str, value[:6]))}{', …' if len(value) > 6 else ''}]"


def _jsonable(value: Any) -> Any:
    if isinstance(value, bool | int | float | str) or value is None:
        return value
    if isinstance(value, list):
        return [_jsonable(item) for item in value]
    return str(value)
