"""The xlsx report: reopened with openpyxl, its sheets, values and native charts are there."""

from __future__ import annotations

import io

import openpyxl
import pytest

from app.correlation import run_correlation
from app.inputs import demo_path, load_input_path
from app.reports.excel import write_report


@pytest.fixture(scope="module")
def document() -> dict:
    document = run_correlation(load_input_path(demo_path(ta=True), mode="ta"))
    return {
        **document,
        "verdict": {
            "overall": "confirmed",
            "message": "declared values confirmed",
            "cycles": {"nedc_h": {"outcome": "confirmed"}},
        },
        "sampling": {"message": "draw 42: not sampled"},
    }


@pytest.fixture(scope="module")
def report(document) -> openpyxl.Workbook:
    return openpyxl.load_workbook(io.BytesIO(write_report(document)))


def _find_row(sheet, label):
    for row in sheet.iter_rows():
        if row[0].value == label:
            return row
    raise KeyError(label)


def test_report_has_the_summary_with_verdict_and_sampling(report, document):
    summary = report["Summary"]
    assert _find_row(summary, "Family id")[1].value == "IP-10-AAA-2017-0000"
    assert _find_row(summary, "Verdict")[1].value == "confirmed"
    assert _find_row(summary, "Sampling")[1].value == "draw 42: not sampled"
    nedc_h = _find_row(summary, "NEDC-H")
    assert nedc_h[1].value == pytest.approx(document["nedc_h"]["declared_g_km"])
    assert nedc_h[2].value == pytest.approx(document["nedc_h"]["co2_g_km"])
    low, high = document["nedc_h"]["interval_g_km"]
    assert (nedc_h[3].value, nedc_h[4].value) == (pytest.approx(low), pytest.approx(high)) and low < nedc_h[2].value < high
    assert nedc_h[5].value == pytest.approx(document["deviation_pct"]["nedc_h"])
    assert nedc_h[6].value == "confirmed"
    assert "structural" in nedc_h[8].value
    assert nedc_h[9].value == (", ".join(document["nedc_h"]["interval_widened_by"]) or "none")
    for phase in ("udc", "eudc"):
        row = _find_row(summary, f"NEDC-H {phase.upper()}")
        low, high = document["nedc_h"]["phase_intervals_g_km"][phase]
        assert row[2].value == pytest.approx(document["nedc_h"]["phases_g_km"][phase])
        assert (row[3].value, row[4].value) == (pytest.approx(low), pytest.approx(high)) and low < row[2].value < high


def test_report_has_calibration_and_series_sheets(report, document):
    assert {
        "Summary",
        "Calibration",
        "WLTP-H calibration",
        "WLTP-L calibration",
        "NEDC-H prediction",
        "NEDC-L prediction",
    } <= set(report.sheetnames)
    calibration = report["Calibration"]
    values = [cell.value for row in calibration.iter_rows() for cell in row]
    assert "co2_params" in values and "Passed" in values
    wltp = report["WLTP-H calibration"]
    header = [cell.value for cell in wltp[1]]
    assert header[0] == "times_s" and "engine_speed_simulated_rpm" in header
    assert wltp.max_row == 1802
    column = header.index("coolant_measured_c") + 1
    assert wltp.cell(1802, column).value == pytest.approx(
        document["series"]["wltp_h"]["coolant_measured_c"][-1]
    )
    nedc = report["NEDC-H prediction"]
    header = [cell.value for cell in nedc[1]]
    total_g = document["nedc_h"]["co2_g_km"] * document["nedc_h"]["distance_km"]
    assert nedc.cell(1182, header.index("co2_cumulative_g") + 1).value == pytest.approx(total_g, rel=0.01)


def test_report_has_native_charts(report):
    titles = []
    for name in ("WLTP-H calibration", "NEDC-H prediction"):
        for chart in report[name]._charts:
            titles.append(
                "".join(run.t for paragraph in chart.title.tx.rich.p for run in (paragraph.r or []))
            )
    assert any("Engine speed" in title for title in titles)
    assert any("Coolant temperature" in title for title in titles)
    assert sum("Cumulative CO2" in title for title in titles) == 2
    wltp_charts = report["WLTP-H calibration"]._charts
    assert all(len(chart.series) == 2 for chart in wltp_charts)  # measured and simulated


def test_report_of_a_minimal_document():
    workbook = openpyxl.load_workbook(io.BytesIO(write_report({"mode": "declaration", "model_version": "x"})))
    assert workbook.sheetnames == ["Summary", "Calibration"]


def test_report_keeps_its_formats_bold_headers_and_column_widths(report):
    summary = report["Summary"]
    assert summary["A1"].font.bold and not summary["B1"].font.bold
    nedc_h = _find_row(summary, "NEDC-H")
    assert [cell.number_format for cell in nedc_h[1:4]] == ["0.00"] * 3
    assert (
        summary.column_dimensions["B"].width == 40
        and report["Calibration"].column_dimensions["A"].width == 34
    )
    assert all(cell.font.bold for cell in report["WLTP-H calibration"][1])


def test_report_charts_plot_the_whole_series_against_time(report):
    (speed, *_rest) = report["WLTP-H calibration"]._charts
    references = [(line.xVal.numRef.f, line.yVal.numRef.f) for line in speed.series]
    assert references == [
        ("'WLTP-H calibration'!$A$2:$A$1802", "'WLTP-H calibration'!$B$2:$B$1802"),
        ("'WLTP-H calibration'!$A$2:$A$1802", "'WLTP-H calibration'!$C$2:$C$1802"),
    ]
