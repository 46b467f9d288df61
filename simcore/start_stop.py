"""Start-stop: when the engine is switched off at standstill and started again.

Decision model calibrated on WLTP: after the activation time, once the vehicle has stood still for
``stop_delay_s`` seconds and the coolant is at least ``min_coolant_c`` warm, the engine stops; it
restarts when the vehicle moves off (or is about to: positive acceleration demand). After a start it
stays on for at least ``min_on_time_s``.
"""

from __future__ import annotations

from dataclasses import dataclass

MIN_ON_TIME_S = 4.0


@dataclass(frozen=True)
class StartStopModel:
    enabled: bool
    activation_time_s: float = 30.0
    stop_delay_s: float = 1.0
    min_coolant_c: float = -273.0
    min_on_time_s: float = MIN_ON_TIME_S


def engine_should_run(
    model: StartStopModel,
    time_s: float,
    standstill_s: float,
    moving_off: bool,
    coolant_c: float,
    on_time_s: float,
    currently_on: bool,
) -> bool:
    """Decision for one second (called once per second by the state loop of ``simulate``)."""
    if not model.enabled or time_s < model.activation_time_s or moving_off:
        return True
    if currently_on and on_time_s < model.min_on_time_s:
        return True
    return not (standstill_s >= model.stop_delay_s and coolant_c >= model.min_coolant_c)
