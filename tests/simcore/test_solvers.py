"""simcore's own solvers find the solutions scipy.optimize finds, on problems of the calibrations' kind."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares, nnls

from simcore.calibrate.solvers import bounded_least_squares, non_negative_least_squares


@pytest.mark.parametrize("seed", range(40))
def test_non_negative_least_squares_is_scipys(seed):
    rng = np.random.default_rng(seed)
    design = rng.normal(size=(60, 3))
    observed = design @ rng.normal(size=3) + rng.normal(size=60)  # some coefficients want to be negative
    expected, _ = nnls(design, observed)
    np.testing.assert_allclose(non_negative_least_squares(design, observed), expected, atol=1e-10)


TIMES = np.linspace(0.0, 10.0, 200)
LOWER, UPPER, SCALE = np.array([0.0, 0.0, 1.0]), np.array([10.0, 5.0, 10.0]), np.array([1.0, 0.1, 1.0])


def _decay(rng, outliers: bool):
    truth = np.array([2.0, 0.3, 1.5]) * rng.uniform(0.5, 1.5, 3)
    observed = truth[0] * np.exp(-truth[1] * TIMES) + truth[2] + rng.normal(0.0, 0.05, TIMES.size)
    if outliers:
        observed[rng.integers(0, TIMES.size, 5)] += 3.0
    return lambda x: x[0] * np.exp(-x[1] * TIMES) + x[2] - observed


@pytest.mark.parametrize("soft_l1", [False, True], ids=["plain", "soft_l1"])
def test_bounded_least_squares_finds_scipys_minimum(soft_l1):
    rng = np.random.default_rng(3)
    for _ in range(30):
        residuals = _decay(rng, outliers=soft_l1)
        expected = least_squares(residuals, [1.0, 1.0, 1.0], bounds=(LOWER, UPPER), x_scale=SCALE,
                                 loss="soft_l1" if soft_l1 else "linear", f_scale=1.0).x
        fit = bounded_least_squares(residuals, np.array([1.0, 1.0, 1.0]), LOWER, UPPER, SCALE, soft_l1=soft_l1)
        np.testing.assert_allclose(fit.x, expected, rtol=1e-4)


def test_a_minimum_beyond_a_bound_rests_on_it_and_the_jacobian_is_the_residuals():
    observed = 0.5 + 0.0 * TIMES  # the level wants 0.5, below the lower bound 1

    def residuals(x):
        return x[0] * np.exp(-x[1] * TIMES) + x[2] - observed

    fit = bounded_least_squares(residuals, np.array([1.0, 1.0, 5.0]), LOWER, UPPER, SCALE)
    assert fit.x[2] == LOWER[2]
    step = np.array([0.0, 0.0, 1e-6])
    np.testing.assert_allclose(fit.jacobian[:, 2], (residuals(fit.x + step) - residuals(fit.x)) / 1e-6, rtol=1e-5)
