"""Every refusal of the input layer, rule by rule, reads as one plain sentence: ``loc: message``, the
message saying what is wrong with the value found there without naming the place again, and showing
that value (a missing one has none; never the object around it). ``RULES`` makes each rule break on a
real input (the demo's JSON form or a workbook changed with openpyxl); a rule the source names and
``RULES`` does not is a failure, so that a new rule comes with its message checked."""

from __future__ import annotations

import ast
import io
import json
import math
import re
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from fastapi.testclient import TestClient

from app.cli import main
from app.config import Settings
from app.inputs import MAX_UPLOAD_BYTES, InputErrors, ValidatedInput, demo_path, load_input, load_input_path
from app.inputs.errors import shown
from app.inputs.excel import MAX_UNCOMPRESSED_BYTES, MAX_ZIP_ENTRIES
from app.main import create_app
from tests.app.inputs.conftest import mutated_json, mutated_xlsx, slim_demo_bytes
from tests.app.inputs.test_broken_inputs import add_inputs, set_cell, set_input
from tests.app.service.access_helpers import bearer, organisation_key

FAMILY_ID = "IP-10-AAA-2017-0000"
INPUTS_DIR = Path(__file__).resolve().parents[3] / "app" / "inputs"
PNG = b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR\0\0\0\x01"
T1_FROM_1500_RPM = {"idle_speed_rpm": 800, "full_load_speeds_rpm": [1500, 2000, 2500, 3000, 3500, 3800, 4500],
                    "full_load_powers_kw": [40, 55, 68, 78, 85, 88, 80]}


def _series(name: str, change):
    def mutate(document):
        series = document["wltp_h"]["series"]
        series[name] = change(series[name])
    return mutate


def _set(section: str, **values):
    def mutate(document):
        target = document
        for part in section.split("."):
            target = target[part]
        target.update(values)
    return mutate


def _all(*mutations):
    def mutate(document):
        for each in mutations:
            each(document)
    return mutate


def _extra_cycle(document):
    extra = {"name": "short", "road_load": document["nedc_h"]["road_load"], "times_s": [0], "velocity_kmh": [0],
             "phase_names": ["all"], "phase_bounds_s": [0, 10], "initial_temperature_c": 20,
             "initial_state_of_charge_pct": 90}
    document["engineering"] = {"extra_cycles": [extra, {**extra, "times_s": [0, 1, 2], "velocity_kmh": [0, 5]}]}


def _shifted(values, seconds=5):
    return list(np.roll(values, seconds))


def _no_nedc_velocities(workbook):
    sheet = workbook["NEDC-H"]
    for row in range(3, sheet.max_row + 1):
        sheet[f"B{row}"] = None
        sheet[f"C{row}"] = 1


def _zip(entries: dict[str, bytes], compression=zipfile.ZIP_DEFLATED) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=compression) as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    return buffer.getvalue()


def _expanding_beyond_the_limit() -> bytes:
    """A small workbook zip whose directory claims a part larger than the uncompressed limit."""
    data = bytearray(_zip({"[Content_Types].xml": b"<Types/>", "xl/workbook.xml": b"<workbook/>"},
                          zipfile.ZIP_STORED))
    directory = data.rfind(b"PK\x01\x02")
    data[directory + 24 : directory + 28] = struct.pack("<I", MAX_UNCOMPRESSED_BYTES + 1)
    return bytes(data)


def _from_canonical_changed():
    validated = load_input_path(demo_path())
    ValidatedInput.from_canonical(validated.canonical_json() + b" ", canonical_sha256="0" * 64, mode="declaration",
                                  warnings=[], source_format="xlsx", raw_sha256=validated.raw_sha256)


# rule: (what makes it break, the mode); what is JSON bytes when it is a function of the demo's JSON
# form, a workbook when it is a function of an openpyxl workbook (wrapped by _xlsx), otherwise bytes
# or a callable raising InputErrors.
def _xlsx(mutate):
    return lambda: mutated_xlsx(slim_demo_bytes(), mutate)


