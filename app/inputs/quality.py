"""Data-quality checks on the measured WLTP tests, beyond the official tool's rules.

The worst in-use correlation errors (> 10 %) trace back to input problems such as a wrong time
alignment, so each WLTP test is checked for:

* a **time shift** of the OBD velocity against the dyno velocity (normalised cross-correlation over
  ±``MAX_SHIFT_S``) and of the engine speed against the dyno velocity. For the engine speed a plain
  cross-correlation is biased by the physics (engine speed leads velocity during accelerations: on the
  synthetic dev cases its peak sits at −4 s with perfectly aligned data), so the shift is the lag at
  which the engine-speed-to-velocity ratio is most nearly piecewise constant (gears): the mean
  absolute step of log(n/v), capped per step so that gear changes weigh the same at every lag;
* series that look like **wrong units**: coolant in kelvin, velocity in m/s or mph (distance against
  the theoretical WLTC), engine speed not in rpm, and currents with the wrong sign (the CO2MPAS rule:
  the alternator current, negative while charging, has an outlier-robust mean ≤ 1 A; the battery
  current, positive while charging, moves against it);
* **flat or stuck** signals: no variation at all, or a value frozen while the vehicle drives;
* **bag CO2 inconsistent with the fuel and the distance**: phase distances against the theoretical
  WLTC, the combined value against the distance-weighted bags, and the CO2 implied by the declared
  fuel consumption (density and carbon content of the fuel) against the bags.

Each finding is a warning with its number, or an error where the run cannot be trusted. Before them,
every sample of the signals is checked against its physical bound (``plausibility``).
"""

from __future__ import annotations

import functools

import numpy as np

from app.inputs.excel import CYCLE_KEYS
from app.inputs.plausibility import KELVIN_MEDIAN_C, check_plausibility
from app.inputs.rules import Findings, expected_wltc_class
from app.inputs.schema import CaseInput, WltpBagCo2, WltpTest
from simcore import cycles
from simcore.fuels import fuel_properties

MAX_SHIFT_S = 15
SHIFT_WARNING_S = 1
SHIFT_ERROR_S = 3
MOVING_KMH = 15.0
MIN_SHIFT_SAMPLES = 200
RATIO_STEP_CAP = 0.05
"""Cap of |Δ log(n/v)| per second: larger steps are gear changes, counted once whatever their size."""

# A signal whose whole range is below this is flat: missing or stuck (its unit: km/h, rpm, °C).
FLAT_RANGE = {"velocity_kmh": 1.0, "obd_velocity_kmh": 1.0, "engine_speed_rpm": 50.0, "coolant_temperature_c": 0.5}
ALTERNATOR_MAX_MEAN_A = 1.0
CURRENT_CORRELATION_LIMIT = 0.3
STUCK_ENGINE_SPEED_S = 30
STUCK_VELOCITY_CHANGE_KMH = 5.0
DISTANCE_WARNING = 0.05
COMBINED_WARNING = 0.02
FUEL_WARNING = 0.05
FUEL_ERROR = 0.25
MPS_TO_KMH = 3.6
MPH_TO_KMH = 1.609344


def check_quality(case: CaseInput, findings: Findings) -> None:
    """Run every data-quality check on every WLTP test of ``case``."""
    for cycle, test in case.wltp_tests().items():
        key = CYCLE_KEYS[cycle]
        wltc_class = expected_wltc_class(case, test)
        wltc = cycles.wltc(wltc_class)
        series = test.series
        if (
            series.times_s.size != wltc.times_s.size
            or not _all_finite(series)
            or not np.allclose(series.times_s, wltc.times_s)
        ):
            continue  # the series rules already reported why the signals cannot be compared
        check_plausibility(case, cycle, key, test, findings)
        theoretical_km = _wltc_phase_distances_km(wltc_class)
        _check_units(cycle, key, test, wltc, float(theoretical_km.sum()), findings)
        _check_time_shift(cycle, key, test, case.drivetrain.gearbox_type, findings)
        _check_flat(cycle, key, test, findings)
        _check_currents(cycle, key, test, findings)
        _check_bag_consistency(case, cycle, key, test, wltc, theoretical_km, findings)


