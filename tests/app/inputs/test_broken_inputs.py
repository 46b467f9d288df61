"""A corpus of broken inputs, made here from the demo (openpyxl) and from its JSON form: each one is
refused with ``InputErrors`` whose error names the field, and ``co2ta check`` exits 2 with the list."""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys
import zipfile
from datetime import datetime

import openpyxl
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from app.cli import main
from app.inputs import MAX_UPLOAD_BYTES, InputErrors, demo_path, load_input
from tests.app.inputs.conftest import inputs_mt_row, mutated_json, mutated_xlsx, slim_demo_bytes


def errors_of(data: bytes, mode: str = "declaration", filename: str | None = None) -> list:
    with pytest.raises(InputErrors) as raised:
        load_input(data, mode=mode, filename=filename)
    assert raised.value.errors, "InputErrors must carry at least one error"
    for error in raised.value.errors:
        assert error.loc and error.rule and error.message
    return raised.value.errors


def assert_names(errors: list, field: str, rule: str | None = None) -> None:
    matching = [e for e in errors if field in e.loc and (rule is None or e.rule == rule)]
    assert matching, f"no error names {field!r} (rule {rule}): {[(e.loc, e.rule) for e in errors]}"


def set_cell(sheet: str, cell: str, value):
    def mutate(workbook):
        workbook[sheet][cell] = value
    return mutate


def set_input(template_id: str, column: str, value):
    def mutate(workbook):
        workbook["Inputs.mt"][f"{column}{inputs_mt_row(workbook, template_id)}"] = value
    return mutate


def add_inputs(*cells):
    def mutate(workbook):
        sheet = workbook["Inputs.mt"]
        row = sheet.max_row + 1
        for template_id, column, value in cells:
            sheet[f"B{row}"], sheet[f"{column}{row}"] = template_id, value
            row += 1
    return mutate


FAMILY_ID = ("flag.vehicle_family_id", "C", "IP-10-AAA-2017-0000")


def swap_times(workbook):
    sheet = workbook["WLTP-H"]
    sheet["A100"], sheet["A101"] = sheet["A101"].value, sheet["A100"].value


def shorten_wltp_l(workbook):
    workbook["WLTP-L"].delete_rows(1000, 900)


def manual_with_torque_converter(workbook):
    set_input("gear_box_type", "C", "manual")(workbook)
    set_input("has_torque_converter", "C", 1)(workbook)
    set_input("has_lean_burn", "C", 1)(workbook)


XLSX_CORPUS = {
    "removed sheet": (lambda wb: wb.remove(wb["WLTP-H"]), "declaration", "WLTP-H", "missing_sheet"),
    "removed helper sheet": (lambda wb: wb.remove(wb["gear_box_ratios"]), "declaration", "gear_box_ratios",
                             "missing_sheet"),
    "text in number cell": (set_input("test_mass", "D", "heavy"), "declaration", "test_mass", "float_parsing"),
    "text in series": (set_cell("WLTP-H", "F50", "n/a"), "declaration", "WLTP-H!F50 engine_speeds_out", "number"),
    "formula error (NaN)": (set_cell("WLTP-L", "G70", "#NUM!"), "declaration", "WLTP-L!G70", "formula_error"),
    "negative mass": (set_input("test_mass", "G", -1632), "declaration", "NEDC-H", "greater_than_equal"),
    "unsorted times": (swap_times, "declaration", "WLTP-H!A10", "ascending"),
    "too short series": (shorten_wltp_l, "declaration", "wltp_l.series.times_s", "cycle_length"),
    "bad family id": (add_inputs(("flag.vehicle_family_id", "C", "XX-123")), "declaration",
                      "vehicle_family_id", "value_error"),
    "bad tyre code": (set_input("tyre_code", "C", "round and black"), "declaration", "tyre_code", "value_error"),
    "forbidden TA input": (add_inputs(FAMILY_ID, ("initial_state_of_charge", "D", 80)), "ta",
                           "initial_state_of_charge", "ta_whitelist"),
    "NEDC initial temperature in TA": (add_inputs(FAMILY_ID, ("calibration.initial_temperature", "G", 25)), "ta",
                                       "initial_temperature", "ta_whitelist"),
    "inconsistent flags": (manual_with_torque_converter, "declaration", "has_torque_converter",
                           "no_torque_converter_manual"),
    "date in a number cell": (set_input("engine_capacity", "C", datetime(2024, 1, 2)),
                              "declaration", "engine_capacity", "float_type"),
    "engineering flag in TA": (add_inputs(FAMILY_ID, ("flag.engineering_mode", "C", 1)), "ta",
                               "flag.engineering_mode", "ta_whitelist"),
    "kelvin coolant": (lambda wb: [setattr(wb["WLTP-H"][f"G{row}"], "value", wb["WLTP-H"][f"G{row}"].value + 273.15)
                                   for row in range(3, 1804)], "declaration", "engine_coolant_temperatures",
                       "unit_kelvin"),
}