RULES = {
    # the file
    "empty": (lambda: b"", "declaration"),
    "max_upload_size": (lambda: b"\0" * (MAX_UPLOAD_BYTES + 1), "declaration"),
    "mode": (lambda: lambda: load_input(b"{}", mode="certification"), "declaration"),
    "bytes": (lambda: lambda: load_input("{}"), "declaration"),
    "file": (lambda: lambda: load_input_path("/nonexistent/case.xlsx"), "declaration"),
    "format": (lambda: PNG, "declaration"),
    "format (text)": (lambda: b"speed;time\n1;2\n", "declaration"),
    "format (xls)": (lambda: b"\xd0\xcf\x11\xe0rest of an xls", "declaration"),
    "json_syntax": (lambda: b'{"fuel": {"fuel_type": }}', "declaration"),
    "json_object": (lambda: b"[1, 2, 3]", "declaration"),
    "json_depth": (lambda: b'{"a": ' * 40 + b"1" + b"}" * 40, "declaration"),
    "canonical_sha256": (lambda: _from_canonical_changed, "declaration"),
    "xlsx_container": (lambda: demo_path().read_bytes()[:5000], "declaration"),
    "xlsx_container (named)": (lambda: lambda: load_input(b"{}", filename="case.xlsx"), "declaration"),
    "zip_entries": (lambda: _zip({f"part{index}": b"" for index in range(MAX_ZIP_ENTRIES + 1)}), "declaration"),
    "zip_uncompressed_size": (_expanding_beyond_the_limit, "declaration"),
    "zip_compression_ratio": (lambda: _zip({"xl/workbook.xml": b"\0" * (4 * 2**20)}), "declaration"),
    "xlsx_unreadable": (lambda: _zip({"[Content_Types].xml": b"<Types/>", "xl/workbook.xml": b"<workbook/>"}),
                        "declaration"),
    # the workbook's cells
    "missing_sheet": (_xlsx(lambda wb: wb.remove(wb["WLTP-H"])), "declaration"),
    "missing_sheet (helper)": (_xlsx(lambda wb: wb.remove(wb["gear_box_ratios"])), "declaration"),
    "missing_sheet (Inputs.mt)": (_xlsx(lambda wb: setattr(wb["Inputs.mt"], "title", "Data")), "declaration"),
    "conflicting_values": (_xlsx(add_inputs(("engine_capacity", "C", 1000))), "declaration"),
    "formula_error": (_xlsx(set_input("engine_capacity", "C", "#DIV/0!")), "declaration"),
    "formula_error (series)": (_xlsx(set_cell("WLTP-L", "G70", "#NUM!")), "declaration"),
    "reference": (_xlsx(set_input("gear_box_ratios", "C", "#gear box ratios")), "declaration"),
    "number": (_xlsx(set_cell("gear_box_ratios", "B3", "n/a")), "declaration"),
    "number (series)": (_xlsx(set_cell("WLTP-H", "F50", "n/a")), "declaration"),
    "unsupported_powertrain": (_xlsx(set_input("dice.input_type", "C", "Hybrid")), "declaration"),
    "series_header": (_xlsx(set_cell("WLTP-H", "A2", "time")), "declaration"),
    "series_gap": (_xlsx(set_cell("WLTP-H", "F50", None)), "declaration"),
    "nedc_trace": (_xlsx(_no_nedc_velocities), "declaration"),
    # the schema (pydantic's rules, reworded)
    "missing": (lambda: {"fuel": {}}, "declaration"),
    "extra_forbidden": (_set("engine", capacity_ccm=2433), "declaration"),
    "greater_than_equal": (_set("wltp_h.road_load", test_mass_kg=-5), "declaration"),
    "greater_than": (_set("drivetrain", gear_ratios=[3.5, -1]), "declaration"),
    "less_than_equal": (_set("electrics", alternator_nominal_power_kw=1e9), "declaration"),
    "literal_error": (_set("drivetrain", gearbox_type="robot"), "declaration"),
    "float_parsing": (_set("engine", capacity_cc="big"), "declaration"),
    "float_type": (_set("engine", capacity_cc=[2433]), "declaration"),
    "int_parsing": (_set("engine", n_cylinders="four"), "declaration"),
    "finite_number": (_set("wltp_h.road_load", f0_n=math.nan), "declaration"),
    "bool_parsing": (_set("technologies", has_start_stop="maybe"), "declaration"),
    "string_type": (_set("drivetrain", tyre_code=205), "declaration"),
    "string_too_long": (lambda document: document.update(input_version="4.4.1" * 5), "declaration"),
    "model_type": (lambda document: document.update(engine=[1, 2]), "declaration"),
    "list_type": (_set("drivetrain", gear_ratios=4.1), "declaration"),
    "too_long": (_set("engine", full_load_speeds_rpm=[1000.0] * 501), "declaration"),
    "value_error": (lambda document: document.update(vehicle_family_id="IP-1-A"), "declaration"),
    "value_error (tyre)": (_set("drivetrain", tyre_code="195/55R99"), "declaration"),
    "value_error (fuel)": (_set("fuel", fuel_type="water"), "declaration"),
    "value_error (series)": (_series("velocity_kmh", lambda v: v[:40] + [True] + v[41:]), "declaration"),
    # the rules of the case
    "vehicle_required": (lambda document: document.update(wltp_h=None, wltp_l=None), "declaration"),
    "vehicle_pair": (lambda document: document.update(nedc_h=None), "declaration"),
    "ta_whitelist": (lambda document: document.update(vehicle_family_id=FAMILY_ID, engineering={
        "fuel_density_g_l": 835, "other_inputs": {"co2_params": {"a": 0.4}, "initial_state_of_charge": 80}}), "ta"),
    "ta_required": (lambda document: document.update(vehicle_family_id=None), "ta"),
    "ta_required (series)": (lambda document: document.update(vehicle_family_id=FAMILY_ID) or
                             document["wltp_h"]["series"].update(alternator_current_a=None), "ta"),
    "ta_required (declared value)": (lambda document: document.update(vehicle_family_id=FAMILY_ID) or
                                     document["nedc_h"].update(declared_co2_g_km=None), "ta"),
    "ta_required (gears)": (lambda document: document.update(vehicle_family_id=FAMILY_ID) or
                            document["drivetrain"].update(gearbox_type="manual", has_torque_converter=None), "ta"),
    "ta_required (Ki)": (lambda document: document.update(vehicle_family_id=FAMILY_ID) or
                         document["technologies"].update(has_periodically_regenerating_systems=True), "ta"),
    "required": (_all(_set("wltp_h.series", velocity_kmh=None, obd_velocity_kmh=None),
                      _set("drivetrain", final_drive_ratio=None)), "declaration"),
    "same_length": (_series("engine_speed_rpm", lambda v: v[:-1]), "declaration"),
    "same_length (T1 map)": (_set("engine", full_load_speeds_rpm=[1000, 2000, 3000], full_load_powers_kw=[10, 20]),
                             "declaration"),
    "same_length (final drives)": (_set("drivetrain", final_drive_ratio=None, final_drive_ratios=[4.3, 4.3],
                                        gear_ratios=[3.5, 2.1, 1.4]), "declaration"),
    "non_negative": (_series("velocity_kmh", lambda v: v[:300] + [-3.0] + v[301:]), "declaration"),
    "finite": (_series("coolant_temperature_c", lambda v: v[:17] + [math.nan] + v[18:]), "declaration"),
    "finite (times)": (_series("times_s", lambda v: v[:17] + [math.inf] + v[18:]), "declaration"),
    "starts_at_zero": (_series("times_s", lambda v: [t + 1 for t in v]), "declaration"),
    "ascending": (_series("times_s", lambda v: v[:5] + [2.0] + v[6:]), "declaration"),
    "ascending (T1 map)": (_set("engine", full_load_speeds_rpm=[1000, 900, 3000], full_load_powers_kw=[10, 20, 30]),
                           "declaration"),
    "sampling_1hz": (_series("times_s", lambda v: v[:5] + [5.5] + v[6:]), "declaration"),
    "cycle_length": (lambda document: [document["wltp_h"]["series"].update({name: values[:900]})
                                       for name, values in list(document["wltp_h"]["series"].items())
                                       if values is not None], "declaration"),
    "integer": (lambda document: document["wltp_h"]["series"].update(
        gears=[1.5] * len(document["wltp_h"]["series"]["times_s"])), "declaration"),
    "bag_phases_contiguous": (lambda document: document["wltp_h"]["series"].update(
        bag_phases=[1] * 500 + [2] * 500 + [1] * 300 + [3] * 501), "declaration"),
    "phase_bounds": (_extra_cycle, "engineering"),
    "nedc_gears_manual_only": (lambda document: document["nedc_h"]["trace"].update(gears=[0.0] * 1181),
                               "declaration"),
    "ignition_matches_fuel": (_set("engine", ignition_type="positive"), "declaration"),
    "cylinder_deactivation_ratios": (_set("technologies", has_cylinder_deactivation=True,
                                          active_cylinder_ratios=[0.5]), "declaration"),
    "cylinder_deactivation_ratios (undeclared)": (_set("technologies", active_cylinder_ratios=[0.5, 1.0]),
                                                  "declaration"),
    "ki_needs_regeneration": (_set("technologies", ki_multiplicative=1.05, ki_additive_g_km=2.0), "declaration"),
    "ki_exclusive": (_set("technologies", has_periodically_regenerating_systems=True, ki_multiplicative=1.05,
                          ki_additive_g_km=2.0), "declaration"),
    "lean_burn_positive_only": (_set("technologies", has_lean_burn=True), "declaration"),
    "scr_not_positive": (_set("fuel", fuel_type="gasoline"), "declaration"),
    "no_torque_converter_manual": (_set("drivetrain", gearbox_type="manual", has_torque_converter=True),
                                   "declaration"),
    "full_load_points": (_set("engine", full_load_speeds_rpm=[1000, 2000], full_load_powers_kw=[10, 20]),
                         "declaration"),
    "full_load_covers_test": (_set("engine", **T1_FROM_1500_RPM), "ta"),
    "idle_below_rated_speed": (_set("engine", idle_speed_rpm=1600, speed_at_max_power_rpm=1500), "declaration"),
    "final_drive_exclusive": (_set("drivetrain", final_drive_ratios=[4.352]), "declaration"),
    "unsupported": (_set("drivetrain", final_drive_ratio=None, final_drive_ratios=[4.0, 4.5]), "declaration"),
    "cvt_no_gears": (_set("drivetrain", gearbox_type="cvt", gear_ratios=[3.5, 2.1]), "declaration"),
    "test_mass_at_least_running_order": (_set("wltp_h.road_load", mass_running_order_kg=1900), "declaration"),
    # impossible samples and data quality
    "engine_speed_limit": (_series("engine_speed_rpm", lambda v: v[:500] + [90_000.0] + v[501:]), "declaration"),
    "velocity_step": (_series("velocity_kmh", lambda v: v[:1000] + [120.0] + v[1001:]), "declaration"),
    "coolant_range": (_series("coolant_temperature_c", lambda v: v[:300] + [-273.0] + v[301:]), "declaration"),
    "alternator_current_limit": (_series("alternator_current_a", lambda v: v[:1200] + [-400.0] + v[1201:]),
                                 "declaration"),
    "battery_current_limit": (_series("battery_current_a", lambda v: v[:1500] + [1500.0] + v[1501:]),
                              "declaration"),
    "unit_kelvin": (_series("coolant_temperature_c", lambda v: [t + 273.15 for t in v]), "declaration"),
    "unit_mps": (_series("obd_velocity_kmh", lambda v: [x / 3.6 for x in v]), "declaration"),
    "unit_mph": (_series("obd_velocity_kmh", lambda v: [x / 1.609344 for x in v]), "declaration"),
    "unit_rpm": (_series("engine_speed_rpm", lambda v: [x / 100 for x in v]), "declaration"),
    "flat_signal": (_series("coolant_temperature_c", lambda v: [80.0] * len(v)), "declaration"),
    "current_sign": (_series("alternator_current_a", lambda v: [-x for x in v]), "declaration"),
    "current_sign (battery)": (_all(_series("battery_current_a", lambda v: [-x for x in v])), "declaration"),
    "time_shift": (_series("obd_velocity_kmh", _shifted), "declaration"),
    "bag_co2_fuel": (lambda document: document["wltp_h"]["targets"].update(
        fuel_consumption_l_100km=2 * document["wltp_h"]["targets"]["fuel_consumption_l_100km"]), "declaration"),
}


