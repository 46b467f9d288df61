"""The dev-generator vehicles with an engine-load column in each fuel form, the column built from textbook physics.

    python -m app.benchmarks.dev_load_columns DEST [--source ../shared/data/dev-cases]
    co2ta validate DEST

The shared dev cases carry no engine-load column, and their generator's second-by-second fuel is not given. This
module writes, per dev case, one case folder for each form a column may take, the column standing for a fuel flow
that textbook physics gives from the case's own series, not the generator's fuel nor simcore's map:

* the engine power from the road-load equation (the test's f0, f1, f2 and test mass, 3 % rotating inertia), over a
  92 % driveline efficiency, plus 0.4 kW of auxiliaries;
* the friction mep of the classic correlation 0.97 + 0.15·N + 0.05·N² bar (N in 1000 rpm; Heywood 1988, §13.6),
  raised by up to 80 % while the coolant is cold (linearly from 90 °C down to 20 °C);
* the fuel power the brake and friction power over an indicated efficiency of 0.40 (gasoline) or 0.43 (diesel),
  cut where the engine is dragged beyond 30 % of its friction above idle speed.

The forms are those of ``app.benchmarks.jrc_demos`` (``fuel-rate``, ``per-revolution``, ``full-load-share``,
``torque``): a column that is a plausible engine's, not this engine's. A calibration may read it in the wrong form
or take the map's shape from physics that are not the vehicle's; the NEDC with it is judged against the NEDC
without it (``co2ta validate`` on ``DEST`` beside the source set).
"""

from __future__ import annotations

import argparse
import json
import shutil
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import openpyxl

from app.benchmarks.jrc_demos import ENGINE_OFF_BELOW_RPM, FIRST_DATA_ROW, LOAD_COLUMN, full_load_charge_bar
from simcore.engine import full_load_power_kw

FORMS = ("fuel-rate", "per-revolution", "full-load-share", "torque")
SOURCE = Path(__file__).resolve().parents[3] / "shared" / "data" / "dev-cases"
TESTS = (("WLTP-H", "wltp_h.csv"), ("WLTP-L", "wltp_l.csv"))
DRIVELINE_EFFICIENCY = 0.92
AUXILIARY_POWER_KW = 0.4
ROTATING_INERTIA_FACTOR = 1.03
INDICATED_EFFICIENCY = {"gasoline": 0.40, "diesel": 0.43}
COLD_FRICTION_RISE = 0.8  # the friction mep's rise at 20 °C over a hot engine's
HOT_COOLANT_C, COLD_COOLANT_C = 90.0, 20.0
DRAGGED_SHARE_OF_FRICTION = 0.3  # the engine cuts its fuel when dragged beyond this share of its friction power
CUT_ABOVE_IDLE_RPM = 150.0


def textbook_fuel_and_power(velocity_kmh: np.ndarray, engine_speed_rpm: np.ndarray, coolant_c: np.ndarray,
                            road_load: dict, vehicle: dict) -> tuple[np.ndarray, np.ndarray]:
    """(fuel rate [g/s], engine power [kW]) of the module docstring's textbook engine, 1 Hz."""
    velocity_ms = velocity_kmh / 3.6
    wheel_kw = (road_load["f0"] + road_load["f1"] * velocity_kmh + road_load["f2"] * velocity_kmh**2
                + ROTATING_INERTIA_FACTOR * road_load["test_mass"] * np.gradient(velocity_ms)) * velocity_ms / 1000.0
    engine_kw = np.where(wheel_kw > 0.0, wheel_kw / DRIVELINE_EFFICIENCY, wheel_kw * DRIVELINE_EFFICIENCY)
    engine_kw = engine_kw + AUXILIARY_POWER_KW
    thousands = engine_speed_rpm / 1000.0
    cold = np.clip((HOT_COOLANT_C - coolant_c) / (HOT_COOLANT_C - COLD_COOLANT_C), 0.0, 1.0)
    friction_bar = (0.97 + 0.15 * thousands + 0.05 * thousands**2) * (1.0 + COLD_FRICTION_RISE * cold)
    friction_kw = friction_bar * 1e5 * vehicle["engine_capacity"] * 1e-6 * engine_speed_rpm / 120.0 / 1000.0
    running = engine_speed_rpm > ENGINE_OFF_BELOW_RPM
    cut = (engine_kw < -DRAGGED_SHARE_OF_FRICTION * friction_kw) & (
        engine_speed_rpm > vehicle["idle_engine_speed_median"] + CUT_ABOVE_IDLE_RPM)
    fuel_kw = np.maximum(engine_kw + friction_kw, 0.2 * friction_kw) / INDICATED_EFFICIENCY[vehicle["fuel_type"]]
    fuel_g_s = np.where(running & ~cut, fuel_kw / (vehicle["engine_fuel_lower_heating_value"] / 1000.0), 0.0)
    return fuel_g_s, np.where(running, engine_kw, 0.0)


