"""The Excel output report of one result document (openpyxl, native Excel charts).

Sheets: ``Summary`` (declared, predicted and deviation per cycle, the verdict and sampling when the
document carries them, failures and warnings), ``Calibration`` (identified parameters and fit
quality per WLTP test), one sheet of 1 Hz series per cycle, and charts: engine speed and coolant
temperature measured vs simulated on each WLTP test, cumulative CO2 (identified vs simulated on
WLTP, predicted on NEDC).
"""

from __future__ import annotations

import io

from openpyxl import Workbook
from openpyxl.chart import Reference, ScatterChart, Series
from openpyxl.styles import Font
from openpyxl.utils import get_column_letter

BOLD = Font(bold=True)
CYCLE_LABELS = {"nedc_h": "NEDC-H", "nedc_l": "NEDC-L", "wltp_h": "WLTP-H", "wltp_l": "WLTP-L", "wltp_m": "WLTP-M"}
WLTP_CHARTS = (
    ("Engine speed [rpm]", ("engine_speed_measured_rpm", "engine_speed_simulated_rpm")),
    ("Coolant temperature [°C]", ("coolant_measured_c", "coolant_simulated_c")),
    ("Cumulative CO2 [g]", ("co2_cumulative_identified_g", "co2_cumulative_simulated_g")),
)
CYCLE_CHARTS = (("Cumulative CO2 [g]", ("co2_cumulative_g",)), ("Engine speed [rpm]", ("engine_speed_rpm",)))


def _text(value) -> object:
    if isinstance(value, dict | list):
        return str(value)
    return value


def _summary(workbook: Workbook, document: dict) -> None:
    sheet = workbook.active
    sheet.title = "Summary"
    verdict = document.get("verdict")
    sampling = document.get("sampling")
    header = [
        ("Family id", document.get("family_id")),
        ("Mode", document.get("mode")),
        ("Engineering result", "yes — not a type-approval result" if document.get("engineering") else "no"),
        ("Model version", document.get("model_version")),
        ("Input SHA-256", document.get("input_sha256")),
        ("Verdict", verdict.get("overall") if isinstance(verdict, dict) else verdict),
        ("Verdict message", verdict.get("message") if isinstance(verdict, dict) else None),
        ("Sampling", sampling.get("message") if isinstance(sampling, dict) else sampling),
    ]
    for row, (label, value) in enumerate(header, start=1):
        sheet.cell(row, 1, label).font = BOLD
        sheet.cell(row, 2, _text(value))
    row = len(header) + 2
    columns = ["Cycle", "Declared [g/km]", "Predicted [g/km]", "Deviation [%]", "Outcome", "Phases [g/km]"]
    for column, title in enumerate(columns, start=1):
        sheet.cell(row, column, title).font = BOLD
    cycle_verdicts = verdict.get("cycles", {}) if isinstance(verdict, dict) else {}
    for name in ("nedc_h", "nedc_l", "wltp_h", "wltp_l", "wltp_m"):
        values = document.get(name)
        if not values:
            continue
        row += 1
        declared = values.get("declared_g_km")
        deviation = (document.get("deviation_pct") or {}).get(name)
        if deviation is None and name.startswith("wltp"):
            deviation = values.get("self_check_deviation_pct")
            declared = values.get("measured_g_km")
        phases = ", ".join(f"{phase} {value:.2f}" for phase, value in (values.get("phases_g_km") or {}).items()
                           if value is not None)
        outcome = (cycle_verdicts.get(name) or {}).get("outcome") or ("WLTP self-check vs bags" if
                                                                      name.startswith("wltp") else None)
        for column, value in enumerate(
            [CYCLE_LABELS[name], declared, values.get("co2_g_km"), deviation, outcome, phases], start=1
        ):
            cell = sheet.cell(row, column, value)
            if isinstance(value, float):
                cell.number_format = "0.00"
    row += 2
    for title, items in (("Failures", document.get("failures") or []),
                         ("Warnings", [w.get("message") if isinstance(w, dict) else w
                                       for w in document.get("warnings") or []])):
        sheet.cell(row, 1, title).font = BOLD
        for item in items or ["none"]:
            sheet.cell(row, 2, _text(item))
            row += 1
        row += 1
    sheet.column_dimensions["A"].width = 22
    sheet.column_dimensions["B"].width = 40
    for letter in "CDEF":
        sheet.column_dimensions[letter].width = 18


def _calibration(workbook: Workbook, document: dict) -> None:
    sheet = workbook.create_sheet("Calibration")
    row = 1
    for name, calibration in (document.get("calibration") or {}).items():
        sheet.cell(row, 1, CYCLE_LABELS.get(name, name)).font = BOLD
        row += 1
        for column, title in enumerate(["Submodel", "Metric", "Value", "Limit", "Passed", "Detail"], start=1):
            sheet.cell(row, column, title).font = BOLD
        for quality in calibration.get("quality", []):
            row += 1
            for column, key in enumerate(["submodel", "metric", "value", "limit", "passed", "detail"], start=1):
                sheet.cell(row, column, _text(quality.get(key)))
        row += 2
        sheet.cell(row, 1, "Parameter").font = BOLD
        sheet.cell(row, 2, "Value").font = BOLD
        for parameter, value in calibration.get("parameters", {}).items():
            row += 1
            sheet.cell(row, 1, parameter)
            sheet.cell(row, 2, value)
        row += 2
    sheet.column_dimensions["A"].width = 34
    sheet.column_dimensions["B"].width = 40


def _series_sheet(workbook: Workbook, title: str, series: dict, charts) -> None:
    sheet = workbook.create_sheet(title[:31])
    names = ["times_s"] + [name for name in series if name != "times_s"]
    length = len(series.get("times_s") or [])
    for column, name in enumerate(names, start=1):
        sheet.cell(1, column, name).font = BOLD
    for row_values in zip(*(series[name] for name in names), strict=False):
        sheet.append(list(row_values))
    if length < 2:
        return
    x_values = Reference(sheet, min_col=1, min_row=2, max_row=length + 1)
    anchor_row = 2
    for chart_title, wanted in charts:
        present = [name for name in wanted if name in names]
        if not present:
            continue
        chart = ScatterChart()
        chart.title = f"{title}: {chart_title}"
        chart.style = 13
        chart.x_axis.title = "Time [s]"
        chart.y_axis.title = chart_title
        chart.height, chart.width = 8, 18
        for name in present:
            column = names.index(name) + 1
            values = Reference(sheet, min_col=column, min_row=1, max_row=length + 1)
            line = Series(values, x_values, title_from_data=True)
            line.marker.symbol = "none"
            line.smooth = False
            chart.series.append(line)
        sheet.add_chart(chart, f"{get_column_letter(len(names) + 2)}{anchor_row}")
        anchor_row += 17


def write_report(document: dict) -> bytes:
    """The xlsx report of a result document (as produced by ``result_document``)."""
    workbook = Workbook()
    _summary(workbook, document)
    _calibration(workbook, document)
    series = document.get("series") or {}
    for name in ("wltp_h", "wltp_l", "wltp_m"):
        if name in series:
            _series_sheet(workbook, f"{CYCLE_LABELS[name]} calibration", series[name], WLTP_CHARTS)
    for name in ("nedc_h", "nedc_l"):
        if name in series:
            _series_sheet(workbook, f"{CYCLE_LABELS[name]} prediction", series[name], CYCLE_CHARTS)
    buffer = io.BytesIO()
    workbook.save(buffer)
    return buffer.getvalue()