def _rule_of(name: str) -> str:
    return name.split(" (")[0]


def refusals(name: str, demo_case_json: dict) -> list:
    make, mode = RULES[name]
    made = make() if make.__code__.co_argcount == 0 else mutated_json(demo_case_json, make)
    if isinstance(made, dict):
        made = json.dumps(made).encode()
    with pytest.raises(InputErrors) as raised:
        if callable(made):
            made()
        else:
            load_input(made, mode=mode)
    return raised.value.errors


def _model_path(loc: str) -> str:
    """The model path a location names (a workbook's loc gives it in parentheses), without an index."""
    inside = re.search(r"\(([^()]*)\)$", loc)
    return re.sub(r"\[\d+\]$", "", inside.group(1) if inside else loc)


STRUCTURE = re.compile(r"(a list|an object) of \d+ (values?|fields?)")
CYCLE_NAMES = {"wltp_h": "WLTP-H", "wltp_l": "WLTP-L", "wltp_m": "WLTP-M", "nedc_h": "NEDC-H", "nedc_l": "NEDC-L"}


def assert_one_plain_sentence(error) -> None:
    """The message of ``error`` does not name its place again, shows the value found, and is one sentence."""
    message, loc, value = error.message, error.loc, error.value
    assert message.endswith(".") and "\n" not in message and "[rule" not in message, error
    assert not (isinstance(value, str) and re.match(r"<\w+ of \d+>", value)), f"a meaningless value: {error}"
    forms = () if value is None else (shown(value), str(value), repr(value))
    if value is not None and not STRUCTURE.fullmatch(str(value)):  # a structure's errors name its element
        assert any(form in message for form in forms), f"the message does not show the value found: {error}"
    for form in forms:  # the value may hold the place's name (a reference to a sheet), the message not
        message = message.replace(form, "")
    path = _model_path(loc)
    if "." in path or "[" in loc:
        assert path not in message, f"the message names its place again: {error}"
    cell = re.match(r"^([\w.\-]+![A-Z]+\d+)( [^(]+)?", loc)
    if cell:
        assert cell.group(1) not in message, f"the message names its cell again: {error}"
        template_id = (cell.group(2) or "").strip().split(" [")[0]
        assert not template_id or template_id not in message, f"the message names its template id again: {error}"
    cycle = CYCLE_NAMES.get(path.split(".")[0])
    assert cycle is None or cycle not in message, f"the message names its cycle again: {error}"


