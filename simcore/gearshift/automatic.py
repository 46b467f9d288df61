"""Automatic gear shifting: velocity-limit models calibrated on the WLTP.

* CMV (corrected matrix velocity): per gear an up-shift and a down-shift velocity [km/h].
* GSPV (gear shifting power-velocity): the same limits moving with the wheel power,
  v_limit(P) = v0 + s·P per gear and direction, so that the box holds a gear longer under load.

The official tool also offers cold/hot variants (one set of limits for the first 300 s); they are not used:
on the WLTP the first 300 s are the stop-and-go low phase, so a separate set of limits there fits the driving
pattern in sample (halving the engine-speed error of an official demo vehicle's WLTP) without carrying over to
the NEDC, whose first urban cycles that same vehicle drives exactly like its later ones.

Prediction walks the trace once (the shift decision depends on the current gear: hysteresis) and
applies the paper's corrections: a gear is only allowed where the engine turns at least at its minimum
driving speed and its full-load power covers the demand; at standstill the box is in first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simcore.calibrate.stumps import best_threshold, best_thresholds
from simcore.engine import full_load_power_kw

# Near the NEDC's constant speeds the limits are moved so that a steady cruise runs in the higher gear.
_NEDC_CRUISE_SPEEDS_UP_KMH = (15.0, 32.0, 50.0, 70.0)
_NEDC_CRUISE_SPEEDS_DOWN_KMH = (35.0, 50.0)
NEDC_CRUISE_WINDOW_KMH = 3.5


@dataclass(frozen=True)
class ShiftLimits:
    """Limits per gear: ``up_kmh[g-1]`` to leave gear g upwards, ``down_kmh[g-1]`` to leave it downwards.

    ``up_kmh`` has no meaning for the top gear and ``down_kmh`` none for first (set to inf / 0). The
    slopes [km/h per kW of positive wheel power] move each limit with the load (GSPV); empty = 0 (CMV).
    A box that holds each gear it engages for a few seconds (``min_time_in_gear_s`` > 1) shifts once per
    decision; with 1 it may pass several gears in one second.
    """

    kind: str  # "CMV" | "GSPV"
    up_kmh: tuple[float, ...]
    down_kmh: tuple[float, ...]
    up_slope_kmh_per_kw: tuple[float, ...] = ()
    down_slope_kmh_per_kw: tuple[float, ...] = ()
    min_time_in_gear_s: int = 1  # a gear engaged is held at least this long [s]

    def slopes(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-gear (up, down) slopes, zeros where none are set."""
        n = len(self.up_kmh)
        up = np.asarray(self.up_slope_kmh_per_kw or (0.0,) * n, dtype=float)
        down = np.asarray(self.down_slope_kmh_per_kw or (0.0,) * n, dtype=float)
        return up, down

    @property
    def n_gears(self) -> int:
        return len(self.up_kmh)


def _below_cruise(limit_kmh: float, cruise_speeds_kmh: tuple[float, ...], margin_kmh: float) -> float:
    """The NEDC correction of one limit (``predict_gears``)."""
    for cruise in cruise_speeds_kmh:
        if cruise <= limit_kmh <= cruise + NEDC_CRUISE_WINDOW_KMH:
            return cruise - margin_kmh
    return limit_kmh


def feasible_gears(
    velocity_kmh: np.ndarray,
    power_kw: np.ndarray,
    svr: np.ndarray,
    min_driving_speed_rpm: float,
    full_load_speeds_rpm: np.ndarray,
    full_load_powers_kw: np.ndarray,
) -> np.ndarray:
    """(n, G+1) bool: where gear g can be used (engine fast enough, full-load power sufficient). Gear 1 always."""
    speeds = np.asarray(velocity_kmh, dtype=float)[:, None] * svr[None, :]
    available = full_load_power_kw(speeds, (full_load_speeds_rpm, full_load_powers_kw))
    ok = (speeds >= min_driving_speed_rpm) & (available >= np.asarray(power_kw, dtype=float)[:, None])
    ok[:, 0] = False
    ok[:, 1] = True
    return ok


