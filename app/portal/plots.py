"""Charts as inline SVG, drawn on the server from the result document's series (no JavaScript, no CDN).

Every chart is an ``<svg role="img">`` with a ``<title>`` and a ``<desc>`` that states what it shows in
words, so that a screen reader gets the gist; lines differ by dash pattern as well as by colour
(the Okabe–Ito colour-blind-safe palette), so that the plots read in greyscale too.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import count
from xml.sax.saxutils import escape

from markupsafe import Markup

from app.reports.document import plot_series

COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7")
DASHES = ("", "6 3", "2 2", "8 2 2 2")
WIDTH_PX, HEIGHT_PX = 760, 280
MARGIN_LEFT_PX, MARGIN_RIGHT_PX, MARGIN_TOP_PX, MARGIN_BOTTOM_PX = 64, 16, 36, 44
MAX_POINTS_PER_LINE = 900
_chart_ids = count(1)


@dataclass(frozen=True)
class Line:
    """One series of a line chart; ``y`` may hold ``None`` (a gap in the line)."""

    label: str
    x: Sequence[float]
    y: Sequence[float | None]


@dataclass(frozen=True)
class BarGroup:
    """One group of bars (e.g. an NEDC phase) with one value per series (e.g. NEDC-H, NEDC-L); ``intervals``
    holds, per series, an error bar (low, high) or ``None``."""

    label: str
    values: Sequence[float | None]
    intervals: Sequence[tuple[float, float] | None] = ()


def nice_ticks(low: float, high: float, target_count: int = 5, whole: bool = False) -> list[float]:
    """Round tick values (1, 2, 2.5 or 5 × 10ⁿ apart; whole numbers only when ``whole``, for counts)
    covering ``low``..``high``."""
    if not (math.isfinite(low) and math.isfinite(high)):
        return [0.0]
    if high <= low:
        high = low + (abs(low) or 1.0)
    raw_step = (high - low) / max(target_count, 1)
    magnitude = 10 ** math.floor(math.log10(raw_step))
    step = next(m * magnitude for m in (1, 2, 2.5, 5, 10) if m * magnitude >= raw_step)
    if whole:
        step = max(1, math.ceil(step))
    first = math.floor(low / step) * step
    ticks, value = [], first
    while value <= high + step * 1e-9:
        ticks.append(round(value, 10))
        value += step
    if ticks[-1] < high:
        ticks.append(round(value, 10))
    return ticks


def decimated(
    x: Sequence[float], y: Sequence[float | None], max_points: int
) -> list[tuple[float, float | None]]:
    """At most about ``max_points`` points that keep every bucket's minimum and maximum, so that short
    peaks (an engine-speed spike at a gear change) survive the thinning."""
    points = list(zip(x, y, strict=False))
    if len(points) <= max_points:
        return points
    bucket = math.ceil(len(points) / (max_points // 2))
    kept: list[tuple[float, float | None]] = []
    for start in range(0, len(points), bucket):
        chunk = points[start : start + bucket]
        if any(value is None for _, value in chunk):
            kept.extend(chunk[:1] + [point for point in chunk if point[1] is None][:1])
            continue
        lowest = min(chunk, key=lambda point: point[1])
        highest = max(chunk, key=lambda point: point[1])
        kept.extend(sorted({lowest, highest}, key=lambda point: point[0]))
    return kept


class _Frame:
    """Maps data coordinates onto the plot area of a chart."""

    def __init__(self, x_ticks: list[float], y_ticks: list[float], width: int, height: int):
        self.x_low, self.x_high = x_ticks[0], x_ticks[-1]
        self.y_low, self.y_high = y_ticks[0], y_ticks[-1]
        self.left, self.right = MARGIN_LEFT_PX, width - MARGIN_RIGHT_PX
        self.top, self.bottom = MARGIN_TOP_PX, height - MARGIN_BOTTOM_PX

    def px(self, x: float) -> float:
        return self.left + (x - self.x_low) / ((self.x_high - self.x_low) or 1) * (self.right - self.left)

    def py(self, y: float) -> float:
        return self.bottom - (y - self.y_low) / ((self.y_high - self.y_low) or 1) * (self.bottom - self.top)


def _number_label(value: float) -> str:
    return f"{value:g}" if abs(value) < 1e6 else f"{value:.3g}"


def _axes(frame: _Frame, x_ticks, y_ticks, x_label: str, y_label: str, x_tick_labels=None) -> list[str]:
    parts = []
    for tick in y_ticks:
        y = frame.py(tick)
        parts.append(
            f'<line class="grid" x1="{frame.left}" x2="{frame.right}" y1="{y:.1f}" y2="{y:.1f}"/>'
            f'<text class="tick" x="{frame.left - 6}" y="{y + 4:.1f}" text-anchor="end">{_number_label(tick)}</text>'
        )
    for index, tick in enumerate(x_ticks):
        x = frame.px(tick)
        label = x_tick_labels[index] if x_tick_labels else _number_label(tick)
        parts.append(
            f'<line class="axis" x1="{x:.1f}" x2="{x:.1f}" y1="{frame.bottom}" y2="{frame.bottom + 4}"/>'
            f'<text class="tick" x="{x:.1f}" y="{frame.bottom + 17}" text-anchor="middle">{escape(label)}</text>'
        )
    parts.append(
        f'<line class="axis" x1="{frame.left}" x2="{frame.right}" y1="{frame.bottom}" y2="{frame.bottom}"/>'
        f'<line class="axis" x1="{frame.left}" x2="{frame.left}" y1="{frame.top}" y2="{frame.bottom}"/>'
        f'<text class="axis-label" x="{(frame.left + frame.right) / 2:.1f}" y="{frame.bottom + 36}" '
        f'text-anchor="middle">{escape(x_label)}</text>'
        f'<text class="axis-label" x="14" y="{(frame.top + frame.bottom) / 2:.1f}" text-anchor="middle" '
        f'transform="rotate(-90 14 {(frame.top + frame.bottom) / 2:.1f})">{escape(y_label)}</text>'
    )
    return parts


def _legend(labels: Sequence[str], frame: _Frame, swatch: str) -> list[str]:
    parts, x = [], frame.left
    for index, label in enumerate(labels):
        colour, dash = COLOURS[index % len(COLOURS)], DASHES[index % len(DASHES)]
        if swatch == "line":
            parts.append(
                f'<line x1="{x}" x2="{x + 24}" y1="14" y2="14" stroke="{colour}" stroke-width="2.5"'
                + (f' stroke-dasharray="{dash}"' if dash else "")
                + "/>"
            )
        else:
            parts.append(f'<rect x="{x}" y="8" width="14" height="12" fill="{colour}"/>')
        parts.append(f'<text class="legend" x="{x + 30}" y="18">{escape(label)}</text>')
        x += 40 + 7 * len(label)
    return parts


def _svg(title: str, description: str, width: int, height: int, parts: list[str]) -> Markup:
    chart_id = f"chart-{next(_chart_ids)}"
    return Markup(
        f'<svg class="chart" viewBox="0 0 {width} {height}" role="img" '
        f'aria-labelledby="{chart_id}-title {chart_id}-desc" xmlns="http://www.w3.org/2000/svg">'
        f'<title id="{chart_id}-title">{escape(title)}</title><desc id="{chart_id}-desc">{escape(description)}</desc>'
        + "".join(parts)
        + "</svg>"
    )


def _finite(values) -> list[float]:
    return [value for value in values if value is not None and math.isfinite(value)]


def line_chart(
    title: str, x_label: str, y_label: str, lines: Sequence[Line], description: str = ""
) -> Markup:
    """A line chart of ``lines`` sharing one x axis (e.g. time in s)."""
    all_x = _finite(value for line in lines for value in line.x)
    all_y = _finite(value for line in lines for value in line.y)
    if not all_x or not all_y:
        return _svg(title, "no data", WIDTH_PX, 60, ['<text class="tick" x="10" y="30">no data</text>'])
    x_ticks = nice_ticks(min(all_x), max(all_x), 8)
    y_ticks = nice_ticks(min(all_y), max(all_y), 5)
    frame = _Frame(x_ticks, y_ticks, WIDTH_PX, HEIGHT_PX)
    parts = _axes(frame, x_ticks, y_ticks, x_label, y_label)
    for index, line in enumerate(lines):
        commands, pen_down = [], False
        for x, y in decimated(line.x, line.y, MAX_POINTS_PER_LINE):
            if y is None or x is None:
                pen_down = False
                continue
            commands.append(f"{'L' if pen_down else 'M'}{frame.px(x):.1f} {frame.py(y):.1f}")
            pen_down = True
        dash = DASHES[index % len(DASHES)]
        parts.append(
            f'<path class="series" d="{" ".join(commands)}" fill="none" stroke="{COLOURS[index % len(COLOURS)]}" '
            f'stroke-width="1.6"' + (f' stroke-dasharray="{dash}"' if dash else "") + "/>"
        )
    parts += _legend([line.label for line in lines], frame, "line")
    summary = "; ".join(
        f"{line.label} from {min(_finite(line.y)):.4g} to {max(_finite(line.y)):.4g}"
        for line in lines
        if _finite(line.y)
    )
    return _svg(title, description or f"{y_label} against {x_label}: {summary}", WIDTH_PX, HEIGHT_PX, parts)


def bar_chart(title: str, y_label: str, series_labels: Sequence[str], groups: Sequence[BarGroup]) -> Markup:
    """Grouped bars: one group per ``groups`` entry, one bar per series, the value printed on each bar, and an
    error bar (with its bounds in the description) where the group gives an interval."""
    values = _finite(value for group in groups for value in group.values)
    values += _finite(bound for group in groups for interval in group.intervals if interval for bound in interval)
    if not values:
        return _svg(title, "no data", WIDTH_PX, 60, ['<text class="tick" x="10" y="30">no data</text>'])
    y_ticks = nice_ticks(0.0, max(values), 5)
    frame = _Frame([0.0, float(len(groups))], y_ticks, WIDTH_PX, HEIGHT_PX)
    group_centres = [index + 0.5 for index in range(len(groups))]
    parts = _axes(frame, group_centres, y_ticks, "", y_label, [group.label for group in groups])
    bar_width = (frame.px(1) - frame.px(0)) * 0.7 / max(len(series_labels), 1)
    described = []
    for group_index, group in enumerate(groups):
        start = frame.px(group_index + 0.15)
        for series_index, value in enumerate(group.values):
            if value is None:
                continue
            x, y = start + series_index * bar_width, frame.py(value)
            parts.append(
                f'<rect x="{x:.1f}" y="{y:.1f}" width="{bar_width - 2:.1f}" height="{frame.bottom - y:.1f}" '
                f'fill="{COLOURS[series_index % len(COLOURS)]}"/>'
                f'<text class="bar-value" x="{x + bar_width / 2:.1f}" y="{y - 4:.1f}" text-anchor="middle">'
                f"{value:.1f}</text>"
            )
            interval = group.intervals[series_index] if series_index < len(group.intervals) else None
            if interval is None:
                described.append(f"{series_labels[series_index]} {group.label} {value:.1f}")
                continue
            centre, low, high = x + (bar_width - 2) / 2, frame.py(interval[0]), frame.py(interval[1])
            parts.append(
                f'<path class="error-bar" d="M{centre:.1f} {low:.1f}V{high:.1f}M{centre - 5:.1f} {low:.1f}h10'
                f'M{centre - 5:.1f} {high:.1f}h10" stroke="#222" stroke-width="1.5" fill="none"/>'
            )
            described.append(
                f"{series_labels[series_index]} {group.label} {value:.1f} (95 % interval {interval[0]:.1f}-{interval[1]:.1f})"
            )
    parts += _legend(series_labels, frame, "box")
    return _svg(title, f"{y_label}: " + "; ".join(described), WIDTH_PX, HEIGHT_PX, parts)


def histogram(
    title: str,
    x_label: str,
    values: Sequence[float],
    bin_width: float,
    marks: Sequence[tuple[float, str]] = (),
) -> Markup:
    """Counts of ``values`` in bins ``bin_width`` wide (bin edges at multiples of it), with vertical
    ``marks`` (value, label), e.g. the verdict tolerance."""
    finite = _finite(values)
    if not finite:
        return _svg(
            title, "no results yet", WIDTH_PX, 60, ['<text class="tick" x="10" y="30">no results yet</text>']
        )
    first_bin = math.floor(min(finite + [mark for mark, _ in marks]) / bin_width)
    last_bin = math.floor(max(finite + [mark for mark, _ in marks]) / bin_width)
    counts = {index: 0 for index in range(first_bin, last_bin + 1)}
    for value in finite:
        counts[math.floor(value / bin_width)] += 1
    x_ticks = nice_ticks(first_bin * bin_width, (last_bin + 1) * bin_width, 8)
    y_ticks = nice_ticks(0.0, max(counts.values()), 5, whole=True)
    frame = _Frame(x_ticks, y_ticks, WIDTH_PX, HEIGHT_PX)
    parts = _axes(frame, x_ticks, y_ticks, x_label, "number of results")
    for index, number in counts.items():
        if number:
            left, right = frame.px(index * bin_width), frame.px((index + 1) * bin_width)
            top = frame.py(number)
            parts.append(
                f'<rect class="bin" x="{left:.1f}" y="{top:.1f}" width="{max(right - left - 1, 1):.1f}" '
                f'height="{frame.bottom - top:.1f}" fill="{COLOURS[0]}"><title>{index * bin_width:g} to '
                f"{(index + 1) * bin_width:g}: {number}</title></rect>"
            )
    for value, label in marks:
        x = frame.px(value)
        parts.append(
            f'<line x1="{x:.1f}" x2="{x:.1f}" y1="{frame.top}" y2="{frame.bottom}" stroke="{COLOURS[1]}" '
            f'stroke-width="2" stroke-dasharray="6 3"/>'
            f'<text class="legend" x="{x + 4:.1f}" y="{frame.top + 12}">{escape(label)}</text>'
        )
    busiest = max(counts, key=counts.get)
    description = (
        f"{len(finite)} result{'' if len(finite) == 1 else 's'} from {min(finite):.2f} to {max(finite):.2f}; most ({counts[busiest]}) between "
        f"{busiest * bin_width:g} and {(busiest + 1) * bin_width:g}"
    )
    return _svg(title, description, WIDTH_PX, HEIGHT_PX, parts)


TEST_NAMES = {
    "wltp_h": "WLTP-H",
    "wltp_l": "WLTP-L",
    "wltp_m": "WLTP-M",
    "nedc_h": "NEDC-H",
    "nedc_l": "NEDC-L",
}


@dataclass(frozen=True)
class Figure:
    """A chart with the heading it is shown under."""

    heading: str
    svg: Markup


def _interval(bounds: list[float | None] | None) -> tuple[float, float] | None:
    return tuple(bounds) if bounds and None not in bounds else None


def result_figures(document: dict) -> list[Figure]:
    """The plots of a result document: per WLTP test measured vs simulated engine speed, coolant
    temperature and cumulative CO2; the NEDC predicted CO2 per phase and combined, each bar with its 95 %
    interval; the NEDC cumulative CO2."""
    series = plot_series(document)
    figures = []
    for test in ("wltp_h", "wltp_l", "wltp_m"):
        signals = series.get(test)
        if not signals:
            continue
        name, times = TEST_NAMES[test], signals["times_s"]
        for quantity, unit, measured, simulated, measured_label in (
            ("engine speed", "rpm", "engine_speed_measured_rpm", "engine_speed_simulated_rpm", "measured"),
            ("coolant temperature", "°C", "coolant_measured_c", "coolant_simulated_c", "measured"),
            (
                "cumulative CO2",
                "g",
                "co2_cumulative_identified_g",
                "co2_cumulative_simulated_g",
                "from the bags",
            ),
        ):
            if measured in signals and simulated in signals:
                lines = [
                    Line(measured_label, times, signals[measured]),
                    Line("simulated", times, signals[simulated]),
                ]
                title = f"{name}: {quantity}, {measured_label} and simulated"
                figures.append(
                    Figure(
                        f"{name} {quantity}",
                        line_chart(title, "time [s]", f"{quantity[0].upper()}{quantity[1:]} [{unit}]", lines),
                    )
                )
    nedc = {test: document.get(test) for test in ("nedc_h", "nedc_l") if document.get(test)}
    if nedc:
        phases = list(dict.fromkeys(phase for values in nedc.values() for phase in values["phases_g_km"]))
        groups = [
            BarGroup(
                phase.upper(),
                [values["phases_g_km"].get(phase) for values in nedc.values()],
                [_interval((values.get("phase_intervals_g_km") or {}).get(phase)) for values in nedc.values()],
            )
            for phase in phases
        ]
        groups.append(
            BarGroup(
                "combined",
                [values.get("co2_g_km") for values in nedc.values()],
                [_interval(values.get("interval_g_km")) for values in nedc.values()],
            )
        )
        labels = [TEST_NAMES[test] for test in nedc]
        figures.append(
            Figure(
                "NEDC predicted CO2 per phase",
                bar_chart("NEDC predicted CO2 per phase", "CO2 [g/km]", labels, groups),
            )
        )
        lines = [
            Line(TEST_NAMES[test], series[test]["times_s"], series[test]["co2_cumulative_g"])
            for test in nedc
            if "co2_cumulative_g" in series.get(test, {})
        ]
        if lines:
            figures.append(
                Figure(
                    "NEDC predicted cumulative CO2",
                    line_chart("NEDC predicted cumulative CO2", "time [s]", "Cumulative CO2 [g]", lines),
                )
            )
    return figures
