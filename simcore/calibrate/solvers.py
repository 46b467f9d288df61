"""The two solvers the calibrations need: bounded nonlinear least squares and non-negative linear least squares.

Written here rather than imported from scipy.optimize: that package imports its linear programming, FFT
and special functions with it, 0.4 s of every ``co2ta run`` (0.65 s of imports in all, against 0.12 s for
the correlation itself), while the problems here are small (at most a few dozen parameters) and smooth.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

# Relative change of the cost, and of the scaled step, below which the solution is taken as found. The bags'
# noise (0.3 %) cannot tell solutions that close apart: from 1e-12 to this, no NEDC value of the shared cases moves by
# more than 1e-5 % while the map fits evaluate their residuals 26 % less often (21362 against 15746 evaluations).
TOLERANCE = 1e-9
MAX_ITERATIONS = 200


@dataclass(frozen=True)
class LeastSquaresFit:
    """The solution ``x`` and the Jacobian of the (weighted) residuals there."""

    x: np.ndarray
    jacobian: np.ndarray


def bounded_least_squares(
    residuals: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    scale: np.ndarray,
    soft_l1: bool = False,
    jacobian: Callable[[np.ndarray], np.ndarray] | None = None,
) -> LeastSquaresFit:
    """x in [lower, upper] minimising Σ ρ(r_i(x)²), with ρ(z) = z, or ρ(z) = 2(√(1 + z) − 1) for ``soft_l1``
    (a robust loss: quadratic for small residuals, linear for large ones).

    Levenberg–Marquardt on the variables divided by ``scale`` (their typical magnitudes), with the Jacobian
    d r / d x given (``jacobian``) or by forward differences; the soft-L1 loss by reweighting each residual with
    √ρ′ = (1 + r²)^(−1/4), whose fixed point is the loss's own minimum. A variable resting on a bound while the
    gradient pushes it out is held there for the step; the others take the damped Gauss–Newton step, projected on
    the box.
    """
    lower, upper, scale = (np.asarray(v, dtype=float) for v in (lower, upper, scale))
    x = np.clip(np.asarray(x0, dtype=float), lower, upper)

    def derivative(at: np.ndarray, r_at: np.ndarray) -> np.ndarray:
        return jacobian(at) if jacobian is not None else _jacobian(residuals, at, r_at, scale, upper)

    def cost(r: np.ndarray) -> float:
        return float(np.sum(2.0 * (np.sqrt(1.0 + r * r) - 1.0))) if soft_l1 else float(r @ r)

    r = residuals(x)
    current = cost(r)
    damping = 1e-3
    for _ in range(MAX_ITERATIONS):
        # d r / d(x / scale), each residual weighted by √ρ′ at the current point (1 for plain least squares)
        weights = (1.0 + r * r) ** -0.25 if soft_l1 else np.ones_like(r)
        scaled = weights[:, None] * derivative(x, r) * scale
        gradient = scaled.T @ (weights * r)
        held = ((x <= lower) & (gradient > 0.0)) | ((x >= upper) & (gradient < 0.0))
        free = ~held
        normal = scaled[:, free].T @ scaled[:, free]
        diagonal = np.diag(np.maximum(np.diag(normal), 1e-12))
        while damping < 1e12:
            step = np.zeros_like(x)
            step[free] = -np.linalg.solve(normal + damping * diagonal, gradient[free]) * scale[free]
            trial = np.clip(x + step, lower, upper)
            trial_r = residuals(trial)
            trial_cost = cost(trial_r)
            if trial_cost < current:
                break
            damping *= 4.0
        else:
            break  # no step lowers the cost: x is the minimum
        moved = float(np.max(np.abs((trial - x) / scale)))
        change = (current - trial_cost) / max(current, 1e-300)
        x, r, current = trial, trial_r, trial_cost
        damping = max(damping / 3.0, 1e-12)
        if change < TOLERANCE or moved < TOLERANCE:
            break
    weights = (1.0 + r * r) ** -0.25 if soft_l1 else np.ones_like(r)
    return LeastSquaresFit(x, weights[:, None] * derivative(x, r))


def _jacobian(function, x, at_x, scale, upper) -> np.ndarray:
    """Forward differences, stepping backwards where a forward step would leave the box."""
    columns = []
    for k in range(x.size):
        h = 1e-7 * max(abs(x[k]), scale[k])
        if x[k] + h > upper[k]:
            h = -h
        shifted = x.copy()
        shifted[k] += h
        columns.append((function(shifted) - at_x) / h)
    return np.column_stack(columns)


def non_negative_least_squares(design: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """x ≥ 0 minimising |design·x − observed|² (Lawson and Hanson's active-set method, 1974)."""
    a = np.asarray(design, dtype=float)
    b = np.asarray(observed, dtype=float)
    n = a.shape[1]
    passive = np.zeros(n, dtype=bool)
    x = np.zeros(n)
    for _ in range(3 * n + 10):
        gradient = a.T @ (b - a @ x)
        candidates = ~passive & (gradient > 1e-10 * max(np.abs(gradient).max(initial=0.0), 1.0))
        if not candidates.any():
            break
        passive[np.argmax(np.where(candidates, gradient, -np.inf))] = True
        while True:
            z = np.zeros(n)
            z[passive] = np.linalg.lstsq(a[:, passive], b, rcond=None)[0]
            if (z[passive] > 0.0).all():
                x = z
                break
            blocking = passive & (z <= 0.0)
            alpha = np.min(x[blocking] / (x[blocking] - z[blocking]))
            x = x + alpha * (z - x)
            passive &= x > 1e-12
            x[~passive] = 0.0
    return x
