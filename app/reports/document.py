"""The result document: one correlation as plain JSON (what ``co2ta run --json`` prints and the
service stores).

Cycle figures are g/km; ``deviation_pct`` is ``(predicted / declared − 1) · 100``. ``series`` holds
the full 1 Hz signals for plots (per WLTP test: measured vs simulated engine speed and coolant
temperature, identified vs simulated CO2 rate; per NEDC: velocity, gear, engine speed, coolant and
CO2 rate), each rounded to what a plot or a reader can use (``SERIES_RESOLUTION``: 1 rpm, 0.01 °C,
0.001 g/s…); values that are whole numbers (times at 1 Hz, gears, engine speeds) are JSON integers.
The document is stored, hashed into the ledger and served with every result, so its size is paid on
every job (about 210 kB). The cumulative CO2 that the plots and the report show is therefore not
stored but derived from the rates (``plot_series``): schema 1 stored it, a quarter of the series.
The WLTP self-check on the theoretical WLTC is summarised by its figures only.
Every predicted cycle (NEDC-H/L, each WLTP self-check) carries its 95 % interval ``interval_g_km``
[low, high], its standard deviation ``sigma_g_km`` and the share of the variance from each source
(``variance_shares``, ``simcore.uncertainty.SOURCES``); schema 3 added them. Schema 4 added, per NEDC, each
phase's interval and σ (``phase_intervals_g_km``, ``phase_sigmas_g_km``: UDC, EUDC) and what widened the
structural part of its intervals beyond its gearbox type's term (``interval_widened_by``: calibration states,
``gearbox_without_truth``).
Engineering-mode results carry ``"engineering": true``.
"""

from __future__ import annotations

import math

import numpy as np
import orjson

from app.canonical import PlainJSON, large_canonical_json
from app.inputs import ValidatedInput
from app.inputs.quality import combined_bag_co2_g_km
from simcore.types import CalibrationReport, CorrelationResult, CycleResult

DOCUMENT_SCHEMA = "co2ta.result/4"
SERIES_RESOLUTION = {
    "times_s": 3,
    "velocity_kmh": 2,
    "gear": 0,
    "engine_speed_rpm": 0,
    "engine_speed_measured_rpm": 0,
    "engine_speed_simulated_rpm": 0,
    "coolant_temperature_c": 2,
    "coolant_measured_c": 2,
    "coolant_simulated_c": 2,
    "co2_g_s": 3,
    "co2_identified_g_s": 3,
    "co2_simulated_g_s": 3,
    "co2_cumulative_g": 2,
    "co2_cumulative_identified_g": 2,
    "co2_cumulative_simulated_g": 2,
}
"""Decimals kept of each plotted series: well below what a plot or the report's reader resolves."""
CUMULATIVE_SERIES = {
    "co2_cumulative_g": "co2_g_s",
    "co2_cumulative_identified_g": "co2_identified_g_s",
    "co2_cumulative_simulated_g": "co2_simulated_g_s",
}
"""Each plotted cumulative CO2 series [g] and the rate [g/s] it integrates."""
WLTP_PLOT_SERIES = (
    "engine_speed_measured_rpm",
    "engine_speed_simulated_rpm",
    "coolant_measured_c",
    "coolant_simulated_c",
    "co2_identified_g_s",
    "co2_simulated_g_s",
)
CYCLE_PLOT_SERIES = ("velocity_kmh", "gear", "engine_speed_rpm", "coolant_temperature_c", "co2_g_s")


def _number(value) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _rounded(name: str, values: np.ndarray) -> list[float | int | None]:
    """``values`` to the resolution of series ``name``; whole numbers as ints (they encode several times
    faster and shorter than floats), non-finite values as ``None`` (a gap in the plot)."""
    array = np.round(np.asarray(values, dtype=float), SERIES_RESOLUTION[name])
    finite = np.isfinite(array)
    if finite.all():
        if np.array_equal(array, np.trunc(array)) and np.abs(array).max(initial=0.0) < 2**53:
            return array.astype(np.int64).tolist()
        return array.tolist()
    return [item if math.isfinite(item) else None for item in array.tolist()]


