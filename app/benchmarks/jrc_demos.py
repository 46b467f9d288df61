"""The official tool's ten JRC demo vehicles as validation cases, in every form of engine-load column.

    python -m app.benchmarks.jrc_demos DEST [--wheel co2mpas-1.5.5.post0-py2.py3-none-any.whl] [--workers 2]
    co2ta validate DEST

The official tool's public release 1.5.5.post0 (PyPI, 2017) ships ten demo input files (input version 2.2.6,
``co2mpas/demos/co2mpas_demo-0.xlsx`` … ``-9.xlsx``), four of which are the shared ``co2mpas-physics-cases``
byte for byte. Each describes a vehicle the official tool's own forward model simulated, NEDC included, so
the other six are vehicles of that physics the shared sets do not hold. This module fetches the release's
wheel with pip (or takes a local copy: ``--wheel``) and writes, per demo, one case folder for each form its
engine-load column may take, as the shared ``load-signal-cases`` README derives them from the file's own series:

* ``fuel-rate/``: the file as published (its column is exactly proportional to the fuel rate);
* ``per-revolution/``: 100 · (fc / n) / max(fc / n), fc the fuel rate, n the engine speed (0 at n ≤ 300 rpm):
  an OBD calculated load;
* ``full-load-share/``: 100 · (fc / n) / w(n), scaled to a maximum of 100, w(n) the full-load charge per stroke
  at that speed: the full-load bmep of the ``T1_map`` curve over the engine capacity plus the friction mep of the
  classic correlation 0.97 + 0.15·N + 0.05·N² bar (N in 1000 rpm; Heywood 1988, §13.6): an OBD calculated load
  as SAE J1979 defines it (the charge over the full-load charge at the current speed), normalised on a map
  that is neither the file's nor simcore's;
* ``torque/``: 100 · P / P_fl(n), clipped to 0…100, P the engine power, P_fl the ``T1_map`` full-load curve:
  a percent-torque signal;
* ``none/``: no column.

``truth.json`` is each NEDC sheet's ``target co2_emissions`` integrated over the file's NEDC distance (UDC the
first 780 s), given only where the file's declared value agrees with it within 1 % (as in the shared sets:
where they disagree, one of the two was edited after the simulation).
"""

from __future__ import annotations

import argparse
import io
import json
import subprocess
import sys
import zipfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import openpyxl

from simcore.cycles import phase_distances_km, phase_integrals
from simcore.engine import brake_mean_effective_pressure_bar, full_load_power_kw

RELEASE = "1.5.5.post0"
DEMO_PREFIX = "co2mpas/demos/co2mpas_demo-"
LOAD_COLUMN = "co2_normalization_references"
FORMS = ("fuel-rate", "per-revolution", "full-load-share", "torque", "none")
NEDC_SHEETS = ("NEDC-H", "NEDC-L")
WLTP_SHEETS = ("WLTP-H", "WLTP-L")
NEDC_PHASE_BOUNDS_S = (0.0, 780.0, 1180.0)
# Where the declared value and the simulated series disagree by more than this, the file has no truth.
TRUTH_AGREEMENT = 0.01
# Below this engine speed [rpm] the engine is off: a calculated load reads 0.
ENGINE_OFF_BELOW_RPM = 300.0
FIRST_DATA_ROW = 3  # row 1 holds the descriptions, row 2 the ids


def fetch_wheel(cache: Path) -> Path:
    """The release's wheel, downloaded into ``cache`` by pip from the package index it is configured with."""
    cache.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "--only-binary", ":all:", "--dest",
                    str(cache), f"co2mpas=={RELEASE}"], check=True, stdout=subprocess.DEVNULL)
    return next(cache.glob(f"co2mpas-{RELEASE}-*.whl"))


