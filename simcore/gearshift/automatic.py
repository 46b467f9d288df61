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


def _shift_events(gears: np.ndarray, velocity_kmh: np.ndarray):
    """(from_gear, to_gear, velocity, index) of every gear change while moving."""
    g = np.asarray(gears, dtype=int)
    idx = np.flatnonzero((g[1:] != g[:-1]) & (g[1:] > 0) & (g[:-1] > 0) & (velocity_kmh[1:] > 0.0)) + 1
    return g[idx - 1], g[idx], np.asarray(velocity_kmh, dtype=float)[idx], idx


def _fill_monotonic(values: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    filled = np.where(np.isfinite(values), values, fallback)
    return np.maximum.accumulate(filled)


def fit_limits(
    gears: np.ndarray, velocity_kmh: np.ndarray, wheel_power_kw: np.ndarray, n_gears: int, kind: str
) -> ShiftLimits:
    """Limits from the shifts observed on a WLTP test.

    CMV: the median velocity of the up-shifts leaving each gear and of the down-shifts leaving it.
    GSPV: per-gear intercepts and one common power slope by least squares on the same events.
    Gears without observed shifts get limits proportional to their ratio position.
    """
    from_gear, to_gear, v_shift, idx = _shift_events(gears, velocity_kmh)
    power = np.maximum(np.asarray(wheel_power_kw, dtype=float)[idx], 0.0) if idx.size else np.zeros(0)
    upward = to_gear > from_gear
    slope = 0.0
    if kind == "GSPV" and idx.size >= 2 * n_gears:
        # v = v0[g] + slope·P: one column per (gear, direction) plus a common slope column.
        keys = np.where(upward, from_gear, n_gears + from_gear)
        columns = np.unique(keys)
        design = np.column_stack([(keys == k).astype(float) for k in columns] + [power])
        solution, *_ = np.linalg.lstsq(design, v_shift, rcond=None)
        slope = float(max(solution[-1], 0.0))
    v_adjusted = v_shift - slope * power
    up = np.full(n_gears, np.nan)
    down = np.full(n_gears, np.nan)
    for g in range(1, n_gears + 1):
        leaving_up = upward & (from_gear == g)
        leaving_down = ~upward & (from_gear == g)
        if leaving_up.any():
            up[g - 1] = np.median(v_adjusted[leaving_up])
        if leaving_down.any():
            down[g - 1] = np.median(v_adjusted[leaving_down])
    default_up = np.linspace(15.0, 15.0 * n_gears, n_gears)
    up = _fill_monotonic(up, default_up)
    up[-1] = np.inf
    down = np.where(np.isfinite(down), down, np.concatenate(([0.0], up[:-1] * 0.75)))
    down[0] = 0.0
    # A down-shift limit must sit below the up-shift limit of the gear beneath, or the box oscillates.
    down[1:] = np.minimum(down[1:], up[:-1] - 1.0)
    return ShiftLimits(kind, tuple(float(u) for u in up), tuple(float(d) for d in down), slope)
