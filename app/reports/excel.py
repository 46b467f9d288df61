"""The Excel output report of one result document (openpyxl, native Excel charts).

Sheets: ``Summary`` (declared, predicted and deviation per cycle with its 95 % interval, each NEDC phase's
interval, the verdict and sampling when the document carries them, failures and warnings), ``Calibration`` (identified parameters and fit
quality per WLTP test), one sheet of 1 Hz series per cycle, and charts: engine speed and coolant
temperature measured vs simulated on each WLTP test, cumulative CO2 (identified vs simulated on
WLTP, predicted on NEDC).
"""

from __future__ import annotations

import io

from openpyxl import Workbook
from openpyxl.cell import WriteOnlyCell
from openpyxl.chart import Reference, ScatterChart, Series
from openpyxl.styles import Font
from openpyxl.utils import get_column_letter

from app.reports.document import plot_series

BOLD = Font(bold=True)
CYCLE_LABELS = {
    "nedc_h": "NEDC-H",
    "nedc_l": "NEDC-L",
    "wltp_h": "WLTP-H",
    "wltp_l": "WLTP-L",
    "wltp_m": "WLTP-M",
}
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


def _bold(sheet, value) -> WriteOnlyCell:
    cell = WriteOnlyCell(sheet, value)
    cell.font = BOLD
    return cell


def _number(sheet, value) -> object:
    if not isinstance(value, float):
        return value
    cell = WriteOnlyCell(sheet, value)
    cell.number_format = "0.00"
    return cell


def _summary(workbook: Workbook, document: dict) -> None:
    sheet = workbook.create_sheet("Summary")
    sheet.column_dimensions["A"].width = 22
    sheet.column_dimensions["B"].width = 40
    for letter in "CDEFGHI":
        sheet.column_dimensions[letter].width = 18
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
    for label, value in header:
        sheet.append([_bold(sheet, label), _text(value)])
    sheet.append([])
    columns = [
        "Cycle", "Declared [g/km]", "Predicted [g/km]", "95 % interval low [g/km]", "95 % interval high [g/km]",
        "Deviation [%]", "Outcome", "Phases [g/km]", "Variance shares", "Interval widened by",
    ]
    sheet.append([_bold(sheet, title) for title in columns])
    cycle_verdicts = verdict.get("cycles", {}) if isinstance(verdict, dict) else {}
    for name in ("nedc_h", "nedc_l", "wltp_h", "wltp_l", "wltp_m"):
        values = document.get(name)
        if not values:
            continue
        declared = values.get("declared_g_km")
        deviation = (document.get("deviation_pct") or {}).get(name)
        if deviation is None and name.startswith("wltp"):
            deviation = values.get("self_check_deviation_pct")
            declared = values.get("measured_g_km")
        phases = ", ".join(
            f"{phase} {value:.2f}"
            for phase, value in (values.get("phases_g_km") or {}).items()
            if value is not None
        )
        outcome = (cycle_verdicts.get(name) or {}).get("outcome") or (
            "WLTP self-check vs bags" if name.startswith("wltp") else None
        )
        low, high = values.get("interval_g_km") or (None, None)
        shares = ", ".join(
            f"{source} {share:.0%}" for source, share in (values.get("variance_shares") or {}).items() if share is not None
        )
        widened_by = ", ".join(values["interval_widened_by"]) or "none" if "interval_widened_by" in values else None
        row = [CYCLE_LABELS[name], declared, values.get("co2_g_km"), low, high, deviation, outcome, phases, shares,
               widened_by]
        sheet.append([_number(sheet, value) for value in row])
    sheet.append([])
    _phase_intervals(sheet, document)
    for title, items in (
        ("Failures", document.get("failures") or []),
        (
            "Warnings",
            [w.get("message") if isinstance(w, dict) else w for w in document.get("warnings") or []],
        ),
    ):
        for index, item in enumerate(items or ["none"]):
            sheet.append([_bold(sheet, title) if index == 0 else None, _text(item)])
        sheet.append([])


def _phase_intervals(sheet, document: dict) -> None:
    """Each NEDC phase's predicted value and 95 % interval (documents of schema 4 on)."""
    rows = [
        [f"{CYCLE_LABELS[name]} {phase.upper()}", None, (values.get("phases_g_km") or {}).get(phase), low, high]
        for name in ("nedc_h", "nedc_l")
        if (values := document.get(name))
        for phase, (low, high) in (values.get("phase_intervals_g_km") or {}).items()
    ]
    if not rows:
        return
    sheet.append([_bold(sheet, title) for title in (
        "Phase", None, "Predicted [g/km]", "95 % interval low [g/km]", "95 % interval high [g/km]")])
    for row in rows:
        sheet.append([_number(sheet, value) for value in row])
    sheet.append([])