def load_column(form: str, fuel_g_s: np.ndarray, engine_kw: np.ndarray, engine_speed_rpm: np.ndarray,
                vehicle: dict) -> np.ndarray:
    """The engine-load column [%] in ``form`` (``app.benchmarks.jrc_demos``) of the textbook fuel and power."""
    full_load = (np.asarray(vehicle["full_load_speeds"], dtype=float), np.asarray(vehicle["full_load_powers"], dtype=float))
    running = engine_speed_rpm > ENGINE_OFF_BELOW_RPM
    if form == "fuel-rate":
        return 100.0 * fuel_g_s / fuel_g_s.max()
    if form in ("per-revolution", "full-load-share"):
        load = np.divide(fuel_g_s, engine_speed_rpm, out=np.zeros_like(fuel_g_s), where=running)
        if form == "full-load-share":
            load = np.divide(load, full_load_charge_bar(engine_speed_rpm, full_load, vehicle["engine_capacity"]),
                             out=np.zeros_like(load), where=running)
        return 100.0 * load / load.max()
    if form == "torque":
        return np.where(running, np.clip(100.0 * engine_kw / full_load_power_kw(engine_speed_rpm, full_load), 0.0, 100.0), 0.0)
    raise ValueError(f"form {form!r}: one of {', '.join(FORMS)}")


def write_case(folder: Path, dest: Path, forms: tuple[str, ...] = FORMS) -> str:
    """``dest/FORM/CASE/{case.xlsx,truth.json}`` for each of ``forms``."""
    case = json.loads((folder / "case.json").read_text())
    vehicle = case["all_cycles"]
    columns = {}
    for sheet, csv in TESTS:
        series = np.genfromtxt(folder / csv, delimiter=",", names=True)
        speed = series["engine_speeds_out"]
        fuel, power = textbook_fuel_and_power(series["velocities"], speed, series["engine_coolant_temperatures"],
                                              case["cycles"][sheet], vehicle)
        columns[sheet] = {form: load_column(form, fuel, power, speed, vehicle) for form in forms}
    for form in forms:
        workbook = openpyxl.load_workbook(folder / "case.xlsx")
        for sheet, _ in TESTS:
            ids = next(workbook[sheet].iter_rows(min_row=2, max_row=2, values_only=True))
            index = ids.index(LOAD_COLUMN) + 1
            for offset, value in enumerate(columns[sheet][form]):
                workbook[sheet].cell(row=FIRST_DATA_ROW + offset, column=index).value = float(value)
        out = dest / form / folder.name
        out.mkdir(parents=True, exist_ok=True)
        workbook.save(out / "case.xlsx")
        shutil.copy(folder / "truth.json", out / "truth.json")
    return folder.name


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dest", type=Path, help="where the case folders go (DEST/FORM/case-NNN)")
    parser.add_argument("--source", type=Path, default=SOURCE, help="the dev cases [../shared/data/dev-cases]")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    folders = sorted(path for path in args.source.glob("case-*") if (path / "case.json").is_file())
    with ProcessPoolExecutor(args.workers) as pool:
        for name in pool.map(write_case, folders, [args.dest] * len(folders)):
            print(name, flush=True)
    print(f"cases for {', '.join(FORMS)} under {args.dest}: co2ta validate {args.dest}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
