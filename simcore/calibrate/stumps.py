"""Decision stumps: the threshold on one value that best separates two classes of samples (the shift limits
of an automatic box, the state of charge below which an alternator charges)."""

from __future__ import annotations

import numpy as np


def best_thresholds(
    values: np.ndarray, exceeds: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per row of ``values`` (candidates × samples): the threshold with the fewest misclassified samples
    for the rule ``value > threshold ⇔ exceeds``, and that number of misclassified samples; with ``weights``
    (per sample) each misclassified sample counts its weight.

    A decision stump: every midpoint between sorted neighbours is a candidate, errors are counted with
    cumulative sums, then recounted exactly at the chosen threshold (ties in the values).
    """
    w = np.ones(values.shape[1]) if weights is None else np.asarray(weights, dtype=float)
    order = np.argsort(values, axis=1, kind="stable")
    x = np.take_along_axis(values, order, axis=1)
    y = exceeds[order]
    wy = w[order]
    zeros = np.zeros((x.shape[0], 1))
    # errors(k) with the threshold just above x[k-1]: exceeding samples at or below + holding ones above.
    exceeding_below = np.concatenate((zeros, np.cumsum(wy * y, axis=1)), axis=1)
    holding_above = np.concatenate((zeros, np.cumsum((wy * ~y)[:, ::-1], axis=1)), axis=1)[:, ::-1]
    errors = exceeding_below + holding_above
    k = np.argmin(errors[:, 1:-1], axis=1) + 1 if x.shape[1] > 1 else np.ones(x.shape[0], dtype=int)
    rows = np.arange(x.shape[0])
    thresholds = 0.5 * (x[rows, k - 1] + x[rows, np.minimum(k, x.shape[1] - 1)])
    misclassified = np.sum(((values > thresholds[:, None]) != exceeds[None, :]) * w[None, :], axis=1)
    return thresholds, misclassified


def best_threshold(values: np.ndarray, exceeds: np.ndarray, weights: np.ndarray | None = None) -> float | None:
    """The stump threshold for one set of values; None without samples of both classes."""
    if values.size == 0 or exceeds.all() or not exceeds.any():
        return None
    thresholds, _ = best_thresholds(values[None, :], exceeds, weights)
    return float(thresholds[0])