@pytest.mark.parametrize("name", sorted(RULES))
def test_every_rule_refuses_in_one_plain_sentence(name, demo_case_json):
    errors = refusals(name, demo_case_json)
    assert _rule_of(name) in {error.rule for error in errors}, [(e.loc, e.rule) for e in errors]
    for error in errors:
        assert_one_plain_sentence(error)


RULE_ARGUMENT = {"error": 2, "InputError": 2, "_report": 4, "above": 4, "outside": 5}
"""Where the rule id is among the arguments of the functions that make an error."""


def _rules_in_the_source() -> set[str]:
    """Every rule id the input layer's source passes as a literal to a function that makes an error
    (``InputError(loc, value, rule, …)``, ``findings.error(path, value, rule, …)``, the bounds of
    ``plausibility``), or lists in the hard rules' table."""
    rules = set()
    for path in INPUTS_DIR.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call):
                position = RULE_ARGUMENT.get(getattr(node.func, "attr", getattr(node.func, "id", None)))
                if position is not None and len(node.args) > position and isinstance(node.args[position], ast.Constant):
                    rules.add(node.args[position].value)
            if isinstance(node, ast.Tuple) and len(node.elts) == 4 and all(
                isinstance(elt, ast.Constant) and isinstance(elt.value, str) for elt in node.elts[1:3]
            ) and node.elts[1].value.startswith(("technologies.", "drivetrain.")):
                rules.add(node.elts[2].value)  # the hard rules' table: (broken, path, rule, message)
    return rules