def extract_demos(wheel: Path, dest: Path) -> list[Path]:
    """The demo workbooks of ``wheel``, written under ``dest`` (``co2mpas_demo-N.xlsx``), in their order."""
    dest.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(wheel) as archive:
        names = sorted((n for n in archive.namelist() if n.startswith(DEMO_PREFIX) and n.endswith(".xlsx")),
                       key=lambda n: int(n[len(DEMO_PREFIX):-len(".xlsx")]))
        if not names:
            raise ValueError(f"{wheel}: no {DEMO_PREFIX}*.xlsx in it")
        paths = []
        for name in names:
            path = dest / Path(name).name
            path.write_bytes(archive.read(name))
            paths.append(path)
    return paths


def sheet_columns(sheet) -> dict[str, np.ndarray]:
    """A series sheet's columns by id (row 2), NaN where a cell holds no number."""
    rows = list(sheet.iter_rows(min_row=2, values_only=True))
    if not rows:
        return {}
    ids, data = rows[0], rows[1:]
    return {name: np.array([row[i] if isinstance(row[i], (int, float)) else np.nan for row in data], dtype=float)
            for i, name in enumerate(ids) if isinstance(name, str)}


def _input_value(workbook, label: str) -> float | None:
    """The number beside ``label`` on the ``Inputs`` sheet, or None."""
    for row in workbook["Inputs"].iter_rows(values_only=True):
        cells = [cell for cell in row if cell is not None]
        for i, cell in enumerate(cells[:-1]):
            if isinstance(cell, str) and cell.strip() == label and isinstance(cells[i + 1], (int, float)):
                return float(cells[i + 1])
    return None


def nedc_truth(workbook) -> dict:
    """``truth.json`` of a demo workbook (module docstring): per NEDC sheet its simulated and declared values
    under ``targets_in_file``, and ``nedc_h`` / ``nedc_l`` (combined, udc, eudc [g/km]) where they agree."""
    truth: dict = {"source": f"integral of the file's NEDC 'target co2_emissions' over its NEDC distance; given only "
                             f"where the declared value agrees within {100 * TRUTH_AGREEMENT:g} % (CO2MPAS {RELEASE} demo)",
                   "targets_in_file": {}}
    for sheet in NEDC_SHEETS:
        series = sheet_columns(workbook[sheet]) if sheet in workbook.sheetnames else {}
        co2 = series.get("target co2_emissions")
        if co2 is None or np.isnan(co2).all():
            continue
        valid = ~np.isnan(co2) & ~np.isnan(series["times"])
        times, velocity = series["times"][valid], np.nan_to_num(series["velocities"][valid])
        grams = phase_integrals(times, co2[valid], NEDC_PHASE_BOUNDS_S)
        km = phase_distances_km(times, velocity, NEDC_PHASE_BOUNDS_S)
        simulated = {"combined": float(grams.sum() / km.sum()), "udc": float(grams[0] / km[0]),
                     "eudc": float(grams[1] / km[1])}
        declared = _input_value(workbook, f"target declared_co2_emission_value {sheet}")
        key = sheet.lower().replace("-", "_")
        truth["targets_in_file"][key] = {**simulated, "declared_g_km": declared}
        if declared and abs(simulated["combined"] / declared - 1.0) <= TRUTH_AGREEMENT:
            truth[key] = simulated
    return truth


def load_column(form: str, series: dict[str, np.ndarray], full_load: tuple[np.ndarray, np.ndarray],
                capacity_cc: float) -> np.ndarray | None:
    """The engine-load column [%] in ``form`` (module docstring) from a WLTP sheet's own series; None: no column."""
    speed = series["engine_speeds_out"]
    if form == "fuel-rate":
        return series[LOAD_COLUMN]
    if form in ("per-revolution", "full-load-share"):
        running = speed > ENGINE_OFF_BELOW_RPM
        load = np.divide(series["target fuel_consumptions"], speed, out=np.zeros_like(speed), where=running)
        if form == "full-load-share":
            load = np.divide(load, full_load_charge_bar(speed, full_load, capacity_cc), out=np.zeros_like(speed),
                             where=running)
        return 100.0 * load / np.nanmax(load)
    if form == "torque":
        return np.clip(100.0 * series["target engine_powers_out"] / full_load_power_kw(speed, full_load), 0.0, 100.0)
    if form == "none":
        return None
    raise ValueError(f"form {form!r}: one of {', '.join(FORMS)}")


