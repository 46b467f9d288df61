"""Calibration of the automatic shifting model: CMV and GSPV fitted on WLTP, chosen by the engine speed they
reproduce.

The limits are fitted for the cycle they predict. A WLTP test is mostly transient, and its few steady seconds
decide little of a limit fitted to count every second alike; the NEDC is one third steady cruises, where a limit
extrapolated from the WLTP's accelerations to a cruise's light load puts the box in its higher gear: on the dev
generator's automatics the predicted gear at the WLTP's own steady 60-80 km/h ran 0.1-0.3 gears above the
measured one on 6 of 10 vehicles (40-150 rpm low; below on none), and the NEDC's EUDC came out 2.5 % low on average (its WLTP phases within 0.7 %).
Each second therefore counts in the limits' fit with the weight that makes the test's seconds, by operating
class (velocity band and steady, accelerating or braking: ``operating_class``), distributed as the NEDC's
(``operating_weights``; importance weights, the correction of a covariate shift between training and prediction).
So weighted, the dev automatics' EUDC came out −0.96 % on average (UDC −0.42 %, σ 2.49 % against 2.86 %), their
WLTP self-checks 0.5 % higher (high phase +1.45 % against +0.73 %: the limits now suit the NEDC's driving, not the
WLTP's); on a synthetic box whose limits saturate with the load the NEDC's engine-speed error fell from 126 to
24 rpm (``tests/simcore/test_gearshift.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from simcore.gearshift.automatic import ShiftLimits, feasible_gears, fit_limits, predict_gears
from simcore.vehicle import acceleration_ms2

# The common offsets of the limits tried [km/h]: a lead or lag of a few seconds of a WLTP acceleration.
LIMIT_OFFSETS_KMH = tuple(np.arange(-4.0, 4.01, 0.5))
# The minimum times in gear tried [s]: none, or a box that holds each gear it engages up to 4 s (the dev
# generator's boxes hold 3 s; GTR 15's manual gear use asks for at least 3 s per gear).
MIN_TIMES_IN_GEAR_S = (1, 2, 3, 4)
# The operating classes (``operating_class``), set before any fit and not fitted: velocity bands [km/h], and
# braking, steady and accelerating [m/s²]. Narrower classes make noisier weights (``docs/benchmarks.md``).
VELOCITY_BANDS_KMH = (0.0, 20.0, 40.0, 60.0, 80.0, 100.0)
ACCELERATION_BANDS_MS2 = (-0.1, 0.1)


def operating_class(velocity_kmh: np.ndarray) -> np.ndarray:
    """Each second's operating class [int] of a trace at 1 Hz: its velocity band (``VELOCITY_BANDS_KMH``, the
    last open above) times the acceleration classes plus its acceleration class (``ACCELERATION_BANDS_MS2``)."""
    velocity = np.asarray(velocity_kmh, dtype=float)
    acceleration = acceleration_ms2(np.arange(velocity.size, dtype=float), velocity)
    band = np.clip(np.searchsorted(VELOCITY_BANDS_KMH, velocity, side="right") - 1, 0, len(VELOCITY_BANDS_KMH) - 1)
    return band * (len(ACCELERATION_BANDS_MS2) + 1) + np.searchsorted(ACCELERATION_BANDS_MS2, acceleration)


def operating_weights(velocity_kmh: np.ndarray, target_velocity_kmh: np.ndarray) -> np.ndarray:
    """Importance weights [-] of a trace's seconds at 1 Hz: the target's share of moving seconds in each second's
    operating class over the trace's own (``operating_class``); 0 at standstill and in a class the target never
    drives in."""
    velocity = np.asarray(velocity_kmh, dtype=float)
    target = np.asarray(target_velocity_kmh, dtype=float)
    n_classes = len(VELOCITY_BANDS_KMH) * (len(ACCELERATION_BANDS_MS2) + 1)
    classes = operating_class(velocity)
    moving = velocity > 0.0

    def shares(classes_of_moving: np.ndarray) -> np.ndarray:
        return np.bincount(classes_of_moving, minlength=n_classes) / max(classes_of_moving.size, 1)

    own = shares(classes[moving])
    ratio = np.divide(shares(operating_class(target)[target > 0.0]), own, out=np.zeros(n_classes), where=own > 0.0)
    return np.where(moving, ratio[classes], 0.0)


@dataclass(frozen=True)
class ShiftingObservation:
    """One WLTP test's gear use and what decides it, at 1 Hz: the gears identified [-] (0 = neutral), the
    velocity [km/h], the wheel power [kW], the gears the engine could drive each second (``feasible_gears``),
    the moving seconds, the speed-velocity ratios [rpm/(km/h)] and each second's weight in the limits' fit
    (``operating_weights``)."""

    gears: np.ndarray
    velocity_kmh: np.ndarray
    wheel_power_kw: np.ndarray
    feasible: np.ndarray
    moving: np.ndarray
    speed_velocity_ratios: np.ndarray
    weights: np.ndarray

    @property
    def n_gears(self) -> int:
        return self.speed_velocity_ratios.size - 1

    def engine_speed_error_rpm(self, limits: ShiftLimits) -> float:
        """Mean absolute engine-speed error [rpm] of the gears ``limits`` predict, over the moving seconds."""
        svr, moving = self.speed_velocity_ratios, self.moving
        predicted = predict_gears(limits, self.velocity_kmh, self.wheel_power_kw, self.feasible)
        return float(np.mean(np.abs(self.velocity_kmh[moving] * (svr[predicted[moving]] - svr[self.gears[moving]]))))


def observe_shifting(
    gears: np.ndarray,
    velocity_kmh: np.ndarray,
    wheel_power_kw: np.ndarray,
    gearbox_power_kw: np.ndarray,
    engine_speed_rpm: np.ndarray,
    svr: np.ndarray,
    min_driving_speed_rpm: float,
    full_load: tuple[np.ndarray, np.ndarray],
    target_velocity_kmh: np.ndarray,
) -> ShiftingObservation:
    """A test's ``ShiftingObservation``, its seconds weighted towards the operating classes of the cycle to
    predict (``target_velocity_kmh``, 1 Hz)."""
    velocity = np.asarray(velocity_kmh, dtype=float)
    return ShiftingObservation(
        gears=np.asarray(gears, dtype=int),
        velocity_kmh=velocity,
        wheel_power_kw=np.asarray(wheel_power_kw, dtype=float),
        feasible=feasible_gears(velocity, gearbox_power_kw, svr, min_driving_speed_rpm, *full_load),
        moving=(velocity > 0.0) & (np.asarray(engine_speed_rpm, dtype=float) > 0.0),
        speed_velocity_ratios=np.asarray(svr, dtype=float),
        weights=operating_weights(velocity, target_velocity_kmh),
    )


def _joined(observations: Sequence[ShiftingObservation]) -> tuple[np.ndarray, ...]:
    """The tests' gears, velocities, wheel powers, feasible gears and weights end to end, each followed by a
    neutral standstill second so that no shift decision spans two tests."""
    standstill = (np.zeros(1, dtype=int), np.zeros(1), np.zeros(1),
                  np.ones((1, observations[0].feasible.shape[1]), dtype=bool), np.zeros(1))
    columns: tuple[list, ...] = ([], [], [], [], [])
    for o in observations:
        for column, own, gap in zip(columns, (o.gears, o.velocity_kmh, o.wheel_power_kw, o.feasible, o.weights),
                                    standstill, strict=True):
            column += [own, gap]
    return tuple(np.concatenate(column) for column in columns)


def calibrate_shifting(observations: Sequence[ShiftingObservation]) -> tuple[ShiftLimits, dict[str, float], float]:
    """Fit both candidate models, each with every minimum time in gear (``MIN_TIMES_IN_GEAR_S``), on the seconds
    of every test of the family at once (``ShiftingObservation``); keep the one whose predicted gears best
    reproduce the engine speed, its limits then moved together by the offset that reproduces the engine speed
    best.

    The tests of an interpolation family share their gearbox and its controller: vehicles H and L drive the same
    trace at different loads, so their seconds together tell how the limits move with the load (GSPV) where
    each test alone leaves it open. Fitted apart, the limits of the same box differed enough between H and L to
    put the NEDC's 70 km/h cruise a gear apart (dev case-024: 1602 against 2114 rpm, its NEDC-H's EUDC −5.3 %
    against −0.6 % for L); fitted together, the dev automatics' 20 NEDC values came out at σ 0.99 % against
    1.42 % (EUDC 1.28 against 1.82 %, ``docs/benchmarks.md``).

    A box that holds each gear it engages for a few seconds passes its gears at that pace through a hard
    acceleration: without that minimum the limits fitted to its seconds come out too high (the seconds it held
    a gear just engaged look like seconds below the limit) and it holds a low gear on a light cruise.

    Each limit is fitted to classify the seconds that held or left a gear, not to reproduce the engine speed,
    which is what the CO2 follows; the official tool optimises its limits on the engine-speed error for that
    reason. A common offset (``LIMIT_OFFSETS_KMH``) does that with one parameter: it removes a systematic lead
    or lag of the predicted shifts (the box shifting up earlier than the data, lugging the engine).

    Returns the chosen limits, per candidate the mean absolute engine-speed error [rpm] on the moving samples
    averaged over the tests (the selection score), and the offset [km/h].
    """
    n_gears = observations[0].n_gears
    if any(o.n_gears != n_gears for o in observations):
        raise ValueError("the tests calibrated together must have the same number of gears")
    gears, velocity, power, feasible, weights = _joined(observations)

    def speed_error_rpm(limits: ShiftLimits) -> float:
        return float(np.mean([o.engine_speed_error_rpm(limits) for o in observations]))

    scores: dict[str, float] = {}
    best, best_error = None, np.inf
    for kind in ("CMV", "GSPV"):
        for min_time_s in MIN_TIMES_IN_GEAR_S:
            limits = fit_limits(gears, velocity, power, n_gears, kind, feasible, min_time_s, weights)
            error = speed_error_rpm(limits)
            scores[kind] = min(scores.get(kind, np.inf), error)
            if error < best_error:
                best, best_error = limits, error
    offset = min(LIMIT_OFFSETS_KMH, key=lambda kmh: speed_error_rpm(shifted(best, kmh)))
    return shifted(best, offset), scores, float(offset)


def shifted(limits: ShiftLimits, offset_kmh: float) -> ShiftLimits:
    """Every up-shift and down-shift limit moved by ``offset_kmh`` (first gear's down-shift stays at 0)."""
    return replace(
        limits,
        up_kmh=tuple(u + offset_kmh for u in limits.up_kmh),
        down_kmh=(limits.down_kmh[0], *(d + offset_kmh for d in limits.down_kmh[1:])),
    )