def _cumulative_g(times_s: np.ndarray, co2_g_s: np.ndarray) -> np.ndarray:
    """Running trapezoidal integral of a g/s series [g]."""
    steps = 0.5 * (co2_g_s[1:] + co2_g_s[:-1]) * np.diff(times_s)
    return np.concatenate(([0.0], np.cumsum(steps)))


def _cycle(result: CycleResult) -> dict:
    values = {
        "co2_g_km": _number(result.co2_g_km),
        "phases_g_km": {phase: _number(value) for phase, value in result.phases_g_km.items()},
        "distance_km": _number(result.distance_km),
        "fuel_l_100km": _number(result.fuel_l_100km),
    }
    uncertainty = result.uncertainty
    if uncertainty is not None:
        values["interval_g_km"] = [_number(bound) for bound in uncertainty.interval_g_km]
        values["sigma_g_km"] = _number(uncertainty.sigma_g_km)
        values["variance_shares"] = {source: _number(share) for source, share in uncertainty.variance_shares.items()}
        if uncertainty.phases:
            values["phase_intervals_g_km"] = {
                phase: [_number(bound) for bound in phase_uncertainty.interval_g_km]
                for phase, phase_uncertainty in uncertainty.phases.items()
            }
            values["phase_sigmas_g_km"] = {phase: _number(u.sigma_g_km) for phase, u in uncertainty.phases.items()}
            values["interval_widened_by"] = list(uncertainty.widened_by)
    return values


def _cycle_series(result: CycleResult) -> dict:
    series = result.series
    times = np.asarray(series["times_s"], dtype=float)
    plotted = {"times_s": _rounded("times_s", times)}
    for name in CYCLE_PLOT_SERIES:
        if name in series:
            plotted[name] = _rounded(name, series[name])
    return plotted


def _calibration(report: CalibrationReport) -> dict:
    return {
        "parameters": {name: _number(value) for name, value in report.parameters.items()},
        "quality": [
            {
                "submodel": quality.submodel,
                "metric": quality.metric,
                "value": _number(quality.value),
                "limit": _number(quality.limit),
                "passed": bool(quality.passed),
                "detail": quality.detail,
            }
            for quality in report.quality
        ],
        "warnings": list(report.warnings),
    }


def _calibration_series(report: CalibrationReport) -> dict:
    series = report.series
    times = np.asarray(series["times_s"], dtype=float)
    plotted = {"times_s": _rounded("times_s", times)}
    for name in WLTP_PLOT_SERIES:
        if name in series:
            plotted[name] = _rounded(name, series[name])
    return plotted


def plot_series(document: dict) -> dict[str, dict[str, list]]:
    """The document's series per test, with the cumulative CO2 of each rate (``CUMULATIVE_SERIES``)
    integrated from its stored values; a document of schema 1, which stored them, keeps its own."""
    plotted = {}
    for test, stored in (document.get("series") or {}).items():
        signals = dict(stored)
        times = np.asarray(signals.get("times_s", ()), dtype=float)
        for cumulative, rate in CUMULATIVE_SERIES.items():
            if rate in signals and cumulative not in signals:
                # a gap (None) in the rate is NaN here: the running total has a gap from there on
                cumulative_g = _cumulative_g(times, np.asarray(signals[rate], dtype=float))
                signals[cumulative] = _rounded(cumulative, cumulative_g)
        plotted[test] = signals
    return plotted