def full_load_charge_bar(speed_rpm: np.ndarray, full_load: tuple[np.ndarray, np.ndarray], capacity_cc: float) -> np.ndarray:
    """The full-load charge per stroke at each speed, as the indicated mep [bar] it burns: the full-load bmep plus
    the friction mep of the classic correlation (module docstring)."""
    speed = np.maximum(np.asarray(speed_rpm, dtype=float), ENGINE_OFF_BELOW_RPM)
    full_load_bmep = brake_mean_effective_pressure_bar(full_load_power_kw(speed, full_load), speed, capacity_cc)
    thousands = speed / 1000.0
    return full_load_bmep + 0.97 + 0.15 * thousands + 0.05 * thousands**2


def _full_load(workbook) -> tuple[np.ndarray, np.ndarray]:
    rows = [row for row in workbook["T1_map"].iter_rows(min_row=FIRST_DATA_ROW, values_only=True)
            if isinstance(row[0], (int, float)) and isinstance(row[1], (int, float))]
    return np.array([row[0] for row in rows], dtype=float), np.array([row[1] for row in rows], dtype=float)


def write_cases(demo: Path, dest: Path, forms: tuple[str, ...] = FORMS) -> dict:
    """``dest/FORM/jrc-demo-N/{case.xlsx,truth.json}`` for each of ``forms``; returns the truth."""
    workbook = openpyxl.load_workbook(demo)
    truth = nedc_truth(workbook)
    full_load = _full_load(workbook)
    capacity_cc = _input_value(workbook, "engine_capacity")
    name = "jrc-demo-" + demo.stem.rsplit("-", 1)[-1]
    as_published = {sheet: series for sheet in WLTP_SHEETS
                    if LOAD_COLUMN in (series := sheet_columns(workbook[sheet])) and not np.isnan(series[LOAD_COLUMN]).all()}
    for form in forms:
        for sheet_name, series in as_published.items():
            column = load_column(form, series, full_load, capacity_cc)
            ids = next(workbook[sheet_name].iter_rows(min_row=2, max_row=2, values_only=True))
            index = ids.index(LOAD_COLUMN) + 1  # the sheet's own column: ids without a name are not in ``series``
            for offset, value in enumerate(series[LOAD_COLUMN]):
                if column is None or not np.isnan(value):
                    workbook[sheet_name].cell(row=FIRST_DATA_ROW + offset, column=index).value = (
                        None if column is None else float(column[offset]))
        folder = dest / form / name
        folder.mkdir(parents=True, exist_ok=True)
        buffer = io.BytesIO()
        workbook.save(buffer)
        (folder / "case.xlsx").write_bytes(buffer.getvalue())
        (folder / "truth.json").write_text(json.dumps(truth, indent=1) + "\n")
    return truth


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dest", type=Path, help="where the case folders go (DEST/FORM/jrc-demo-N)")
    parser.add_argument("--wheel", type=Path, help=f"a local CO2MPAS {RELEASE} wheel instead of the index's")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    wheel = args.wheel or fetch_wheel(args.dest / "download")
    demos = extract_demos(wheel, args.dest / "download" / "demos")
    with ProcessPoolExecutor(args.workers) as pool:
        truths = list(pool.map(write_cases, demos, [args.dest] * len(demos)))
    for demo, truth in zip(demos, truths, strict=True):
        given = [key for key in ("nedc_h", "nedc_l") if key in truth]
        print(f"{demo.stem}: truth for {', '.join(given) or 'no NEDC (declared and simulated disagree)'}")
    print(f"cases for {', '.join(FORMS)} under {args.dest}: co2ta validate {args.dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
