"""Start-stop: when the engine is switched off at standstill and started again.

Decision model calibrated on WLTP: after the activation time, once the vehicle has stood still for
``stop_delay_s`` seconds and the coolant is at least ``min_coolant_c`` warm, the engine stops; it
restarts when the vehicle moves off (or is about to: positive acceleration demand). After a start it
stays on for at least ``min_on_time_s``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MIN_ON_TIME_S = 4.0


@dataclass(frozen=True)
class StartStopModel:
    enabled: bool
    activation_time_s: float = 30.0
    stop_delay_s: float = 1.0
    min_coolant_c: float = -273.0
    min_on_time_s: float = MIN_ON_TIME_S


def engine_step(
    model: StartStopModel,
    time_s: float,
    standstill_s: float,
    moving_off: bool,
    coolant_c: float,
    on: bool,
    on_time_s: float,
) -> tuple[bool, float]:
    """The engine state machine for one second (called once per second by the state loop of ``simulate``):
    (engine on, seconds it has been on). The engine runs while the system is off or not yet active, when
    the vehicle moves off, and for the minimum on-time after a start; otherwise it stops once the vehicle
    has stood still for the delay with the coolant warm enough."""
    must_run = (
        not model.enabled
        or time_s < model.activation_time_s
        or moving_off
        or (on and on_time_s < model.min_on_time_s)
    )
    now_on = must_run or not (standstill_s >= model.stop_delay_s and coolant_c >= model.min_coolant_c)
    return now_on, (on_time_s + 1.0 if (now_on and on) else 0.0)


def standstill_durations_s(velocity_kmh: np.ndarray) -> np.ndarray:
    """Seconds the vehicle has already stood still at each sample, counting the current one (0 while moving)."""
    still = np.asarray(velocity_kmh) <= 0.0
    index = np.arange(still.size)
    last_moving = np.maximum.accumulate(np.where(still, -1, index))
    return np.where(still, index - last_moving, 0).astype(float)


def moving_off(velocity_kmh: np.ndarray) -> np.ndarray:
    """Where the vehicle moves or is about to: the driver releases the brake, and the engine restarts,
    a second before the trace leaves standstill."""
    velocity = np.asarray(velocity_kmh, dtype=float)
    return (velocity > 0.0) | (np.append(velocity[1:], velocity[-1]) > 0.0)


def engine_states(model: StartStopModel, times_s, velocity_kmh, coolant_temperature_c) -> np.ndarray:
    """Engine on/off the model decides along a trace with a known coolant temperature (bool per second)."""
    standstill = standstill_durations_s(velocity_kmh).tolist()
    leaving = moving_off(velocity_kmh).tolist()
    times = np.asarray(times_s, dtype=float).tolist()
    coolant = np.asarray(coolant_temperature_c, dtype=float).tolist()
    states = [True] * len(times)
    on, on_time = True, 0.0
    for i in range(len(times)):
        on, on_time = engine_step(model, times[i], standstill[i], leaving[i], coolant[i], on, on_time)
        states[i] = on
    return np.asarray(states, dtype=bool)