def seconds_in_gear(gears: np.ndarray) -> np.ndarray:
    """For each second, how long [s] its gear has been engaged, counting that second (1 on a change)."""
    g = np.asarray(gears, dtype=int)
    index = np.arange(g.size)
    starts = np.where(np.concatenate(([True], np.diff(g) != 0)), index, 0)
    return index - np.maximum.accumulate(starts) + 1


def predict_gears(
    limits: ShiftLimits,
    velocity_kmh: np.ndarray,
    wheel_power_kw: np.ndarray,
    feasible: np.ndarray,
    nedc_cruise_correction: bool = False,
) -> np.ndarray:
    """Gear per second [int, 1..G] for a speed trace at 1 Hz from t = 0.

    ``nedc_cruise_correction`` (the NEDC of a box declared to use a higher gear at constant speed,
    ``fuel_saving_at_strategy``) moves each second's limit, at that second's power, below a cruise speed it
    lies just above, so that a steady cruise runs in the higher gear: an up-shift limit within 3.5 km/h above
    15, 32, 50 or 70 km/h counts as 0.5 km/h below that speed (the box shifts up as the car reaches the cruise
    instead of holding the lower gear all along it), a down-shift limit within 3.5 km/h above 35 or 50 km/h as
    1 km/h below it (the deceleration to the cruise does not shift down). On a load-dependent (GSPV) limit the
    correction acts on the limit at the cruise's power: on the intercept alone it would depend on the slope
    whether a cruise lies in the window.
    """
    return _walk_gears(limits, velocity_kmh, wheel_power_kw, feasible, nedc_cruise_correction)


def _walk_gears(limits: ShiftLimits, velocity_kmh, wheel_power_kw, feasible, nedc_cruise_correction: bool) -> np.ndarray:
    """The shift decisions second by second (the state is the current gear: hysteresis)."""
    # Index by the 1-based gear number: position 0 is never read.
    up = [np.inf, *map(float, limits.up_kmh)]
    down = [-np.inf, *map(float, limits.down_kmh)]
    up_slope, down_slope = ([0.0, *x.tolist()] for x in limits.slopes())
    top = limits.n_gears
    velocity = np.asarray(velocity_kmh, dtype=float).tolist()
    power = np.maximum(np.asarray(wheel_power_kw, dtype=float), 0.0).tolist()
    # Each second's feasible gears as the bits of one integer: building a list per second took a quarter
    # of a NEDC's walk (0.13 of 0.51 ms).
    feasible = np.asarray(feasible)
    feasible_bits = (feasible @ (1 << np.arange(feasible.shape[1]))).tolist()
    bit = [1 << g for g in range(top + 2)]
    dwell = limits.min_time_in_gear_s
    # One shift per decision where the box holds its gears: the gear just engaged is then held.
    steps = top if dwell <= 1 else 1
    gears = [1] * len(velocity)
    gear = 1
    held_s = dwell
    for i, v in enumerate(velocity):
        engaged = gear
        if v <= 0.0:
            gear = 1
        else:
            allowed = feasible_bits[i]
            p = power[i]
            free = held_s >= dwell
            shifted = 0
            while free and shifted < steps and gear < top and allowed & bit[gear + 1]:
                limit = up[gear] + up_slope[gear] * p
                if nedc_cruise_correction:
                    limit = _below_cruise(limit, _NEDC_CRUISE_SPEEDS_UP_KMH, 0.5)
                if v <= limit:
                    break
                gear += 1
                shifted += 1
            # A gear the engine can no longer drive is left at once, held or not.
            while gear > 1:
                if not allowed & bit[gear]:
                    gear -= 1
                    continue
                if not free:
                    break
                limit = down[gear] + down_slope[gear] * p
                if nedc_cruise_correction:
                    limit = _below_cruise(limit, _NEDC_CRUISE_SPEEDS_DOWN_KMH, 1.0)
                if v >= limit:
                    break
                gear -= 1
        held_s = held_s + 1 if gear == engaged else 1
        gears[i] = gear
    return np.asarray(gears, dtype=int)


