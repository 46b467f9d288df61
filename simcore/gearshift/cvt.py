"""Continuously variable transmission: the engine speed the variator chooses.

A CVT has no gears; its control picks the engine speed from the driving situation. The model is a
regressor of engine speed on (velocity, acceleration, positive wheel power), calibrated on the WLTP
(a gradient-boosting regressor with the Huber loss, robust to the launch and shift transients, as the
paper uses). It is evaluated in batch over a whole trace.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from sklearn.ensemble import GradientBoostingRegressor

MIN_TRAINING_SAMPLES = 100


def _features(velocity_kmh, acceleration_ms2, wheel_power_kw) -> np.ndarray:
    return np.column_stack(
        [np.asarray(velocity_kmh, dtype=float), np.asarray(acceleration_ms2, dtype=float),
         np.maximum(np.asarray(wheel_power_kw, dtype=float), 0.0)]
    )


@dataclass(frozen=True)
class CVTModel:
    """The calibrated variator: engine speed [rpm] while driving, never below ``min_speed_rpm``."""

    regressor: GradientBoostingRegressor
    min_speed_rpm: float

    def engine_speed_rpm(self, velocity_kmh, acceleration_ms2, wheel_power_kw) -> np.ndarray:
        """Engine-side variator speed [rpm]; 0 at standstill (the engine then idles, disengaged)."""
        velocity = np.asarray(velocity_kmh, dtype=float)
        speed = np.zeros(velocity.size)
        moving = velocity > 0.0
        if moving.any():
            predicted = self.regressor.predict(
                _features(velocity[moving], np.asarray(acceleration_ms2)[moving], np.asarray(wheel_power_kw)[moving])
            )
            speed[moving] = np.maximum(predicted, self.min_speed_rpm)
        return speed


def fit_cvt(
    velocity_kmh: np.ndarray,
    acceleration_ms2: np.ndarray,
    wheel_power_kw: np.ndarray,
    engine_speed_rpm: np.ndarray,
    min_speed_rpm: float,
) -> tuple[CVTModel, float]:
    """Fit the variator on the samples driving with the engine running; returns it and its MAE [rpm]."""
    velocity = np.asarray(velocity_kmh, dtype=float)
    speed = np.asarray(engine_speed_rpm, dtype=float)
    driving = (velocity > 0.0) & (speed > 0.0)
    if driving.sum() < MIN_TRAINING_SAMPLES:
        raise ValueError(
            f"only {int(driving.sum())} driving samples with the engine running: "
            f"the CVT model needs at least {MIN_TRAINING_SAMPLES}"
        )
    # imported here: scikit-learn takes 0.18 s to import, and only a CVT's calibration needs it
    from sklearn.ensemble import GradientBoostingRegressor

    features = _features(velocity[driving], np.asarray(acceleration_ms2)[driving], np.asarray(wheel_power_kw)[driving])
    regressor = GradientBoostingRegressor(
        loss="huber", alpha=0.99, max_depth=3, n_estimators=150, learning_rate=0.1, random_state=0
    ).fit(features, speed[driving])
    model = CVTModel(regressor, min_speed_rpm)
    predicted = model.engine_speed_rpm(velocity, acceleration_ms2, wheel_power_kw)
    return model, float(np.mean(np.abs(predicted[driving] - speed[driving])))