def result_document(result: CorrelationResult, validated: ValidatedInput) -> PlainJSON:
    """The document of one correlation of ``validated``, of plain JSON values only."""
    case = validated.case
    document: dict = {
        "schema": DOCUMENT_SCHEMA,
        "model_version": result.model_version,
        "mode": validated.mode,
        "engineering": validated.mode == "engineering",
        "family_id": validated.family_id,
        "input_sha256": validated.sha256(),
        "vehicle": {"fuel_type": case.fuel.fuel_type, "gearbox_type": case.drivetrain.gearbox_type},
        "deviation_pct": {name: _number(value) for name, value in result.deviation_pct.items()},
        "failures": list(result.failures),
        "warnings": [warning.as_dict() for warning in validated.warnings]
        + [
            {"loc": "model", "code": "model", "message": message, "value": None}
            for message in result.warnings
        ],
        "calibration": {name: _calibration(report) for name, report in result.calibrations.items()},
        "series": {},
    }
    nedc_tests = {"nedc_h": case.nedc_h, "nedc_l": case.nedc_l}
    for name, test in nedc_tests.items():
        predicted = getattr(result, name)
        if predicted is None:
            document[name] = None
            continue
        document[name] = {
            **_cycle(predicted),
            "declared_g_km": _number(test.declared_co2_g_km) if test else None,
        }
        document["series"][name] = _cycle_series(predicted)
    wltp_tests = {"wltp_h": case.wltp_h, "wltp_l": case.wltp_l, "wltp_m": case.wltp_m}
    for name, test in wltp_tests.items():
        simulated = getattr(result, name)
        if simulated is None or test is None:
            document[name] = None
            continue
        measured = combined_bag_co2_g_km(case, test)
        document[name] = {
            **_cycle(simulated),
            "measured_g_km": _number(measured),
            "measured_phases_g_km": test.bag_co2_g_km.model_dump(),
            "declared_g_km": _number(test.targets.declared_co2_emission_value_g_km),
            "self_check_deviation_pct": _number((simulated.co2_g_km / measured - 1) * 100)
            if measured
            else None,
        }
    for name, report in result.calibrations.items():
        document["series"][name] = _calibration_series(report)
    document["extra_cycles"] = [{"name": extra.name, **_cycle(extra)} for extra in result.extra_cycles]
    series = document.pop("series")
    # The figures (~10 kB) are read back from their JSON, which makes them plain whatever their sources
    # hold (numpy scalars, NaN in a warning's value); the series (~270 kB) are plain as _rounded builds them.
    return PlainJSON({**orjson.loads(large_canonical_json(document)), "series": series})


def summary_lines(document: dict) -> list[str]:
    """A person's view of a result document (``co2ta run``)."""
    lines = [
        f"family {document.get('family_id') or '-'}  mode {document['mode']}  model {document['model_version']}"
        + ("  [ENGINEERING RESULT: not for type approval]" if document.get("engineering") else ""),
    ]
    for name in ("nedc_h", "nedc_l"):
        values = document.get(name)
        if not values:
            continue
        phase_intervals = values.get("phase_intervals_g_km") or {}
        phases = "  ".join(
            f"{phase} {value:.2f}" + (f" [{bounds[0]:.2f}-{bounds[1]:.2f}]" if (bounds := phase_intervals.get(phase)) else "")
            for phase, value in values["phases_g_km"].items()
        )
        declared = values.get("declared_g_km")
        deviation = document["deviation_pct"].get(name)
        interval = values.get("interval_g_km")
        lines.append(
            f"  {name.upper().replace('_', '-')}: predicted {values['co2_g_km']:.2f} g/km ({phases})"
            + (f", 95 % interval {interval[0]:.2f}-{interval[1]:.2f}" if interval else "")
            + (f"  declared {declared:.2f}  deviation {deviation:+.2f} %" if declared is not None else "")
        )
    for name in ("wltp_h", "wltp_l", "wltp_m"):
        values = document.get(name)
        if values:
            measured = values.get("measured_g_km")
            lines.append(
                f"  {name.upper().replace('_', '-')} self-check: simulated {values['co2_g_km']:.2f} g/km"
                + (
                    f" vs bags {measured:.2f} ({values['self_check_deviation_pct']:+.2f} %)"
                    if measured
                    else ""
                )
            )
    failures = document.get("failures") or []
    lines.append(
        f"  quality failures: {len(failures)}" + ("" if failures else " (all fits within their limits)")
    )
    lines += [f"    x {failure}" for failure in failures]
    warnings = document.get("warnings") or []
    if warnings:
        lines.append(f"  warnings: {len(warnings)}")
        lines += [f"    ! {warning['message']}" for warning in warnings]
    return lines