def test_the_walk_covers_every_rule_of_the_source():
    walked = {_rule_of(name) for name in RULES}
    assert _rules_in_the_source() - walked == set()


def test_the_three_refusals_of_issue_39_on_the_command_line(tmp_path, demo_case_json):
    """A PNG, ``{"fuel": {}}`` and a T1 map from 1500 rpm (idle 800 rpm) through ``co2ta check``."""
    image, fuel_only, late_map = tmp_path / "photo.png", tmp_path / "fuel.json", tmp_path / "t1.json"
    image.write_bytes(PNG)
    fuel_only.write_text('{"fuel": {}}')
    late_map.write_bytes(mutated_json(demo_case_json, _all(_set("engine", **T1_FROM_1500_RPM),
                                                           lambda d: d.update(vehicle_family_id=FAMILY_ID))))
    runner = CliRunner()
    lines = {}
    for path in (image, fuel_only, late_map):
        outcome = runner.invoke(main, ["check", str(path), "--mode", "ta"])
        assert outcome.exit_code == 2
        lines[path.name] = outcome.output.splitlines()[1:]
    assert lines["photo.png"] == [
        "  - file: This is a PNG image (it begins with the bytes 89 50 4e 47), neither an xlsx workbook nor JSON: "
        "co2ta reads the CO2MPAS input template as an .xlsx workbook (input versions 2.x to 4.x) or the JSON form of "
        "the case (see the OpenAPI schema). [rule format]"]
    assert lines["fuel.json"][:2] == ["  - fuel.fuel_type: a value is required. [rule missing]",
                                      "  - engine: a value is required. [rule missing]"]
    assert lines["t1.json"] == [
        f"  - engine.full_load_speeds_rpm: 1500 rpm, the T1 map's first speed, leaves {share} of the {cycle} test's "
        f"running seconds ({seconds} of 1801 s, at 800 to 1500 rpm) below the curve, more than the 25% that idling "
        "explains; give the full-load curve down to the idle speed. [rule full_load_covers_test]"
        for cycle, share, seconds in (("WLTP-H", "66%", 1188), ("WLTP-L", "66%", 1186))]


