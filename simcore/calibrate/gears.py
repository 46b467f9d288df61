"""Identification of the driveline kinematics from measured engine speed and velocity.

The ratio engine speed / velocity [rpm per km/h] clusters at one value per gear. From it we identify
the dynamic rolling radius (the declared gear ratios fix the cluster positions up to the radius), the
gear ratios themselves when they were not declared (peaks of the ratio histogram), and the gear
engaged at each second (nearest cluster, then a median filter against single-sample flicker).
"""

from __future__ import annotations

import numpy as np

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


def _local_maxima(signal: np.ndarray) -> np.ndarray:
    """Indices of the local maxima of ``signal``: samples above both neighbours, and the middle (rounded
    down) of each plateau above both of its neighbours; the ends of ``signal`` are never maxima."""
    run_starts = np.concatenate(([0], np.flatnonzero(signal[1:] != signal[:-1]) + 1))
    run_ends = np.concatenate((run_starts[1:] - 1, [signal.size - 1]))
    values = signal[run_starts]
    inner = np.arange(1, values.size - 1)
    peak_runs = inner[(values[inner - 1] < values[inner]) & (values[inner + 1] < values[inner])]
    return (run_starts[peak_runs] + run_ends[peak_runs]) // 2


def _apart_by(peaks: np.ndarray, heights: np.ndarray, min_distance: int) -> np.ndarray:
    """Of ``peaks`` (indices, ascending), those kept when, from the highest down, each kept peak removes
    the lower ones closer than ``min_distance`` samples to it (ties in the order of ``np.argsort``)."""
    keep = np.ones(peaks.size, dtype=bool)
    for highest_first in np.argsort(heights)[::-1]:
        if keep[highest_first]:
            near = np.abs(peaks - peaks[highest_first]) < min_distance
            near[highest_first] = False
            keep &= ~near
    return peaks[keep]


def _prominences(signal: np.ndarray, peaks: np.ndarray) -> np.ndarray:
    """How far each peak stands above the higher of the lowest points on either side of it, each side
    reaching to the nearest sample higher than the peak (or to the end of ``signal``)."""
    prominences = np.empty(peaks.size)
    for n, peak in enumerate(peaks):
        height = signal[peak]
        higher_left = np.flatnonzero(signal[:peak] > height)
        higher_right = np.flatnonzero(signal[peak + 1:] > height)
        left_start = higher_left[-1] + 1 if higher_left.size else 0
        right_end = peak + 1 + higher_right[0] if higher_right.size else signal.size
        base = max(signal[left_start:peak + 1].min(), signal[peak:right_end].min())
        prominences[n] = height - base
    return prominences


def prominent_peaks(signal: np.ndarray, min_prominence: float, min_distance: int) -> tuple[np.ndarray, np.ndarray]:
    """Local maxima of ``signal`` at least ``min_distance`` samples apart (the higher kept) whose
    prominence is at least ``min_prominence``, and their prominences: what scipy.signal's ``find_peaks``
    with ``distance`` and ``prominence`` returns (tested to be identical), without importing scipy.signal
    (0.4 s) for the one histogram it is used on."""
    peaks = _local_maxima(signal)
    peaks = _apart_by(peaks, signal[peaks], min_distance)
    prominences = _prominences(signal, peaks)
    prominent = prominences >= min_prominence
    return peaks[prominent], prominences[prominent]


def median_filtered(values: np.ndarray, window: int) -> np.ndarray:
    """Running median over an odd ``window`` of samples centred on each one, the ends extended with
    their first and last values (scipy.ndimage's ``median_filter`` with ``mode="nearest"``)."""
    half = window // 2
    padded = np.concatenate((np.repeat(values[:1], half), values, np.repeat(values[-1:], half)))
    windows = np.lib.stride_tricks.sliding_window_view(padded, window)
    return np.partition(windows, half, axis=1)[:, half]


def identify_speed_velocity_ratios(measured_ratio: np.ndarray, max_gears: int = 10) -> np.ndarray:
    """Per-gear ratios [rpm/(km/h)] as the peaks of the histogram of log ratios, gear 1 first (largest)."""
    log_ratio = np.log(measured_ratio)
    bins = np.arange(log_ratio.min() - 0.05, log_ratio.max() + 0.05, 0.01)
    counts, edges = np.histogram(log_ratio, bins=bins)
    smooth = np.convolve(counts, np.ones(3) / 3.0, mode="same")
    peaks, prominences = prominent_peaks(smooth, min_prominence=max(3.0, 0.01 * log_ratio.size), min_distance=8)
    if peaks.size == 0:
        raise ValueError("no gear could be identified from the engine speed / velocity ratios")
    strongest = peaks[np.argsort(prominences)[::-1][:max_gears]]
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
    filtered = median_filtered(gears, GEAR_FILTER_WINDOW_S)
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
