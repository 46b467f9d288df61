"""Calibration of the start-stop decision from the measured engine-off periods."""

from __future__ import annotations

import numpy as np

from simcore.start_stop import StartStopModel


def _standstill_events(velocity_kmh: np.ndarray) -> list[tuple[int, int]]:
    still = np.concatenate(([False], np.asarray(velocity_kmh) <= 0.0, [False]))
    edges = np.flatnonzero(np.diff(still.astype(int)))
    return list(zip(edges[::2], edges[1::2], strict=True))


def calibrate_start_stop(
    declared: bool,
    activation_time_s: float,
    times_s: np.ndarray,
    velocity_kmh: np.ndarray,
    engine_on: np.ndarray,
    coolant_temperature_c: np.ndarray,
) -> tuple[StartStopModel, float]:
    """Stop delay and minimum coolant temperature from the standstills after the activation time.

    Returns the model and its accuracy: the share of standstill seconds whose engine state it reproduces.
    """
    on = np.asarray(engine_on, dtype=bool)
    events = [(s, e) for s, e in _standstill_events(velocity_kmh) if times_s[s] >= activation_time_s and e - s >= 3]
    stopped = [(s, e) for s, e in events if not on[s:e].all()]
    if not declared or not stopped:
        return StartStopModel(False), float(np.mean(on[np.asarray(velocity_kmh) <= 0.0])) if on.size else 1.0
    # Counted like the model's standstill clock: the first standstill second counts 1.
    delays = [int(np.argmin(on[s:e])) + 1 for s, e in stopped]
    stop_delay = float(np.median(delays))
    off_temperatures = [coolant_temperature_c[s] for s, _ in stopped]
    stayed_on = [coolant_temperature_c[s] for s, e in events if on[s:e].all() and e - s > stop_delay + 2]
    colder_on = [t for t in stayed_on if t < min(off_temperatures)]
    min_coolant = 0.5 * (max(colder_on) + min(off_temperatures)) if colder_on else -273.0
    model = StartStopModel(True, activation_time_s, stop_delay, float(min_coolant))
    still = np.asarray(velocity_kmh) <= 0.0
    return model, float(np.mean(on[still] == _reproduced_on(model, times_s, velocity_kmh, coolant_temperature_c)[still]))


def _reproduced_on(model, times_s, velocity_kmh, coolant_temperature_c) -> np.ndarray:
    """Engine state the model predicts on the measured trace (for the accuracy score)."""
    from simcore.start_stop import engine_should_run

    velocity = np.asarray(velocity_kmh, dtype=float)
    nxt = np.append(velocity[1:], velocity[-1])
    result = np.ones(velocity.size, dtype=bool)
    still_s, on, on_time = 0.0, True, 0.0
    for i in range(velocity.size):
        still_s = still_s + 1.0 if velocity[i] <= 0.0 else 0.0
        was_on = on
        on = engine_should_run(
            model, float(times_s[i]), still_s, bool(velocity[i] > 0.0 or nxt[i] > 0.0),
            float(coolant_temperature_c[i]), on_time, on,
        )
        on_time = on_time + 1.0 if (on and was_on) else 0.0
        result[i] = on
    return result