@pytest.fixture
def client(database_url, session_factory, tmp_path):
    key = organisation_key(session_factory, "Demo Motors", "manufacturer", "manufacturer", wmis=["AAA"])
    app = create_app(Settings(data_dir=tmp_path / "data", database_url=database_url))
    with TestClient(app, headers=bearer(key)) as client:
        yield client


def test_the_api_refuses_with_the_same_sentences(client, demo_case_json):
    """The three inputs of issue #39 and a mode no service knows, over HTTP: 422, each error as
    ``load_input`` words it, nothing queued."""
    late_map = mutated_json(demo_case_json, _all(_set("engine", **T1_FROM_1500_RPM),
                                                 lambda d: d.update(vehicle_family_id=FAMILY_ID)))
    jobs_before = client.get("/readyz").json()["jobs"]
    for data, name, media_type in ((PNG, "photo.png", "image/png"), (b'{"fuel": {}}', "fuel.json", "application/json"),
                                   (late_map, "t1.json", "application/json")):
        refused = client.post("/api/v1/submissions", params={"mode": "ta"}, files={"file": (name, data, media_type)})
        assert refused.status_code == 422, refused.text
        with pytest.raises(InputErrors) as raised:
            load_input(data, filename=name, content_type=media_type, mode="ta")
        assert refused.json()["errors"] == raised.value.as_list()
        refused = client.post("/api/v1/submissions", params={"mode": "ta"}, content=data,
                              headers={"Content-Type": media_type})
        assert refused.json()["errors"] == raised.value.as_list()
    unknown_mode = client.post("/api/v1/submissions", params={"mode": "certification"}, content=b"{}")
    assert unknown_mode.status_code == 422
    assert unknown_mode.json()["errors"] == [{
        "loc": "query.mode", "value": "certification", "rule": "literal_error",
        "message": "'certification' is not one of 'ta', 'declaration' or 'engineering'."}]
    assert client.get("/readyz").json()["jobs"] == jobs_before


def test_a_small_gap_below_the_t1_map_stays_a_warning():
    """demo-5: an 800 rpm idle, a map from 900 rpm, 20 % of the test below it (as the official tool reads it)."""
    from tests.app.inputs.conftest import SHARED_DIR

    validated = load_input_path(SHARED_DIR / "data/co2mpas-physics-cases/jrc-demo-5/case.xlsx")
    assert [w.code for w in validated.warnings].count("extrapolated") == 1
