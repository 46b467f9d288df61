"""The server-side SVG charts: tick choice, thinning that keeps peaks, and what each chart draws."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ElementTree

from app.portal.plots import (
    BarGroup,
    Line,
    bar_chart,
    decimated,
    histogram,
    line_chart,
    nice_ticks,
    result_figures,
)

SVG = "{http://www.w3.org/2000/svg}"


def parsed(svg) -> ElementTree.Element:
    return ElementTree.fromstring(str(svg))


def test_ticks_are_round_and_cover_the_range():
    assert nice_ticks(0, 1800, 8) == [0, 250, 500, 750, 1000, 1250, 1500, 1750, 2000]
    assert nice_ticks(-3.2, 7.9, 5) == [-5, -2.5, 0, 2.5, 5, 7.5, 10]
    assert nice_ticks(0, 1, 5, whole=True) == [0, 1]
    assert nice_ticks(5, 5)[0] <= 5 <= nice_ticks(5, 5)[-1]


def test_thinning_keeps_a_one_sample_peak_and_bounds_the_points():
    times = list(range(1801))
    speed = [800.0] * 1801
    speed[1234] = 4321.0
    kept = decimated(times, speed, 600)
    assert len(kept) <= 610 and (1234, 4321.0) in kept
    assert decimated(times[:10], speed[:10], 600) == list(zip(times[:10], speed[:10], strict=True))


def test_line_chart_draws_each_line_with_its_legend_and_breaks_at_gaps():
    chart = parsed(
        line_chart("Engine speed", "time [s]", "Engine speed [rpm]",
                   [Line("measured", [0, 1, 2, 3], [800, 900, None, 1000]), Line("simulated", [0, 1, 2, 3], [810, 890, 950, 990])])
    )  # fmt: skip
    paths = chart.findall(f"{SVG}path")
    assert len(paths) == 2 and paths[0].get("d").count("M") == 2 and paths[1].get("d").count("M") == 1
    assert paths[0].get("stroke") != paths[1].get("stroke") and paths[1].get("stroke-dasharray")
    assert chart.get("role") == "img" and chart.find(f"{SVG}title").text == "Engine speed"
    assert "measured from 800 to 1000" in chart.find(f"{SVG}desc").text
    texts = [text.text for text in chart.iter(f"{SVG}text")]
    assert "measured" in texts and "simulated" in texts and "time [s]" in texts


def test_chart_text_is_escaped():
    chart = line_chart("<script>", "x", "y", [Line("a & b", [0, 1], [1, 2])])
    assert "<script>" not in str(chart) and parsed(chart).find(f"{SVG}title").text == "<script>"


def test_bar_chart_prints_each_value_on_its_bar():
    chart = parsed(
        bar_chart(
            "NEDC",
            "CO2 [g/km]",
            ["NEDC-H", "NEDC-L"],
            [BarGroup("UDC", [196.1, 188.5]), BarGroup("EUDC", [154.3, None])],
        )
    )
    bars = [rect for rect in chart.iter(f"{SVG}rect") if rect.get("height") and float(rect.get("width")) > 20]
    assert len(bars) == 3
    assert {text.text for text in chart.iter(f"{SVG}text")} >= {"196.1", "188.5", "154.3", "UDC", "EUDC"}


def test_bar_chart_draws_an_error_bar_spanning_the_interval():
    chart = parsed(
        bar_chart("NEDC", "CO2 [g/km]", ["NEDC-H", "NEDC-L"],
                  [BarGroup("combined", [150.0, 140.0], [(144.0, 156.0), None])])
    )
    error_bars = [path for path in chart.iter(f"{SVG}path") if path.get("class") == "error-bar"]
    assert len(error_bars) == 1
    bar = next(rect for rect in chart.iter(f"{SVG}rect") if rect.get("height") and float(rect.get("width")) > 20)
    top = float(bar.get("y"))  # the bar's top is the 150.0 value: the interval spans it, above and below
    low_y, high_y = (float(value) for value in re.findall(r"M[\d.]+ ([\d.]+)V([\d.]+)", error_bars[0].get("d"))[0])
    assert high_y < top < low_y
    assert "95 % interval 144.0-156.0" in chart.find(f"{SVG}desc").text


def test_histogram_counts_values_per_bin_and_marks_the_tolerance():
    chart = parsed(
        histogram("deviations", "deviation [%]", [0.2, 0.7, 1.5, -3.9, 5.0], 1.0, [(4.0, "tolerance 4 %")])
    )
    counts = sorted(
        int(re.search(r": (\d+)$", rect.find(f"{SVG}title").text).group(1))
        for rect in chart.iter(f"{SVG}rect")
    )
    assert counts == [1, 1, 1, 2]
    assert any(text.text == "tolerance 4 %" for text in chart.iter(f"{SVG}text"))
    assert "5 results" in chart.find(f"{SVG}desc").text
    assert "no results yet" in str(histogram("deviations", "deviation [%]", [], 1.0))


def test_result_figures_cover_wltp_signals_and_nedc_phases():
    times = [0.0, 1.0, 2.0]
    wltp = {"times_s": times, **{name: [1.0, 2.0, 3.0] for name in (
        "engine_speed_measured_rpm", "engine_speed_simulated_rpm", "coolant_measured_c", "coolant_simulated_c",
        "co2_cumulative_identified_g", "co2_cumulative_simulated_g")}}  # fmt: skip
    nedc = {"co2_g_km": 150.0, "phases_g_km": {"udc": 190.0, "eudc": 130.0}}
    document = {
        "series": {"wltp_h": wltp, "nedc_h": {"times_s": times, "co2_cumulative_g": [0.0, 1.0, 2.0]}},
        "nedc_h": nedc,
        "nedc_l": None,
    }
    headings = [figure.heading for figure in result_figures(document)]
    assert headings == [
        "WLTP-H engine speed", "WLTP-H coolant temperature", "WLTP-H cumulative CO2",
        "NEDC predicted CO2 per phase", "NEDC predicted cumulative CO2",
    ]  # fmt: skip
    # schema 2 stores the CO2 rates only: the cumulative plots integrate them
    for signals, cumulative, rate in (
        (wltp, ("co2_cumulative_identified_g", "co2_cumulative_simulated_g"), ("co2_identified_g_s", "co2_simulated_g_s")),
        (document["series"]["nedc_h"], ("co2_cumulative_g",), ("co2_g_s",)),
    ):  # fmt: skip
        for name, rate_name in zip(cumulative, rate, strict=True):
            del signals[name]
            signals[rate_name] = [1.0, 2.0, 3.0]
    assert [figure.heading for figure in result_figures(document)] == headings


def test_the_nedc_bars_carry_the_interval_of_each_phase_and_of_the_combined_value():
    nedc = {"co2_g_km": 150.0, "phases_g_km": {"udc": 190.0, "eudc": 130.0}, "interval_g_km": [145.0, 155.0],
            "phase_intervals_g_km": {"udc": [180.0, 200.0], "eudc": [126.0, 134.0]}}
    old_schema = {"co2_g_km": 140.0, "phases_g_km": {"udc": 180.0, "eudc": 120.0}, "interval_g_km": [135.0, 145.0]}
    figure = next(figure for figure in result_figures({"nedc_h": nedc, "nedc_l": old_schema})
                  if figure.heading == "NEDC predicted CO2 per phase")
    chart = ElementTree.fromstring(str(figure.svg))
    assert len([path for path in chart.iter(f"{SVG}path") if path.get("class") == "error-bar"]) == 4
    description = chart.find(f"{SVG}desc").text
    assert "NEDC-H UDC 190.0 (95 % interval 180.0-200.0)" in description
    assert "NEDC-H EUDC 130.0 (95 % interval 126.0-134.0)" in description
    assert "NEDC-L UDC 180.0;" in description and "NEDC-L combined 140.0 (95 % interval 135.0-145.0)" in description