def _discriminant_slope(velocity: np.ndarray, power: np.ndarray, exceeds: np.ndarray) -> float | None:
    """Power slope s [km/h per kW] of the linear discriminant between held and left seconds.

    Fisher's direction w = Σ⁻¹ (μ_left − μ_held) in (velocity, power) gives the boundary
    v = v0 + s·P with s = −w_P / w_v. None when a class has fewer than 3 samples or the direction does
    not rise with velocity.
    """
    if exceeds.sum() < 3 or (~exceeds).sum() < 3:
        return None
    features = np.column_stack([velocity, power])
    a, b = features[exceeds], features[~exceeds]
    pooled = np.cov(a, rowvar=False) * (len(a) - 1) + np.cov(b, rowvar=False) * (len(b) - 1)
    pooled = pooled / (len(a) + len(b) - 2) + 1e-6 * np.eye(2)
    w_v, w_p = np.linalg.solve(pooled, a.mean(axis=0) - b.mean(axis=0))
    if w_v <= 1e-9:
        return None
    return float(max(-w_p / w_v, 0.0))


SLOPE_GRID_KMH_PER_KW = np.linspace(0.0, 1.5, 31)


def _gspv_boundaries(
    velocity: np.ndarray, power: np.ndarray, exceeds: np.ndarray, weights: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray] | None:
    """(v0, s) of every boundary v = v0 + s·P with the fewest misclassified seconds (each counted with its
    weight): several where the seconds do not tell the slopes apart (``fit_limits`` chooses among them).

    A fixed grid of slopes and a finer one around the discriminant's slope are tried, each with its best
    intercept (a stump on v − s·P): the discriminant alone is imprecise where the data are separable.
    """
    slope = _discriminant_slope(velocity, power, exceeds)
    if slope is None:
        return None
    candidates = np.unique(np.concatenate((SLOPE_GRID_KMH_PER_KW, slope * np.linspace(0.5, 1.5, 21))))
    thresholds, misclassified = best_thresholds(velocity[None, :] - candidates[:, None] * power[None, :], exceeds, weights)
    best = np.isclose(misclassified, misclassified.min(), rtol=1e-9, atol=0.0)
    return thresholds[best], candidates[best]


def _choose_among_equals(found: list) -> None:
    """Sets each gear's limit and slope from its equally good boundaries (``_gspv_boundaries``): the slope
    nearest the median of the slopes the other gears' seconds decide alone.

    Where a gear's seconds leave the slope open they come from one kind of driving: first gear is left in
    the WLTP's launches only, at high power, so any slope separates them equally well and the lowest one
    would keep the box in first at a light cruise the WLTP never shows in first (the NEDC's 15 km/h). The box's
    other gears tell how its limits move with the load.
    """
    decided = [slopes[0] for _, _, slopes, _, _ in found if slopes.size == 1]
    reference = float(np.median(decided)) if decided else 0.0
    for gear, thresholds, slopes, limits, gear_slopes in found:
        k = int(np.argmin(np.abs(slopes - reference)))
        limits[gear - 1], gear_slopes[gear - 1] = thresholds[k], slopes[k]


