"""Start-stop decisions: activation time, standstill delay, moving off, minimum on-time, cold engine."""

import pytest

from simcore.start_stop import StartStopModel, engine_step

MODEL = StartStopModel(enabled=True, activation_time_s=30.0, stop_delay_s=2.0, min_coolant_c=20.0, min_on_time_s=4.0)


def decide(model=MODEL, time_s=100.0, standstill_s=5.0, moving_off=False, coolant_c=60.0, on_time_s=10.0, currently_on=True):
    return engine_step(model, time_s, standstill_s, moving_off, coolant_c, currently_on, on_time_s)[0]


def test_stops_at_standstill_after_the_delay_once_active():
    assert decide() is False
    assert decide(standstill_s=2.0) is False
    assert decide(standstill_s=1.0) is True


def test_never_stops_before_the_activation_time():
    assert decide(time_s=29.0) is True
    assert decide(time_s=30.0) is False


def test_runs_while_moving_or_moving_off():
    assert decide(standstill_s=0.0) is True
    assert decide(moving_off=True) is True
    assert decide(moving_off=True, currently_on=False, on_time_s=0.0) is True


def test_minimum_on_time_after_a_start():
    assert decide(on_time_s=3.0) is True
    assert decide(on_time_s=4.0) is False
    # The minimum on-time concerns a running engine; a stopped one stays off.
    assert decide(on_time_s=0.0, currently_on=False) is False


def test_cold_engine_and_disabled_system_keep_running():
    assert decide(coolant_c=15.0) is True
    assert decide(model=StartStopModel(enabled=False)) is True


@pytest.mark.parametrize("standstill_s", [1, 2, 3, 10])
def test_sequence_of_a_stop_and_restart(standstill_s):
    """A standstill of ``standstill_s`` seconds then moving off, second by second as the state loop does it."""
    on, on_time = True, 10.0
    history = []
    for second in range(standstill_s + 1):
        still = second < standstill_s
        on, on_time = engine_step(MODEL, 100.0 + second, float(second + 1) if still else 0.0, not still, 60.0, on, on_time)
        history.append((on, on_time))
    # On for the first standstill second (below the 2 s delay), off from the second one, on when moving off;
    # the on-time counts on while the engine runs and starts again from 0 at a restart.
    assert [state for state, _ in history] == [True] + [False] * (standstill_s - 1) + [True]
    restarted = standstill_s > 1
    assert [seconds for _, seconds in history] == [11.0] + [0.0] * (standstill_s - 1) + [0.0 if restarted else 12.0]
