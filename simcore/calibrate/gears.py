"""Identification of the driveline kinematics from measured engine speed and velocity.

The ratio engine speed / velocity [rpm per km/h] clusters at one value per gear. From it we identify
the dynamic rolling radius (the declared gear ratios fix the cluster positions up to the radius), the
gear ratios themselves when they were not declared (peaks of the ratio histogram), and the gear
engaged at each second (nearest cluster, then a median filter against single-sample flicker).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import median_filter
from scipy.signal import find_peaks

from simcore.gearbox import speed_velocity_ratios_rpm_per_kmh

MIN_VELOCITY_KMH = 10.0
GEAR_FILTER_WINDOW_S = 5


def _coupled_samples(velocity_kmh, engine_speed_rpm, idle_rpm, acceleration_ms2) -> np.ndarray:
    """Samples where the driveline is surely coupled: moving, engine well above idle, no hard transient."""
    return (
        (velocity_kmh > MIN_VELOCITY_KMH)
        & (engine_speed_rpm > idle_rpm + 150.0)
        & (np.abs(acceleration_ms2) < 0.6)
    )


def identify_radius_factor(
    measured_ratio: np.ndarray, svr_declared: np.ndarray, search: tuple[float, float] = (0.85, 1.15)
) -> float:
    """Factor f with measured ratios ≈ f · declared ratios (f = r_declared / r_actual).

    Minimises the median distance (in log) of every sample to its nearest gear.
    """
    log_ratio = np.log(measured_ratio)[:, None]
    log_svr = np.log(svr_declared[1:])[None, :]

    def best_of(candidates: np.ndarray) -> float:
        scores = [np.median(np.min(np.abs(log_ratio - log_svr - np.log(f)), axis=1)) for f in candidates]
        return float(candidates[int(np.argmin(scores))])

    # Coarse grid, then a fine one around its best: 0.1 % resolution with 62 evaluations instead of 301.
    coarse = best_of(np.linspace(search[0], search[1], 31))
    step = (search[1] - search[0]) / 30
    return best_of(np.linspace(max(search[0], coarse - step), min(search[1], coarse + step), 31))


def identify_speed_velocity_ratios(measured_ratio: np.ndarray, max_gears: int = 10) -> np.ndarray:
    """Per-gear ratios [rpm/(km/h)] as the peaks of the histogram of log ratios, gear 1 first (largest)."""
    log_ratio = np.log(measured_ratio)
    bins = np.arange(log_ratio.min() - 0.05, log_ratio.max() + 0.05, 0.01)
    counts, edges = np.histogram(log_ratio, bins=bins)
    smooth = np.convolve(counts, np.ones(3) / 3.0, mode="same")
    peaks, props = find_peaks(smooth, prominence=max(3.0, 0.01 * log_ratio.size), distance=8)
    if peaks.size == 0:
        raise ValueError("no gear could be identified from the engine speed / velocity ratios")
    strongest = peaks[np.argsort(props["prominences"])[::-1][:max_gears]]
    centres = 0.5 * (edges[strongest] + edges[strongest + 1])
    # Refine each peak to the median of the samples around it.
    refined = [np.median(log_ratio[np.abs(log_ratio - c) < 0.04]) for c in centres]
    return np.concatenate(([0.0], np.sort(np.exp(refined))[::-1]))


def identify_gears(
    velocity_kmh: np.ndarray, engine_speed_rpm: np.ndarray, svr: np.ndarray, standstill_gear: int
) -> np.ndarray:
    """Gear per second: the nearest ratio while moving, median-filtered; ``standstill_gear`` at rest."""
    velocity = np.asarray(velocity_kmh, dtype=float)
    moving = velocity > 1.0
    ratio = np.divide(engine_speed_rpm, velocity, out=np.zeros_like(velocity), where=moving)
    distance = np.abs(np.log(np.maximum(ratio, 1e-6))[:, None] - np.log(svr[None, 1:]))
    nearest = np.argmin(distance, axis=1) + 1
    gears = np.where(moving & (engine_speed_rpm > 0.0), nearest, 0)
    filtered = median_filter(gears, size=GEAR_FILTER_WINDOW_S, mode="nearest")
    gears = np.where(moving, np.maximum(filtered, 1), standstill_gear)
    return gears.astype(int)


def gear_ratios_from_svr(svr: np.ndarray, final_drive_ratio: float, dynamic_radius_m: float) -> tuple[float, ...]:
    """Gearbox ratios from speed/velocity ratios (the inverse of ``speed_velocity_ratios_rpm_per_kmh``)."""
    unit = speed_velocity_ratios_rpm_per_kmh((1.0,), final_drive_ratio, dynamic_radius_m)[1]
    return tuple(float(v / unit) for v in svr[1:])


def gears_consistency(gears: np.ndarray, velocity_kmh, engine_speed_rpm, svr, coupled: np.ndarray) -> float:
    """Share of surely-coupled samples where the given gear's ratio matches the measured one within 8 %."""
    g = np.asarray(gears, dtype=int)
    mask = coupled & (g > 0) & (g < svr.size)
    if not mask.any():
        return 0.0
    expected = velocity_kmh[mask] * svr[g[mask]]
    return float(np.mean(np.abs(engine_speed_rpm[mask] / expected - 1.0) < 0.08))


coupled_samples = _coupled_samples
