"""Calibration of the start-stop decision from the measured engine-off periods."""

from __future__ import annotations

import numpy as np

from simcore.start_stop import StartStopModel, engine_states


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
    return model, float(np.mean(on[still] == engine_states(model, times_s, velocity_kmh, coolant_temperature_c)[still]))