def _all_finite(series) -> bool:
    return all(
        values is None or (values.size == series.times_s.size and np.isfinite(values).all())
        for values in (getattr(series, name) for name in type(series).model_fields)
    )


def velocity_shift_s(reference_kmh: np.ndarray, other_kmh: np.ndarray, max_shift_s: int = MAX_SHIFT_S) -> int:
    """Lag [s] maximising the normalised cross-correlation; > 0 when ``other`` lags ``reference``; 0 where either is
    flat (it correlates at no lag)."""
    reference = (reference_kmh - reference_kmh.mean()) / (reference_kmh.std() or 1.0)
    other = (other_kmh - other_kmh.mean()) / (other_kmh.std() or 1.0)
    if not (reference.any() and other.any()):
        return 0
    # only the lags within ±max_shift_s: sum over t of other[t + lag] · reference[t], zero outside
    padded = np.pad(other, max_shift_s)
    lags = np.arange(-max_shift_s, max_shift_s + 1)
    scores = np.correlate(padded, reference, mode="valid") / (reference.size - np.abs(lags))
    return int(lags[int(np.argmax(scores))])


def engine_speed_shift_s(velocity_kmh: np.ndarray, engine_speed_rpm: np.ndarray,
                         max_shift_s: int = MAX_SHIFT_S) -> int | None:
    """Lag [s] at which log(engine speed / velocity) is most nearly piecewise constant; > 0 when the
    engine speed lags the velocity. ``None`` when too few driving samples are available.

    The cost of a lag is the mean step of the log ratio between consecutive driving samples (steps
    capped at ``RATIO_STEP_CAP``, so that gear shifts count as one step): all lags at once, one row each."""
    size, lags = velocity_kmh.size, np.arange(-max_shift_s, max_shift_s + 1)
    padded_speed = np.pad(engine_speed_rpm.astype(float), max_shift_s)
    moving = velocity_kmh > MOVING_KMH
    # row k (one per lag) pairs velocity[t] with engine_speed[t + lag_k]; pairs outside the signals
    # are not driving
    turning = np.lib.stride_tricks.sliding_window_view(padded_speed > 0, size)
    driving = moving & turning
    counts = driving.sum(axis=1)
    if (counts < MIN_SHIFT_SAMPLES).any():
        return None
    log_speed = np.log(np.where(padded_speed > 0, padded_speed, 1.0))
    log_velocity = np.log(np.where(moving, velocity_kmh, 1.0))
    log_ratio = np.lib.stride_tricks.sliding_window_view(log_speed, size) - log_velocity
    # the driving samples of all rows one after another; the step from a row's last sample to the
    # next row's first is no step
    steps = np.minimum(np.abs(np.diff(log_ratio[driving])), RATIO_STEP_CAP)
    row_ends = np.cumsum(counts)
    steps[row_ends[:-1] - 1] = 0.0
    costs = np.add.reduceat(steps, row_ends - counts) / (counts - 1)
    return int(lags[int(np.argmin(costs))])


def _report_shift(findings: Findings, path: str, cycle: str, what: str, shift: int) -> None:
    if abs(shift) < SHIFT_WARNING_S:
        return
    lag = f"{shift:+d} s against the dyno velocity ({'lags' if shift > 0 else 'leads'})"
    synchronise = "synchronise the signals (e.g. with the CO2MPAS datasync tool)"
    if abs(shift) >= SHIFT_ERROR_S:
        findings.error(path, shift, "time_shift", f"a shift of {lag} makes the calibration untrustworthy (the limit "
                       f"is {SHIFT_ERROR_S - 1} s); {synchronise}.")
    else:
        findings.warn(path, "time_shift", f"{cycle}: {what} is shifted by {lag}; {synchronise}.", float(shift))