@pytest.mark.parametrize("name", sorted(XLSX_CORPUS))
def test_broken_workbook_is_refused_naming_the_field(name, slim_demo_xlsx):
    mutate, mode, field, rule = XLSX_CORPUS[name]
    data = mutated_xlsx(slim_demo_xlsx, mutate)
    assert_names(errors_of(data, mode), field, rule)
    if name == "inconsistent flags":
        assert_names(errors_of(data, mode), "has_lean_burn", "lean_burn_positive_only")


def test_forbidden_input_is_dropped_in_declaration_and_kept_in_engineering_mode(slim_demo_xlsx):
    data = mutated_xlsx(slim_demo_xlsx, add_inputs(FAMILY_ID, ("initial_state_of_charge", "D", 80),
                                                   ("fuel_density", "C", 835)))
    declared = load_input(data, mode="declaration")
    assert declared.case.engineering is None
    dropped = [w for w in declared.warnings if w.code == "dropped_input"]
    assert dropped and "initial_state_of_charge" in dropped[0].message and "fuel_density" in dropped[0].message
    engineering = load_input(data, mode="engineering")
    assert engineering.case.engineering.fuel_density_g_l == 835
    assert engineering.case.engineering.other_inputs == {"initial_state_of_charge WLTP-H": 80}
    assert engineering.to_simcore().vehicle.fuel.density_g_l == 835


def test_older_template_names_with_cycle_suffixes_are_read(slim_demo_xlsx):
    def older(workbook):
        set_input("test_mass", "D", None)(workbook)
        add_inputs(("vehicle_mass WLTP-H", "C", 1816), ("calibration.initial_temperature WLTP-L", "C", 22.5),
                   ("ki_factor", "C", 1.0))(workbook)
    validated = load_input(mutated_xlsx(slim_demo_xlsx, older))
    assert validated.case.wltp_h.road_load.test_mass_kg == 1816
    assert validated.case.wltp_l.initial_temperature_c == 22.5
    assert validated.case.technologies.ki_multiplicative == 1.0


