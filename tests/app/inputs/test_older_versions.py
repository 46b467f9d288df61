"""Every official input file reads as given: the JRC demos of input version 2.2.6 (rated power only in the
T1 map, a family of vehicle L alone, per-test wheel drive, idle below the T1 map) and the 4.x demos, each
derivation announced; the blank template still lists what is missing."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from app.cli import main
from app.inputs import InputErrors, load_input, load_input_path
from tests.app.inputs.conftest import SHARED_DIR, inputs_mt_row, mutated_xlsx

PHYSICS_CASES = sorted((SHARED_DIR / "data" / "co2mpas-physics-cases").glob("*/case.xlsx"))
DEMO_DIR = SHARED_DIR / "data" / "co2mpas-demo"
OFFICIAL_FILES = PHYSICS_CASES + sorted(DEMO_DIR.glob("co2mpas_conventional*.xlsx"))


def _codes(validated) -> dict[str, list]:
    found: dict[str, list] = {}
    for warning in validated.warnings:
        found.setdefault(warning.code, []).append(warning)
    return found


@pytest.mark.parametrize("path", OFFICIAL_FILES, ids=lambda path: f"{path.parent.name}/{path.name}")
def test_every_official_file_checks_in_declaration_mode_as_given(path):
    outcome = CliRunner().invoke(main, ["check", str(path), "--mode", "declaration", "--json"])
    assert outcome.exit_code == 0, outcome.output
    body = json.loads(outcome.output)
    assert body["valid"] is True


@pytest.mark.parametrize("path", PHYSICS_CASES, ids=lambda path: path.parent.name)
def test_the_rated_power_of_a_version_2_file_is_the_peak_of_its_t1_map(path):
    validated = load_input_path(path, mode="declaration")
    engine = validated.case.engine
    peak = max(range(len(engine.full_load_powers_kw)), key=engine.full_load_powers_kw.__getitem__)
    assert engine.max_power_kw == engine.full_load_powers_kw[peak]
    assert engine.speed_at_max_power_rpm == engine.full_load_speeds_rpm[peak]
    [derived] = _codes(validated)["derived"]
    assert derived.loc.startswith("Inputs!C31 full_load_powers") and "input version 2.2.6" in derived.message
    assert f"{engine.max_power_kw:g} kW at {engine.speed_at_max_power_rpm:g} rpm" in derived.message
    assert "dropped_input" not in _codes(validated), "the header row of the older Inputs sheet is no input"


def test_a_json_input_without_rated_power_takes_it_from_its_t1_map(demo_case_json):
    document = json.loads(json.dumps(demo_case_json))
    for name in ("max_power_kw", "speed_at_max_power_rpm"):
        del document["engine"][name]
    document["engine"].update(full_load_speeds_rpm=[800, 2000, 3600, 4200], full_load_powers_kw=[12, 50, 90, 84])
    document["vehicle_family_id"] = "IP-10-AAA-2017-0000"
    validated = load_input(json.dumps(document).encode(), mode="ta")
    assert (validated.case.engine.max_power_kw, validated.case.engine.speed_at_max_power_rpm) == (90, 3600)
    [derived] = _codes(validated)["derived"]
    assert derived.loc == "engine.full_load_powers_kw" and derived.value == 90
    document["engine"].update(full_load_speeds_rpm=[], full_load_powers_kw=[])
    with pytest.raises(InputErrors) as raised:
        load_input(json.dumps(document).encode())
    assert {error.loc for error in raised.value.errors} == {"engine.max_power_kw", "engine.speed_at_max_power_rpm"}
    assert all("T1 map" in error.message for error in raised.value.errors)


def test_a_family_of_vehicle_l_alone_with_its_own_drive_settings_per_test():
    """demo-2: a 4WD car on a two-axis dyno in its WLTP-L, driven 2WD in its NEDC-L, no vehicle H."""
    validated = load_input_path(SHARED_DIR / "data/co2mpas-physics-cases/jrc-demo-2/case.xlsx", mode="ta")
    case = validated.case
    assert case.wltp_h is None and case.nedc_h is None
    assert case.wltp_l.n_wheel_drive == 4 and case.wltp_l.n_dyno_axes == 2 and case.nedc_l.n_wheel_drive == 2
    simcore_case = validated.to_simcore()
    assert simcore_case.wltp_h is None and simcore_case.nedc_h is None
    assert (simcore_case.wltp_l.road_load.n_wheel_drive, simcore_case.wltp_l.road_load.n_dyno_axes) == (4, 2)
    assert (simcore_case.nedc_l.n_wheel_drive, simcore_case.nedc_l.n_dyno_axes) == (2, 1)
    assert simcore_case.nedc_l_declared_g_km == 144.1


def test_the_wltp_dyno_axes_default_from_that_tests_own_wheel_drive(demo_case_json):
    document = json.loads(json.dumps(demo_case_json))
    document["wltp_h"].update(n_wheel_drive=4, n_dyno_axes=None)
    document["wltp_l"].update(n_wheel_drive=2, n_dyno_axes=None)
    document["nedc_h"].update(n_wheel_drive=4)
    case = load_input(json.dumps(document).encode()).to_simcore()
    assert (case.wltp_h.road_load.n_wheel_drive, case.wltp_h.road_load.n_dyno_axes) == (4, 2)
    assert (case.wltp_l.road_load.n_wheel_drive, case.wltp_l.road_load.n_dyno_axes) == (2, 1)
    assert (case.nedc_h.n_wheel_drive, case.nedc_h.n_dyno_axes) == (4, 1)  # the NEDC's dyno: one axis (TA)
    assert case.nedc_l.n_wheel_drive == document["drivetrain"]["n_wheel_drive"]


def test_an_idle_below_the_t1_map_extends_the_curve_down_to_idle_at_constant_torque():
    """demo-5: idle 800 rpm, T1 map from 900 rpm."""
    validated = load_input_path(SHARED_DIR / "data/co2mpas-physics-cases/jrc-demo-5/case.xlsx")
    engine = validated.case.engine
    assert engine.idle_speed_rpm == 800 and engine.full_load_speeds_rpm[0] == 900  # the input as given
    [extrapolated] = _codes(validated)["extrapolated"]
    idle_power_kw = engine.full_load_powers_kw[0] * 800 / 900
    assert extrapolated.loc.startswith("Inputs!C30 full_load_speeds") and extrapolated.value == round(idle_power_kw, 3)
    model_engine = validated.to_simcore().vehicle.engine
    assert model_engine.full_load_speeds_rpm[:2] == (800, 900)
    assert model_engine.full_load_powers_kw[0] == pytest.approx(idle_power_kw)
    assert model_engine.full_load_powers_kw[1:] == tuple(engine.full_load_powers_kw)


def test_the_blank_template_lists_every_missing_value():
    with pytest.raises(InputErrors) as raised:
        load_input_path(DEMO_DIR / "input_template.xlsx")
    rules = {error.loc.split(" (")[-1].rstrip(")"): error.rule for error in raised.value.errors}
    assert rules == {
        "fuel": "missing", "engine.capacity_cc": "missing", "engine.stroke_mm": "missing",
        "engine.max_power_kw": "missing", "engine.speed_at_max_power_rpm": "missing",
        "drivetrain.gearbox_type": "missing", "drivetrain.tyre_code": "missing", "electrics": "missing",
        "wltp_h": "vehicle_required",
    }


def test_wheel_drive_differing_between_the_tests_of_a_4x_workbook_is_kept_per_test(slim_demo_xlsx):
    def four_wheel_wltp(workbook):
        row = inputs_mt_row(workbook, "n_wheel_drive")
        sheet = workbook["Inputs.mt"]
        sheet[f"D{row}"], sheet[f"F{row}"] = 4, 4  # WLTP-H, and WLTP-M, which the workbook does not test
        workbook["Inputs.mt"][f"C{inputs_mt_row(workbook, 'n_dyno_axes')}"] = None

    validated = load_input(mutated_xlsx(slim_demo_xlsx, four_wheel_wltp))
    case = validated.case
    assert (case.wltp_h.n_wheel_drive, case.wltp_l.n_wheel_drive, case.nedc_h.n_wheel_drive) == (4, 2, 2)
    assert case.wltp_m is None
    [unused] = [w for w in validated.warnings if w.code == "unused_input" and "n_wheel_drive" in w.message]
    assert unused.loc.startswith("Inputs.mt!F") and "WLTP-M, which the workbook does not test" in unused.message
    model = validated.to_simcore()
    assert (model.wltp_h.road_load.n_dyno_axes, model.wltp_l.road_load.n_dyno_axes, model.nedc_h.n_dyno_axes) == (2, 1, 1)


def test_the_ta_rules_judge_a_version_2_file_as_they_judge_a_4x_one():
    """The whitelist and the TA requirements: the manual WLTP gears of demo-0, an NEDC initial
    temperature and a non-regulatory input added to demo-2 are refused by name, as in a 4.x file."""
    with pytest.raises(InputErrors) as raised:
        load_input_path(SHARED_DIR / "data/co2mpas-physics-cases/jrc-demo-0/case.xlsx", mode="ta")
    assert [(error.rule, error.loc.split(" (")[-1]) for error in raised.value.errors] == [
        ("ta_required", "wltp_h.series.gears)")
    ]

    def with_inputs_outside_the_whitelist(workbook):
        sheet = workbook["Inputs"]
        # the family id is a formula, whose cached value openpyxl does not save
        [family_id_row] = [row for row in range(1, 10) if sheet[f"B{row}"].value == "flag.vehicle_family_id"]
        sheet[f"C{family_id_row}"] = "IP-10-AAA-2017-1003"
        workbook["Inputs"].append([None, "calibration.initial_temperature NEDC-L", 25])
        workbook["Inputs"].append([None, "initial_state_of_charge WLTP-L", 80])

    demo_2 = (SHARED_DIR / "data/co2mpas-physics-cases/jrc-demo-2/case.xlsx").read_bytes()
    changed = mutated_xlsx(demo_2, with_inputs_outside_the_whitelist)
    with pytest.raises(InputErrors) as raised:
        load_input(changed, mode="ta")
    assert {(error.rule, error.loc.split(" (")[-1], error.value) for error in raised.value.errors} == {
        ("ta_whitelist", "engineering.other_inputs.initial_temperature NEDC-L)", 25),
        ("ta_whitelist", "engineering.other_inputs.initial_state_of_charge WLTP-L)", 80),
    }
    dropped = [w for w in load_input(changed, mode="declaration").warnings if w.code == "dropped_input"]
    assert len(dropped) == 1 and "initial_state_of_charge WLTP-L" in dropped[0].message