def _is_flat(series, name: str) -> bool:
    """Whether signal ``name`` of ``series`` varies less than its ``FLAT_RANGE`` (``_check_flat`` reports it)."""
    values = getattr(series, name)
    return values is not None and float(np.ptp(values)) < FLAT_RANGE[name]


def _check_time_shift(cycle: str, key: str, test: WltpTest, gearbox_type: str, findings: Findings) -> None:
    """The lag of the OBD velocity and of the engine speed behind the dyno velocity; a flat signal has none to
    estimate (its own error says it is flat)."""
    series = test.series
    if series.velocity_kmh is None or _is_flat(series, "velocity_kmh"):
        return
    if series.obd_velocity_kmh is not None and not _is_flat(series, "obd_velocity_kmh"):
        shift = velocity_shift_s(series.velocity_kmh, series.obd_velocity_kmh)
        _report_shift(findings, f"{key}.series.obd_velocity_kmh", cycle, "the OBD velocity", shift)
    if gearbox_type != "cvt" and not _is_flat(series, "engine_speed_rpm"):
        shift = engine_speed_shift_s(series.velocity_kmh, series.engine_speed_rpm)
        if shift is not None:
            _report_shift(findings, f"{key}.series.engine_speed_rpm", cycle, "the engine speed", shift)


