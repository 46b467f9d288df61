"""Samples no vehicle can produce: errors naming the cycle, the column, the time and the value.

A single impossible sample (an OBD glitch of 90 000 rpm, a velocity jump, a coolant reading of
−270 °C) passes every check of the signal as a whole and then moves the prediction by tens of per
cent; the person who uploaded it must hear of it first. Each limit is a physical bound with a margin,
so that no real measurement comes near it (the highest ratio to its limit in the demo, the 8 dev
cases and the 4 JRC demos is given with each):

* engine speed: at most ``ENGINE_SPEED_MARGIN`` times the last speed of the full-load curve (the T1
  map, or the normalised curve, which ends at 1.2 × the rated speed). A T1 map reaches at least the
  rated speed, and fuel cut-off lies some 10–25 % above it (highest seen: 0.77 of the limit's base);
* velocity (dyno and OBD): a change of at most 1 g over one second, 35.3 km/h: tyre grip (a friction
  coefficient of about 1) bounds both braking and accelerating (highest seen: 7.6 km/h);
* coolant temperature: −40…150 °C, the range of an engine that starts and runs (below, the engine
  cannot be tested; above, the coolant boils even pressurised);
* alternator current: at most ``ALTERNATOR_CURRENT_MARGIN`` times its nominal power over its nominal
  voltage. A cold alternator delivers up to about a third more than its rating, and the declared
  voltage may be the battery's 12 V rather than the 14 V of the charging alternator (highest seen:
  1.40 times, JRC demo-2);
* battery current: at most ``BATTERY_CURRENT_A_PER_AH`` amperes per ampere-hour of the declared
  capacity either way. Cranking draws the most a starter battery gives, and its cold-cranking rating
  is at most about 10 A per Ah (a 70 Ah battery: 640–760 A); charging is far less, bounded by the
  alternator (highest seen: 3.5 A per Ah, dev case 003 cranking).

The sign conventions (alternator negative while delivering, battery positive while charging) are
checked as a whole by ``quality._check_currents``; here only the magnitude counts.
"""

from __future__ import annotations

import numpy as np

from app.inputs.rules import Findings, ignition_type
from app.inputs.schema import CaseInput, WltpTest
from simcore.engine import full_load_curve

ENGINE_SPEED_MARGIN = 1.3
MAX_VELOCITY_STEP_KMH_PER_S = 9.80665 * 3.6
COOLANT_RANGE_C = (-40.0, 150.0)
KELVIN_MEDIAN_C = 200.0
"""A coolant series with a median above this is in kelvin: the unit check names it, not each sample."""
ALTERNATOR_CURRENT_MARGIN = 1.5
BATTERY_CURRENT_A_PER_AH = 10.0


def check_plausibility(case: CaseInput, cycle: str, key: str, test: WltpTest, findings: Findings) -> None:
    """Every sample of ``test``'s signals within its physical bound (``test`` has passed the series
    rules: 1 Hz, finite, one length)."""
    series = test.series
    engine = case.engine
    curve_speeds, _ = full_load_curve(
        ignition_type(case), engine.max_power_kw, engine.speed_at_max_power_rpm,
        tuple(engine.full_load_speeds_rpm), tuple(engine.full_load_powers_kw),
    )  # fmt: skip
    speed_limit = ENGINE_SPEED_MARGIN * float(curve_speeds[-1])
    source = "its T1 map" if engine.full_load_speeds_rpm else "the normalised full-load curve"
    bound = _Bound(cycle, key, series.times_s, findings)
    bound.above(
        "engine_speed_rpm", series.engine_speed_rpm, speed_limit, "rpm", "engine_speed_limit",
        f"above {ENGINE_SPEED_MARGIN:g} × the last speed of {source} ({curve_speeds[-1]:g} rpm): no engine turns "
        "that fast",
    )  # fmt: skip
    for name in ("velocity_kmh", "obd_velocity_kmh"):
        velocity = getattr(series, name)
        if velocity is not None:
            bound.step(name, velocity, MAX_VELOCITY_STEP_KMH_PER_S)
    coolant = series.coolant_temperature_c
    if np.median(coolant) <= KELVIN_MEDIAN_C:
        low, high = COOLANT_RANGE_C
        bound.outside("coolant_temperature_c", coolant, low, high, "°C", "coolant_range",
                      f"outside {low:g}…{high:g} °C, where an engine starts and its coolant stays liquid")
    electrics = case.electrics
    if series.alternator_current_a is not None:
        voltage = electrics.alternator_nominal_voltage_v or electrics.service_battery_nominal_voltage_v
        nominal_a = electrics.alternator_nominal_power_kw * 1000.0 / voltage
        bound.above(
            "alternator_current_a", np.abs(series.alternator_current_a), ALTERNATOR_CURRENT_MARGIN * nominal_a, "A",
            "alternator_current_limit",
            f"beyond {ALTERNATOR_CURRENT_MARGIN:g} × the {nominal_a:.0f} A of the alternator's nominal "
            f"{electrics.alternator_nominal_power_kw:g} kW at {voltage:g} V",
            signed=series.alternator_current_a,
        )  # fmt: skip
    if series.battery_current_a is not None:
        capacity = electrics.service_battery_capacity_ah
        bound.above(
            "battery_current_a", np.abs(series.battery_current_a), BATTERY_CURRENT_A_PER_AH * capacity, "A",
            "battery_current_limit",
            f"beyond {BATTERY_CURRENT_A_PER_AH:g} A per Ah of the {capacity:g} Ah battery, more than it gives "
            "even cranking the engine",
            signed=series.battery_current_a,
        )  # fmt: skip


class _Bound:
    """Reports the first sample of a series beyond its bound, with its time, and how many are."""

    def __init__(self, cycle: str, key: str, times_s: np.ndarray, findings: Findings):
        self.cycle, self.key, self.times_s, self.findings = cycle, key, times_s, findings

    def _report(self, name: str, offending: np.ndarray, value: float, unit: str, rule: str, why: str) -> None:
        index = int(offending[0])
        self.findings.error(
            f"{self.key}.series.{name}", value, rule,
            f"{value:g} {unit} at {self.times_s[index]:g} s is {why} ({offending.size} such "
            f"sample{'s' if offending.size > 1 else ''}).",
            index,
        )  # fmt: skip

    def above(self, name: str, magnitudes: np.ndarray, limit: float, unit: str, rule: str, why: str,
              signed: np.ndarray | None = None) -> None:
        offending = np.flatnonzero(magnitudes > limit)
        if offending.size:
            shown = signed if signed is not None else magnitudes
            self._report(name, offending, shown[offending[0]].item(), unit, rule, why)

    def outside(self, name: str, values: np.ndarray, low: float, high: float, unit: str, rule: str,
                why: str) -> None:
        offending = np.flatnonzero((values < low) | (values > high))
        if offending.size:
            self._report(name, offending, values[offending[0]].item(), unit, rule, why)

    def step(self, name: str, velocity: np.ndarray, limit_kmh_per_s: float) -> None:
        """A change of more than ``limit_kmh_per_s`` from one second to the next (1 Hz series)."""
        steps = np.diff(velocity)
        offending = np.flatnonzero(np.abs(steps) > limit_kmh_per_s) + 1
        if offending.size:
            index = offending[0]
            self._report(
                name, offending, velocity[index].item(), "km/h", "velocity_step",
                f"{steps[index - 1]:+.1f} km/h from the second before: more than the {limit_kmh_per_s:.1f} km/h "
                "a car can gain or lose in one second (1 g)",
            )  # fmt: skip
