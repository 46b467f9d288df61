"""Automatic gear shifting: velocity-limit models calibrated on the WLTP.

* CMV (corrected matrix velocity): per gear an up-shift and a down-shift velocity [km/h].
* GSPV (gear shifting power-velocity): the same limits moving with the wheel power,
  v_limit(P) = v0 + s·P, so that the box holds a gear longer under load.

Prediction walks the trace once (the shift decision depends on the current gear: hysteresis) and
applies the paper's corrections: a gear is only allowed where the engine turns at least at its minimum
driving speed and its full-load power covers the demand; at standstill the box is in first.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

# Near the NEDC's constant speeds the limits are moved so that a steady cruise does not hunt between gears.
_NEDC_CRUISE_SPEEDS_UP_KMH = (15.0, 32.0, 50.0, 70.0)
_NEDC_CRUISE_SPEEDS_DOWN_KMH = (35.0, 50.0)


@dataclass(frozen=True)
class ShiftLimits:
    """Limits per gear: ``up_kmh[g-1]`` to leave gear g upwards, ``down_kmh[g-1]`` to leave it downwards.

    ``up_kmh`` has no meaning for the top gear and ``down_kmh`` none for first (set to inf / 0).
    """

    kind: str  # "CMV" | "GSPV"
    up_kmh: tuple[float, ...]
    down_kmh: tuple[float, ...]
    slope_kmh_per_kw: float = 0.0

    @property
    def n_gears(self) -> int:
        return len(self.up_kmh)


def nedc_corrected(limits: ShiftLimits) -> ShiftLimits:
    """Limits moved off the NEDC cruise speeds (−0.5 km/h up-shift within 3.5 km/h, −1 km/h down-shift)."""
    up = tuple(
        u - 0.5 if any(abs(u - s) <= 3.5 for s in _NEDC_CRUISE_SPEEDS_UP_KMH) else u for u in limits.up_kmh
    )
    down = tuple(
        d - 1.0 if any(abs(d - s) <= 3.5 for s in _NEDC_CRUISE_SPEEDS_DOWN_KMH) else d for d in limits.down_kmh
    )
    return replace(limits, up_kmh=up, down_kmh=down)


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
    available = np.interp(speeds, full_load_speeds_rpm, full_load_powers_kw)
    ok = (speeds >= min_driving_speed_rpm) & (available >= np.asarray(power_kw, dtype=float)[:, None])
    ok[:, 0] = False
    ok[:, 1] = True
    return ok


def predict_gears(
    limits: ShiftLimits, velocity_kmh: np.ndarray, wheel_power_kw: np.ndarray, feasible: np.ndarray
) -> np.ndarray:
    """Gear per second [int, 1..G] for a speed trace."""
    # Index by the 1-based gear number: position 0 is never read.
    up = np.insert(np.asarray(limits.up_kmh, dtype=float), 0, np.inf)
    down = np.insert(np.asarray(limits.down_kmh, dtype=float), 0, -np.inf)
    shift_offset = limits.slope_kmh_per_kw * np.maximum(np.asarray(wheel_power_kw, dtype=float), 0.0)
    top = limits.n_gears
    velocity = np.asarray(velocity_kmh, dtype=float).tolist()
    offset = shift_offset.tolist()
    up_list, down_list = up.tolist(), down.tolist()
    feasible_rows = feasible.tolist()
    gears = [1] * len(velocity)
    gear = 1
    for i, v in enumerate(velocity):
        if v <= 0.0:
            gear = 1
        else:
            row = feasible_rows[i]
            o = offset[i]
            while gear < top and v > up_list[gear] + o and row[gear + 1]:
                gear += 1
            while gear > 1 and (v < down_list[gear] + o or not row[gear]):
                gear -= 1
        gears[i] = gear
    return np.asarray(gears, dtype=int)


def _best_threshold(values: np.ndarray, exceeds: np.ndarray) -> float | None:
    """Threshold with the fewest misclassified samples for the rule ``value > threshold ⇔ exceeds``.

    A decision stump: every midpoint between sorted neighbours is a candidate, errors are counted with
    cumulative sums. None without samples of both classes.
    """
    if values.size == 0 or exceeds.all() or not exceeds.any():
        return None
    order = np.argsort(values, kind="stable")
    x, y = values[order], exceeds[order]
    # errors(k) with the threshold just above x[k-1]: exceeding samples at or below + holding ones above.
    exceeding_below = np.concatenate(([0], np.cumsum(y)))
    holding_above = np.concatenate(([0], np.cumsum((~y)[::-1])))[::-1]
    errors = exceeding_below + holding_above
    k = int(np.argmin(errors[1:-1])) + 1 if x.size > 1 else 1
    return float(0.5 * (x[k - 1] + x[min(k, x.size - 1)]))


def _misclassified(values: np.ndarray, exceeds: np.ndarray, threshold: float | None) -> int:
    if threshold is None:
        return 0
    return int(np.sum((values > threshold) != exceeds))


SLOPE_GRID_KMH_PER_KW = np.linspace(0.0, 1.5, 16)


def fit_limits(
    gears: np.ndarray,
    velocity_kmh: np.ndarray,
    wheel_power_kw: np.ndarray,
    n_gears: int,
    kind: str,
    feasible: np.ndarray | None = None,
) -> ShiftLimits:
    """Limits that reproduce the gears observed on a WLTP test second by second.

    Every second the box starts in the previous second's gear g: it shifts up when the (power-corrected)
    velocity exceeds the up-shift limit of g and the next gear is feasible, and down when it falls below
    the down-shift limit. Each limit is the threshold that misclassifies the fewest of those seconds
    (a decision stump on held vs left). CMV uses the velocity itself; GSPV the velocity minus s · P⁺,
    with the slope s [km/h per kW] chosen on a grid by the total number of misclassified seconds.
    Gears never left upwards get a limit proportional to their position.
    """
    g = np.asarray(gears, dtype=int)
    velocity = np.asarray(velocity_kmh, dtype=float)
    power = np.maximum(np.asarray(wheel_power_kw, dtype=float), 0.0)
    if feasible is None:
        feasible = np.ones((g.size, n_gears + 1), dtype=bool)
    previous, current = g[:-1], g[1:]
    decided = (previous > 0) & (current > 0) & (velocity[1:] > 0.0)
    v_now, p_now, rows = velocity[1:], power[1:], np.arange(1, g.size)
    slopes = SLOPE_GRID_KMH_PER_KW if kind == "GSPV" else np.zeros(1)
    best: tuple[int, float, list, list] | None = None
    for slope in slopes:
        adjusted = v_now - slope * p_now
        up: list[float | None] = []
        down: list[float | None] = []
        errors = 0
        for gear in range(1, n_gears + 1):
            in_gear = decided & (previous == gear)
            up_case = in_gear & (gear < n_gears) & feasible[rows, min(gear + 1, n_gears)]
            threshold = _best_threshold(adjusted[up_case], current[up_case] > gear)
            errors += _misclassified(adjusted[up_case], current[up_case] > gear, threshold)
            up.append(threshold)
            down_case = in_gear & (gear > 1) & (current <= gear) & feasible[rows, gear]
            # Held means at or above the limit: the stump's "exceeds" class is the held one.
            threshold = _best_threshold(adjusted[down_case], current[down_case] == gear)
            errors += _misclassified(adjusted[down_case], current[down_case] == gear, threshold)
            down.append(threshold)
        if best is None or errors < best[0]:
            best = (errors, float(slope), up, down)
    assert best is not None
    _, slope, up_found, down_found = best
    default_up = np.linspace(15.0, 15.0 * n_gears, n_gears)
    up_limits = np.array([u if u is not None else np.nan for u in up_found])
    up_limits = np.maximum.accumulate(np.where(np.isfinite(up_limits), up_limits, default_up))
    up_limits[-1] = np.inf
    down_limits = np.array([d if d is not None else np.nan for d in down_found])
    down_limits = np.where(np.isfinite(down_limits), down_limits, np.concatenate(([0.0], up_limits[:-1] * 0.75)))
    down_limits[0] = 0.0
    # A down-shift limit must sit below the up-shift limit of the gear beneath, or the box oscillates.
    down_limits[1:] = np.minimum(down_limits[1:], up_limits[:-1] - 0.5)
    return ShiftLimits(kind, tuple(float(u) for u in up_limits), tuple(float(d) for d in down_limits), slope)