def _calibration(workbook: Workbook, document: dict) -> None:
    sheet = workbook.create_sheet("Calibration")
    sheet.column_dimensions["A"].width = 34
    sheet.column_dimensions["B"].width = 40
    quality_keys = ["submodel", "metric", "value", "limit", "passed", "detail"]
    for name, calibration in (document.get("calibration") or {}).items():
        sheet.append([_bold(sheet, CYCLE_LABELS.get(name, name))])
        sheet.append([_bold(sheet, key.capitalize()) for key in quality_keys])
        for quality in calibration.get("quality", []):
            sheet.append([_text(quality.get(key)) for key in quality_keys])
        sheet.append([])
        sheet.append([_bold(sheet, "Parameter"), _bold(sheet, "Value")])
        for parameter, value in calibration.get("parameters", {}).items():
            sheet.append([parameter, value])
        sheet.append([])


def _series_sheet(workbook: Workbook, title: str, series: dict, charts) -> None:
    sheet = workbook.create_sheet(title[:31])
    names = ["times_s"] + [name for name in series if name != "times_s"]
    length = len(series.get("times_s") or [])
    sheet.append([_bold(sheet, name) for name in names])
    for row_values in zip(*(series[name] for name in names), strict=False):
        sheet.append(row_values)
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


LIFE_CYCLE_COLUMNS = (
    ("declared_g_km", "Declared [g/km]"), ("predicted_g_km", "Correlation [g/km]"),
    ("official_g_km", "Official NEDC [g/km]"), ("official_source", "Official from"),
    ("measured_g_km", "Measured [g/km]"), ("deviation_factor", "De"), ("verification_factor", "Verification factor"),
)  # fmt: skip


def _life_cycle(workbook: Workbook, life_cycle: dict) -> None:
    """The family case after the verdict (``app.services.cases``): its state and, per vehicle, the official
    value, the measured value, De and the verification factor once known."""
    sheet = workbook.create_sheet("Life cycle")
    sheet.column_dimensions["A"].width = 22
    sheet.append([_bold(sheet, "State"), _text(life_cycle["state"])])
    sheet.append([_bold(sheet, "Records"), len(life_cycle["records"])])
    sheet.append([])
    sheet.append([_bold(sheet, "Vehicle")] + [_bold(sheet, title) for _name, title in LIFE_CYCLE_COLUMNS])
    for vehicle, values in life_cycle["vehicles"].items():
        if values:
            test = values["physical_test"]
            row = {**values, "measured_g_km": test["co2_g_km"] if test else None}
            sheet.append([vehicle] + [_text(row[name]) for name, _title in LIFE_CYCLE_COLUMNS])
    rule = life_cycle["deviation_rule"]
    sheet.append([])
    sheet.append([_bold(sheet, "De and verification factor"), f"{rule['formula']} ({rule['point']})"])
    if rule["provisional"]:
        sheet.append([_bold(sheet, "Provisional"), rule["why_provisional"]])


def write_report(document: dict, life_cycle: dict | None = None) -> bytes:
    """The xlsx report of a result document (as produced by ``result_document``), with its family case's
    life cycle (``app.services.cases.case_view``) when the case follows this result."""
    # Write-only: rows stream to the file as they are appended instead of being kept as cell objects of
    # the whole workbook (the series sheets hold some 50 000 values); what time is left is openpyxl
    # serialising each cell, which lxml (when installed) cuts by about a quarter.
    workbook = Workbook(write_only=True)
    _summary(workbook, document)
    if life_cycle is not None:
        _life_cycle(workbook, life_cycle)
    _calibration(workbook, document)
    series = plot_series(document)
    for name in ("wltp_h", "wltp_l", "wltp_m"):
        if name in series:
            _series_sheet(workbook, f"{CYCLE_LABELS[name]} calibration", series[name], WLTP_CHARTS)
    for name in ("nedc_h", "nedc_l"):
        if name in series:
            _series_sheet(workbook, f"{CYCLE_LABELS[name]} prediction", series[name], CYCLE_CHARTS)
    buffer = io.BytesIO()
    workbook.save(buffer)
    return buffer.getvalue()