def _check_units(cycle: str, key: str, test: WltpTest, wltc: cycles.Cycle, theoretical_km: float,
                 findings: Findings) -> None:
    """Coolant in kelvin, velocities in m/s or mph (their distance against ``theoretical_km``, the
    WLTC's), engine speed not in rpm."""
    series = test.series
    coolant = series.coolant_temperature_c
    median = float(np.median(coolant))
    if median > KELVIN_MEDIAN_C:
        findings.error(f"{key}.series.coolant_temperature_c", round(median, 1), "unit_kelvin",
                       f"a median of {median:.1f} looks like kelvin; give °C (subtract 273.15).")
    for name in ("velocity_kmh", "obd_velocity_kmh"):
        velocity = getattr(series, name)
        if velocity is None:
            continue
        ratio = np.trapezoid(velocity, series.times_s) / 3600.0 / theoretical_km
        path = f"{key}.series.{name}"
        distance = f"{ratio:.1%} of the {wltc.name} distance"
        if abs(ratio * MPS_TO_KMH - 1) < 0.1:
            findings.error(path, round(ratio * 100, 1), "unit_mps",
                           f"{distance} looks like m/s; give km/h (multiply by 3.6).")
        elif abs(ratio * MPH_TO_KMH - 1) < 0.05:
            findings.error(path, round(ratio * 100, 1), "unit_mph",
                           f"{distance} looks like mph; give km/h (multiply by 1.609).")
        elif abs(ratio - 1) > DISTANCE_WARNING:
            findings.warn(path, "distance", f"{cycle}: {name} gives a distance {ratio - 1:+.1%} off the "
                          f"{wltc.name} distance of {theoretical_km:.2f} km.", round((ratio - 1) * 100, 2))
    speed = series.engine_speed_rpm
    if speed.max() < 200:
        findings.error(f"{key}.series.engine_speed_rpm", float(speed.max()), "unit_rpm",
                       f"a highest value of {speed.max():g} is no engine speed in rpm.")


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the runs of ``True`` in ``mask``."""
    padded = np.concatenate(([False], mask, [False])).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def _check_flat(cycle: str, key: str, test: WltpTest, findings: Findings) -> None:
    series = test.series
    for name in FLAT_RANGE:
        if _is_flat(series, name):
            spread = float(np.ptp(getattr(series, name)))
            findings.error(f"{key}.series.{name}", spread, "flat_signal",
                           f"a range of {spread:g} is flat: the signal is missing or stuck.")
    coolant_rise = float(np.ptp(series.coolant_temperature_c))
    if FLAT_RANGE["coolant_temperature_c"] <= coolant_rise < 10.0:
        findings.warn(f"{key}.series.coolant_temperature_c", "flat_signal",
                      f"{cycle}: the coolant temperature changes by only {coolant_rise:.1f} °C over a cold-start "
                      "WLTP; is the sensor stuck?", coolant_rise)
    velocity = series.velocity_kmh if series.velocity_kmh is not None else series.obd_velocity_kmh
    if velocity is None:
        return
    # A frozen engine speed while driving: one value for STUCK_ENGINE_SPEED_S or more while the
    # velocity changes by more than STUCK_VELOCITY_CHANGE_KMH (a steady cruise may legitimately repeat).
    frozen = (velocity[1:] > MOVING_KMH) & (np.diff(series.engine_speed_rpm) == 0)
    stuck = [stop - start for start, stop in _runs(frozen)
             if stop - start >= STUCK_ENGINE_SPEED_S and np.ptp(velocity[start:stop + 1]) > STUCK_VELOCITY_CHANGE_KMH]
    if stuck:
        findings.warn(f"{key}.series.engine_speed_rpm", "stuck_signal",
                      f"{cycle}: the engine speed stays at one value for {max(stuck)} s while the velocity "
                      "changes; is the signal frozen?", float(max(stuck)))


def _robust_mean(values: np.ndarray) -> float:
    """Mean of the values between their 5th and 95th percentiles (linear interpolation, as
    ``np.percentile``), from one sort: the values inside are one slice of it."""
    ordered = np.sort(values)
    positions = np.array([0.05, 0.95]) * (ordered.size - 1)
    below = positions.astype(int)
    above = np.minimum(below + 1, ordered.size - 1)
    low, high = ordered[below] + (positions - below) * (ordered[above] - ordered[below])
    inside = ordered[np.searchsorted(ordered, low, "left"):np.searchsorted(ordered, high, "right")]
    return float(inside.mean()) if inside.size else float(values.mean())


def _check_currents(cycle: str, key: str, test: WltpTest, findings: Findings) -> None:
    series = test.series
    alternator, battery = series.alternator_current_a, series.battery_current_a
    alternator_sign = 1.0
    if alternator is not None:
        mean = _robust_mean(alternator)
        if mean > ALTERNATOR_MAX_MEAN_A:
            alternator_sign = -1.0
            findings.error(f"{key}.series.alternator_current_a", round(mean, 1), "current_sign",
                           f"a mean of {mean:+.1f} A probably has the wrong sign (negative = alternator "
                           "delivering).")
        if np.ptp(alternator) == 0:
            findings.warn(f"{key}.series.alternator_current_a", "flat_signal",
                          f"{cycle}: the alternator current is constant ({alternator[0]:g} A) throughout.")
    if alternator is not None and battery is not None and np.ptp(alternator) > 0 and np.ptp(battery) > 0:
        correlation = float(np.corrcoef(alternator_sign * alternator, battery)[0, 1])
        if correlation > CURRENT_CORRELATION_LIMIT:
            findings.error(f"{key}.series.battery_current_a", round(correlation, 2), "current_sign",
                           f"a correlation of {round(correlation, 2):+g} with the alternator current's magnitude "
                           "means it rises as that falls: it probably has the wrong sign (positive = charging).")


def combined_bag_co2_g_km(case: CaseInput, test: WltpTest) -> float | None:
    """The bag values combined with the distances driven in each phase [g/km] (``None`` without a
    velocity series or for a class-1 vehicle, whose WLTC has other phases)."""
    series = test.series
    velocity = series.velocity_kmh if series.velocity_kmh is not None else series.obd_velocity_kmh
    wltc = cycles.wltc(expected_wltc_class(case, test))
    if velocity is None or len(wltc.phase_names) != 4 or series.times_s.size != wltc.times_s.size:
        return None
    distances_km = cycles.phase_distances_km(series.times_s, velocity, wltc.phase_bounds_s)
    return _distance_weighted_g_km(test.bag_co2_g_km, distances_km)


def _distance_weighted_g_km(bags: WltpBagCo2, phase_distances_km: np.ndarray) -> float:
    values = np.array([bags.low, bags.medium, bags.high, bags.extra_high])
    return float((values * phase_distances_km).sum() / phase_distances_km.sum())


@functools.cache
def _wltc_phase_distances_km(wltc_class: str) -> np.ndarray:
    """The theoretical distance of each phase of a WLTC class [km]."""
    wltc = cycles.wltc(wltc_class)
    distances_km = cycles.phase_distances_km(wltc.times_s, wltc.velocity_kmh, wltc.phase_bounds_s)
    distances_km.flags.writeable = False
    return distances_km


def _check_bag_consistency(case: CaseInput, cycle: str, key: str, test: WltpTest, wltc: cycles.Cycle,
                           theoretical_km: np.ndarray, findings: Findings) -> None:
    series = test.series
    velocity = series.velocity_kmh if series.velocity_kmh is not None else series.obd_velocity_kmh
    if velocity is None or len(wltc.phase_names) != 4:
        return
    measured_km = cycles.phase_distances_km(series.times_s, velocity, wltc.phase_bounds_s)
    if not (measured_km > 0.0).all():
        return  # a trace that covers no distance in a phase is flat or cut short: its own error says so
    for phase, measured, theoretical in zip(wltc.phase_names, measured_km, theoretical_km, strict=True):
        deviation = measured / theoretical - 1
        if abs(deviation) > DISTANCE_WARNING:
            findings.warn(f"{key}.bag_co2_g_km.{phase}", "phase_distance",
                          f"{cycle}: the {phase} phase covers {measured:.2f} km, {deviation:+.1%} off the theoretical "
                          f"{theoretical:.2f} km; its bag g/km value may not fit the driven trace.",
                          round(deviation * 100, 2))
    combined = _distance_weighted_g_km(test.bag_co2_g_km, measured_km)
    targets = test.targets
    if targets.co2_emission_value_g_km is not None:
        deviation = targets.co2_emission_value_g_km / combined - 1
        if abs(deviation) > COMBINED_WARNING:
            findings.warn(f"{key}.targets.co2_emission_value_g_km", "combined_co2",
                          f"{cycle}: the combined CO2 {targets.co2_emission_value_g_km:g} g/km is {deviation:+.1%} off "
                          f"the distance-weighted bag values ({combined:.2f} g/km).", round(deviation * 100, 2))
    density = case.engineering.fuel_density_g_l if case.engineering is not None else None
    fuel = fuel_properties(case.fuel.fuel_type, case.fuel.lower_heating_value_kj_kg,
                           case.fuel.carbon_content_pct, density)
    if fuel.density_g_l is None:
        return
    consumptions = []
    if targets.fuel_consumption_l_100km is not None:
        consumptions.append(("targets.fuel_consumption_l_100km", "declared fuel consumption",
                             targets.fuel_consumption_l_100km))
    if targets.fuel_consumed_l is not None:
        consumptions.append(("targets.fuel_consumed_l", "fuel consumed (OBFCM)",
                             targets.fuel_consumed_l / measured_km.sum() * 100.0))
    for path, label, litres_100km in consumptions:
        co2_from_fuel = litres_100km * fuel.density_g_l / 100.0 * fuel.co2_per_fuel_g_per_g
        deviation = co2_from_fuel / combined - 1
        message = (f"{cycle}: the {label} ({litres_100km:.3f} l/100 km of {fuel.fuel_type} at "
                   f"{fuel.density_g_l:g} g/l) implies {co2_from_fuel:.1f} g CO2/km, {deviation:+.1%} off the bag "
                   f"values ({combined:.1f} g/km).")
        if abs(deviation) > FUEL_ERROR:
            findings.error(f"{key}.{path}", round(deviation * 100, 1), "bag_co2_fuel",
                           f"{litres_100km:.3f} l/100 km of {fuel.fuel_type} at {fuel.density_g_l:g} g/l implies "
                           f"{co2_from_fuel:.1f} g CO2/km, {deviation:+.1%} off the bag values ({combined:.1f} g/km): "
                           "the bag values or the fuel data are wrong.")
        elif abs(deviation) > FUEL_WARNING:
            findings.warn(f"{key}.{path}", "bag_co2_fuel", message, round(deviation * 100, 2))
