"""The gear identification's numpy peak finder and median filter give what scipy's functions they replaced
give (scipy.signal.find_peaks with prominence and distance, scipy.ndimage.median_filter with
mode="nearest"), on random signals with the plateaus and ties of the ratio histograms they are used on."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import median_filter
from scipy.signal import find_peaks

from simcore.calibrate.gears import median_filtered, prominent_peaks


def _histogram_like(rng: np.random.Generator, size: int) -> np.ndarray:
    """Smoothed counts, as the gear identification builds them: many equal values and plateaus."""
    counts = rng.poisson(rng.uniform(0.2, 20.0), size).astype(float)
    counts[rng.random(size) < 0.3] = 0.0
    return np.convolve(counts, np.ones(3) / 3.0, mode="same")


def _signals(rng: np.random.Generator):
    for _ in range(1500):
        size = int(rng.integers(1, 400))
        kind = rng.integers(3)
        if kind == 0:
            yield _histogram_like(rng, size)
        elif kind == 1:
            yield rng.integers(0, 4, size).astype(float)  # few levels: long plateaus, ties everywhere
        else:
            yield rng.normal(0.0, 1.0, size).cumsum()


def test_prominent_peaks_equal_scipy_find_peaks_with_prominence_and_distance():
    rng = np.random.default_rng(2026)
    found_some = 0
    for signal in _signals(rng):
        min_prominence = float(rng.choice([0.0, 0.5, 1.0, 3.0, rng.uniform(0.0, 10.0)]))
        min_distance = int(rng.integers(1, 20))
        expected, properties = find_peaks(signal, prominence=min_prominence, distance=min_distance)
        peaks, prominences = prominent_peaks(signal, min_prominence, min_distance)
        np.testing.assert_array_equal(peaks, expected)
        np.testing.assert_array_equal(prominences, properties["prominences"])  # to the bit
        found_some += expected.size > 1
    assert found_some > 500  # the signals had peaks to find, not only flat or empty answers


def test_prominent_peaks_keep_the_middle_of_a_plateau_and_drop_the_lower_near_peak():
    signal = np.array([0.0, 2.0, 2.0, 2.0, 2.0, 0.0, 0.0, 1.0, 0.0, 5.0, 0.0])
    peaks, prominences = prominent_peaks(signal, min_prominence=0.5, min_distance=3)
    np.testing.assert_array_equal(peaks, [2, 9])  # the plateau 1-4 at its middle rounded down; 7 is 2 from 9
    np.testing.assert_array_equal(prominences, [2.0, 5.0])


@pytest.mark.parametrize("window", [1, 3, 5, 7])
def test_median_filtered_equals_scipy_median_filter_with_nearest_ends(window):
    rng = np.random.default_rng(window)
    for _ in range(300):
        gears = rng.integers(0, 7, int(rng.integers(1, 300)))
        np.testing.assert_array_equal(
            median_filtered(gears, window), median_filter(gears, size=window, mode="nearest")
        )