def test_truncated_workbook_is_refused():
    data = demo_path().read_bytes()
    errors = errors_of(data[: len(data) // 2], filename="demo.xlsx")
    assert errors[0].rule == "xlsx_container" and errors[0].loc == "file"


def test_zip_bomb_is_refused_before_decompression():
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("[Content_Types].xml", "<Types/>")
        archive.writestr("xl/workbook.xml", "<workbook/>")
        archive.writestr("xl/worksheets/sheet1.xml", b"\0" * (64 * 1024 * 1024))
    data = buffer.getvalue()
    assert len(data) < 1024 * 1024
    errors = errors_of(data)
    assert errors[0].rule == "zip_compression_ratio" and "sheet1.xml" in errors[0].loc


def test_oversized_and_non_workbook_inputs_are_refused():
    assert errors_of(b"\0" * (MAX_UPLOAD_BYTES + 1))[0].rule == "max_upload_size"
    assert errors_of(b"")[0].rule == "empty"
    assert errors_of(b"\xd0\xcf\x11\xe0rest of an xls")[0].rule == "format"
    assert errors_of(b"not json at all")[0].rule == "format"
    assert errors_of(b'{"fuel": }')[0].rule == "json_syntax"
    assert errors_of(b"[1, 2, 3]")[0].rule == "json_object"
    assert errors_of(b"\xff\xfe{}")[0].rule == "format"


def _first_series(document):
    return document["wltp_h"]["series"]


JSON_CORPUS = {
    "negative mass": (lambda d: d["wltp_h"]["road_load"].update(test_mass_kg=-5), "declaration",
                      "wltp_h.road_load.test_mass_kg", "greater_than_equal"),
    "text in number": (lambda d: d["engine"].update(capacity_cc="big"), "declaration", "engine.capacity_cc",
                       "float_parsing"),
    "NaN in series": (lambda d: _first_series(d)["coolant_temperature_c"].__setitem__(17, math.nan), "declaration",
                      "wltp_h.series.coolant_temperature_c[17]", "finite"),
    "NaN scalar": (lambda d: d["wltp_h"]["road_load"].update(f0_n=math.nan), "declaration", "wltp_h.road_load.f0_n",
                   "finite_number"),
    "unsorted times": (lambda d: _first_series(d)["times_s"].__setitem__(5, 2.0), "declaration",
                       "wltp_h.series.times_s[5]", "ascending"),
    "gap in times": (lambda d: _first_series(d)["times_s"].__setitem__(5, 5.5), "declaration",
                     "wltp_h.series.times_s", "sampling_1hz"),
    "too short series": (lambda d: [series.__setitem__(name, values[:900]) for series in [_first_series(d)]
                                    for name, values in list(series.items()) if values is not None],
                         "declaration", "wltp_h.series.times_s", "cycle_length"),
    "series of other length": (lambda d: _first_series(d).update(engine_speed_rpm=_first_series(d)["engine_speed_rpm"][:-1]),
                               "declaration", "wltp_h.series.engine_speed_rpm", "same_length"),
    "boolean in series": (lambda d: _first_series(d)["velocity_kmh"].__setitem__(40, True), "declaration",
                          "wltp_h.series.velocity_kmh", "value_error"),
    "text in series": (lambda d: _first_series(d)["velocity_kmh"].__setitem__(40, "1"), "declaration",
                       "wltp_h.series.velocity_kmh", "value_error"),
    "negative velocity": (lambda d: _first_series(d)["velocity_kmh"].__setitem__(300, -3.0), "declaration",
                          "wltp_h.series.velocity_kmh[300]", "non_negative"),
    "engine speed far above the full-load curve": (
        lambda d: _first_series(d)["engine_speed_rpm"].__setitem__(500, 90_000.0), "declaration",
        "wltp_h.series.engine_speed_rpm[500]", "engine_speed_limit"),
    "velocity jump": (lambda d: _first_series(d)["velocity_kmh"].__setitem__(1000, 120.0), "declaration",
                      "wltp_h.series.velocity_kmh[1000]", "velocity_step"),
    "coolant below -40 °C": (lambda d: _first_series(d)["coolant_temperature_c"].__setitem__(300, -273.0),
                             "declaration", "wltp_h.series.coolant_temperature_c[300]", "coolant_range"),
    "alternator current beyond the alternator": (
        lambda d: _first_series(d)["alternator_current_a"].__setitem__(1200, -400.0), "declaration",
        "wltp_h.series.alternator_current_a[1200]", "alternator_current_limit"),
    "battery current beyond the battery": (
        lambda d: _first_series(d)["battery_current_a"].__setitem__(1500, 1500.0), "declaration",
        "wltp_h.series.battery_current_a[1500]", "battery_current_limit"),
    "bag phases not contiguous": (lambda d: _first_series(d).update(
        bag_phases=[1] * 500 + [2] * 500 + [1] * 300 + [3] * 501), "declaration", "wltp_h.series.bag_phases",
        "bag_phases_contiguous"),
    "bad family id": (lambda d: d.update(vehicle_family_id="IP-1-A"), "declaration", "vehicle_family_id",
                      "value_error"),
    "missing family id in TA": (lambda d: d.pop("vehicle_family_id", None), "ta", "vehicle_family_id",
                                "ta_required"),
    "bad tyre code": (lambda d: d["drivetrain"].update(tyre_code="195/55R99"), "declaration",
                      "drivetrain.tyre_code", "value_error"),
    "forbidden TA input": (lambda d: d.update(vehicle_family_id="IP-10-AAA-2017-0000",
                                              engineering={"other_inputs": {"co2_params": {"a": 0.4}}}),
                           "ta", "engineering.other_inputs.co2_params", "ta_whitelist"),
    "Ki without regeneration": (lambda d: d["technologies"].update(ki_multiplicative=1.05), "declaration",
                                "technologies.ki_multiplicative", "ki_needs_regeneration"),
    "SCR with positive ignition": (lambda d: d["fuel"].update(fuel_type="gasoline"), "declaration",
                                   "technologies.has_selective_catalytic_reduction", "scr_not_positive"),
    "cylinder deactivation without ratios": (lambda d: d["technologies"].update(has_cylinder_deactivation=True),
                                             "declaration", "technologies.active_cylinder_ratios",
                                             "cylinder_deactivation_ratios"),
    "NEDC gears for automatic": (lambda d: d["nedc_h"]["trace"].update(gears=[0.0] * 1181), "declaration",
                                 "nedc_h.trace.gears", "nedc_gears_manual_only"),
    "typo in a field name": (lambda d: d["engine"].update(capacity_ccm=2433), "declaration", "engine.capacity_ccm",
                             "extra_forbidden"),
    "missing required field": (lambda d: d["drivetrain"].pop("tyre_code"), "declaration", "drivetrain.tyre_code",
                               "missing"),
}


@pytest.mark.parametrize("name", sorted(JSON_CORPUS))
def test_broken_json_is_refused_naming_the_field(name, demo_case_json):
    mutate, mode, field, rule = JSON_CORPUS[name]
    assert_names(errors_of(mutated_json(demo_case_json, mutate), mode), field, rule)


def test_all_errors_are_reported_at_once(demo_case_json):
    def several(document):
        document["wltp_h"]["road_load"]["test_mass_kg"] = -1
        document["drivetrain"]["tyre_code"] = "none"
        document["engine"]["stroke_mm"] = "long"
        document["wltp_l"]["series"]["times_s"][10] = 3.0
    errors = errors_of(mutated_json(demo_case_json, several))
    assert {"wltp_h.road_load.test_mass_kg", "drivetrain.tyre_code", "engine.stroke_mm",
            "wltp_l.series.times_s[10]"} <= {e.loc for e in errors}


def test_check_command_lists_the_errors_and_exits_2(tmp_path, demo_case_json):
    broken = tmp_path / "broken.json"
    broken.write_bytes(mutated_json(demo_case_json, lambda d: d["wltp_h"]["road_load"].update(test_mass_kg=-5)))
    runner = CliRunner()
    outcome = runner.invoke(main, ["check", str(broken), "--json"])
    assert outcome.exit_code == 2
    body = json.loads(outcome.output)
    assert body["valid"] is False and body["errors"][0]["loc"] == "wltp_h.road_load.test_mass_kg"
    outcome = runner.invoke(main, ["check", str(tmp_path / "missing.xlsx")])
    assert outcome.exit_code == 2 and "Cannot read" in outcome.output


def test_check_command_as_a_real_process(tmp_path):
    truncated = tmp_path / "truncated.xlsx"
    truncated.write_bytes(demo_path().read_bytes()[:5000])
    command = [sys.executable, "-m", "app.cli", "check"]
    failed = subprocess.run(command + [str(truncated), "--mode", "ta"], capture_output=True, text=True, timeout=120)
    assert failed.returncode == 2
    assert "Traceback" not in failed.stderr and "xlsx" in failed.stderr
    missing_id = subprocess.run(command + [str(demo_path()), "--mode", "ta"], capture_output=True, text=True,
                                timeout=120)
    assert missing_id.returncode == 2 and "vehicle_family_id" in missing_id.stderr
    valid = subprocess.run(command + [str(demo_path(ta=True)), "--mode", "ta", "--json"], capture_output=True,
                           text=True, timeout=120)
    assert valid.returncode == 0, valid.stderr
    assert json.loads(valid.stdout)["family_id"] == "IP-10-AAA-2017-0000"


def test_broken_extra_cycle_is_refused_in_engineering_mode(demo_case_json):
    extra = {"name": "short", "road_load": demo_case_json["nedc_h"]["road_load"], "times_s": [0, 1, 3],
             "velocity_kmh": [0, 5], "phase_names": ["all"], "phase_bounds_s": [0, 10],
             "initial_temperature_c": 20, "initial_state_of_charge_pct": 90}
    errors = errors_of(mutated_json(demo_case_json, lambda d: d.update(engineering={"extra_cycles": [extra]})),
                       "engineering")
    assert_names(errors, "engineering.extra_cycles.0.times_s", "sampling_1hz")
    assert_names(errors, "engineering.extra_cycles.0.velocity_kmh", "same_length")
    assert_names(errors, "engineering.extra_cycles.0.phase_bounds_s", "phase_bounds")


def test_a_workbook_that_is_not_the_template_is_refused():
    workbook = openpyxl.Workbook()
    workbook.active.title = "Data"
    workbook.active["A1"] = "speed"
    buffer = io.BytesIO()
    workbook.save(buffer)
    errors = errors_of(buffer.getvalue())
    assert len(errors) == 1 and errors[0].rule == "missing_sheet" and errors[0].loc == "sheet Inputs.mt"
    assert "not the CO2MPAS input template" in errors[0].message


def test_removed_wltp_sheet_is_reported_once(slim_demo_xlsx):
    errors = errors_of(mutated_xlsx(slim_demo_xlsx, lambda wb: wb.remove(wb["WLTP-L"])))
    assert [(e.loc, e.rule) for e in errors] == [("sheet WLTP-L", "missing_sheet")]


@settings(max_examples=20, deadline=None)
@given(positions=st.lists(st.integers(min_value=0, max_value=10**9), min_size=1, max_size=8), flip=st.integers(1, 255))
def test_damaged_workbooks_give_input_errors(positions, flip):
    damaged = bytearray(slim_demo_bytes())
    for position in positions:
        damaged[4 + position % (len(damaged) - 4)] ^= flip  # keep the zip magic: damage the content
    try:
        load_input(bytes(damaged))
    except InputErrors as raised:
        assert all(error.loc and error.message for error in raised.errors)


def test_ta_mode_requires_the_obd_and_current_series(demo_case_json):
    def without_currents(document):
        document["vehicle_family_id"] = "IP-10-AAA-2017-0000"
        document["wltp_l"]["series"]["alternator_current_a"] = None
    data = mutated_json(demo_case_json, without_currents)
    errors = errors_of(data, "ta")
    assert [(e.loc, e.rule) for e in errors] == [("wltp_l.series.alternator_current_a", "ta_required")]
    warnings = load_input(data, mode="declaration").warnings
    assert any(w.code == "missing_series" and "alternator_current_a" in w.loc for w in warnings)