def fit_limits(
    gears: np.ndarray,
    velocity_kmh: np.ndarray,
    wheel_power_kw: np.ndarray,
    n_gears: int,
    kind: str,
    feasible: np.ndarray | None = None,
    min_time_in_gear_s: int = 1,
    weights: np.ndarray | None = None,
) -> ShiftLimits:
    """Limits that reproduce the gears observed on a WLTP test second by second.

    Every second the box starts in the previous second's gear g: it shifts up when the velocity exceeds
    the up-shift limit of g and the next gear is feasible, and down when it falls below the down-shift
    limit. CMV: each limit is the velocity threshold that misclassifies the fewest of those seconds (a
    decision stump on held vs left). GSPV: each limit is a linear boundary in (velocity, wheel power), a
    per-gear intercept and power slope, with the fewest misclassified seconds. Gears never left upwards get a limit
    proportional to their position. A second the box held its gear because it had just engaged it
    (``min_time_in_gear_s``) says nothing of the limits and is left out: beyond them the box would otherwise seem
    to hold each gear a few km/h longer than it does. ``weights`` counts each second of the trace with its weight
    among the misclassified (``simcore.calibrate.shifting.operating_weights``); a limit whose seconds all weigh
    nothing, or None, counts every second once.
    """
    g = np.asarray(gears, dtype=int)
    velocity = np.asarray(velocity_kmh, dtype=float)
    power = np.maximum(np.asarray(wheel_power_kw, dtype=float), 0.0)
    if feasible is None:
        feasible = np.ones((g.size, n_gears + 1), dtype=bool)
    previous, current = g[:-1], g[1:]
    locked = (seconds_in_gear(g)[:-1] < min_time_in_gear_s) & (current == previous)
    decided = (previous > 0) & (current > 0) & (velocity[1:] > 0.0) & ~locked
    v_now, p_now, rows = velocity[1:], power[1:], np.arange(1, g.size)
    up = np.full(n_gears, np.nan)
    down = np.full(n_gears, np.nan)
    up_slope = np.zeros(n_gears)
    down_slope = np.zeros(n_gears)
    boundaries_by_direction: tuple[list, list] = ([], [])
    for gear in range(1, n_gears + 1):
        in_gear = decided & (previous == gear)
        cases = (
            (in_gear & (gear < n_gears) & feasible[rows, min(gear + 1, n_gears)], current > gear, up, up_slope),
            # Held means at or above the down-shift limit: the "exceeds" class is the held one.
            (in_gear & (gear > 1) & (current <= gear) & feasible[rows, gear], current == gear, down, down_slope),
        )
        for found, (mask, exceeds, limits, slopes) in zip(boundaries_by_direction, cases, strict=True):
            w_now = None if weights is None else np.asarray(weights, dtype=float)[1:][mask]
            if w_now is not None and not w_now.sum() > 0.0:
                w_now = None
            boundaries = _gspv_boundaries(v_now[mask], p_now[mask], exceeds[mask], w_now) if kind.startswith("GSPV") else None
            if boundaries is not None:
                found.append((gear, *boundaries, limits, slopes))
            else:
                threshold = best_threshold(v_now[mask], exceeds[mask], w_now)
                limits[gear - 1] = threshold if threshold is not None else np.nan
    for found in boundaries_by_direction:
        _choose_among_equals(found)
    default_up = np.linspace(15.0, 15.0 * n_gears, n_gears)
    up = np.maximum.accumulate(np.where(np.isfinite(up), up, default_up))
    up[-1] = np.inf
    down = np.where(np.isfinite(down), down, np.concatenate(([0.0], up[:-1] * 0.75)))
    down[0] = 0.0
    # A down-shift limit must sit below the up-shift limit of the gear beneath, or the box oscillates.
    down[1:] = np.minimum(down[1:], up[:-1] - 0.5)
    slopes = {} if not kind.startswith("GSPV") else {
        "up_slope_kmh_per_kw": tuple(float(x) for x in up_slope),
        "down_slope_kmh_per_kw": tuple(float(x) for x in down_slope),
    }
    return ShiftLimits(kind, tuple(float(u) for u in up), tuple(float(d) for d in down), **slopes,
                       min_time_in_gear_s=min_time_in_gear_s)
