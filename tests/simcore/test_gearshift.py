"""Automatic shifting: limits and hysteresis on synthetic traces, the NEDC correction, fitting limits back."""

import math
from dataclasses import replace

import numpy as np
import pytest

from simcore import cycles
from simcore.gearshift.automatic import (
    ShiftLimits,
    feasible_gears,
    fit_limits,
    predict_gears,
    seconds_in_gear,
)

UP_KMH = (15.0, 30.0, 45.0, 60.0, 75.0, math.inf)
DOWN_KMH = (0.0, 10.0, 25.0, 40.0, 55.0, 70.0)
CMV = ShiftLimits("CMV", UP_KMH, DOWN_KMH)


def all_feasible(n_samples: int, n_gears: int = 6) -> np.ndarray:
    feasible = np.ones((n_samples, n_gears + 1), dtype=bool)
    feasible[:, 0] = False
    return feasible


def wltc_with_wheel_power() -> tuple[np.ndarray, np.ndarray]:
    """The WLTC 3b velocity [km/h] and a road-load-like wheel power [kW] for a 1500 kg car."""
    velocity = np.asarray(cycles.wltc("3b").velocity_kmh, dtype=float)
    return velocity, (1500.0 * np.gradient(velocity / 3.6) + 150.0 + 0.04 * velocity**2) * velocity / 3600.0


def check_limits_hold(gears, velocity, limits, offset=None):
    """At every moving sample the gear is one the limits allow: below its up-shift, above its down-shift."""
    offset = np.zeros(len(velocity)) if offset is None else offset
    for gear, v, o in zip(gears, velocity, offset, strict=True):
        if v <= 0.0:
            assert gear == 1
            continue
        assert v <= limits.up_kmh[gear - 1] + o or gear == limits.n_gears
        assert v >= limits.down_kmh[gear - 1] + o or gear == 1


def test_ramp_up_and_down_shifts_at_the_limits():
    velocity = np.concatenate([np.arange(0.0, 121.0), np.arange(119.0, -1.0, -1.0)])
    gears = predict_gears(CMV, velocity, np.zeros(velocity.size), all_feasible(velocity.size))
    check_limits_hold(gears, velocity, CMV)
    rising, falling = gears[:121], gears[121:]
    assert np.all(np.diff(rising) >= 0) and np.all(np.diff(falling) <= 0)
    # Up-shift at the first velocity above each limit (1 km/h steps): 16 → 2nd, 31 → 3rd, … 76 → 6th.
    for gear, limit in enumerate(UP_KMH[:-1], start=2):
        assert np.argmax(rising == gear) == int(limit) + 1
    # Down-shift at the first velocity below each down limit: 69 → 5th, 54 → 4th, … 9 → 1st.
    for gear, limit in zip(range(5, 0, -1), DOWN_KMH[:0:-1], strict=True):
        assert velocity[121 + np.argmax(falling == gear)] == limit - 1.0


def test_hysteresis_holds_the_gear_while_the_speed_wavers_around_a_limit():
    # Accelerate to 32 km/h (3rd), then waver 28-32 km/h: above the 25 km/h down-shift limit, stay in 3rd.
    waver = np.tile([28.0, 32.0], 20)
    velocity = np.concatenate([np.arange(0.0, 33.0), waver])
    gears = predict_gears(CMV, velocity, np.zeros(velocity.size), all_feasible(velocity.size))
    assert np.all(gears[33:] == 3)
    check_limits_hold(gears, velocity, CMV)


def test_infeasible_gears_are_never_used():
    velocity = np.concatenate([np.arange(0.0, 121.0), np.full(30, 120.0)])
    feasible = all_feasible(velocity.size)
    feasible[:, 6] = False  # e.g. 6th cannot deliver the power
    feasible[130:, 5] = False
    gears = predict_gears(CMV, velocity, np.zeros(velocity.size), feasible)
    assert gears.max() == 5
    assert np.all(gears[130:] == 4)


def test_gspv_holds_gears_longer_under_load():
    slopes = (0.2,) * 6
    gspv = ShiftLimits("GSPV", UP_KMH, DOWN_KMH, up_slope_kmh_per_kw=slopes, down_slope_kmh_per_kw=slopes)
    velocity = np.arange(0.0, 121.0)
    light = predict_gears(gspv, velocity, np.zeros(velocity.size), all_feasible(velocity.size))
    loaded_power = np.full(velocity.size, 25.0)  # limits moved up by 5 km/h
    loaded = predict_gears(gspv, velocity, loaded_power, all_feasible(velocity.size))
    check_limits_hold(loaded, velocity, gspv, 0.2 * loaded_power)
    assert np.argmax(loaded == 2) == np.argmax(light == 2) + 5
    assert np.all(loaded <= light)
    # Negative wheel power (braking) does not move the limits.
    braking = predict_gears(gspv, velocity, np.full(velocity.size, -25.0), all_feasible(velocity.size))
    np.testing.assert_array_equal(braking, light)


def test_feasibility_from_minimum_speed_and_full_load():
    svr = np.array([0.0, 100.0, 50.0])  # rpm per km/h
    velocity = np.array([10.0, 10.0, 40.0])
    power = np.array([5.0, 5.0, 50.0])
    full_load = (np.array([500.0, 4000.0]), np.array([10.0, 80.0]))
    feasible = feasible_gears(velocity, power, svr, 900.0, *full_load)
    # 2nd at 10 km/h turns 500 rpm, below 900: not feasible; at 40 km/h 2000 rpm gives 40 kW < 50 kW.
    np.testing.assert_array_equal(feasible, [[False, True, False], [False, True, False], [False, True, False]])
    assert feasible_gears(np.array([40.0]), np.array([30.0]), svr, 900.0, *full_load)[0, 2]


def test_nedc_cruise_correction_shifts_up_at_a_cruise_just_below_the_limit_at_its_power():
    cruise = np.concatenate((np.linspace(1.0, 32.0, 20), np.full(40, 32.0)))
    all_feasible = np.ones((cruise.size, 4), dtype=bool)
    # 2 -> 3 at 33 km/h: 1 km/h above the 32 km/h cruise, inside the 3.5 km/h window.
    limits = ShiftLimits("CMV", (10.0, 33.0, math.inf), (0.0, 5.0, 20.0))
    plain = predict_gears(limits, cruise, np.full(cruise.size, 2.0), all_feasible)
    corrected = predict_gears(limits, cruise, np.full(cruise.size, 2.0), all_feasible, nedc_cruise_correction=True)
    assert plain[-1] == 2 and corrected[-1] == 3
    # A limit 4 km/h above the cruise is out of the window: the cruise stays in 2nd.
    far = ShiftLimits("CMV", (10.0, 36.0, math.inf), (0.0, 5.0, 20.0))
    assert predict_gears(far, cruise, np.full(cruise.size, 2.0), all_feasible, nedc_cruise_correction=True)[-1] == 2
    # A load-dependent limit is judged at the cruise's power: 30 km/h + 0.5 km/h/kW · 6 kW = 33 km/h.
    sloped = ShiftLimits("GSPV", (10.0, 30.0, math.inf), (0.0, 5.0, 20.0), (0.0, 0.5, 0.0), (0.0, 0.0, 0.0))
    sloped_gears = predict_gears(sloped, cruise, np.full(cruise.size, 6.0), all_feasible, nedc_cruise_correction=True)
    assert predict_gears(sloped, cruise, np.full(cruise.size, 6.0), all_feasible)[-1] == 2 and sloped_gears[-1] == 3


def test_nedc_cruise_correction_keeps_the_gear_on_the_deceleration_to_a_cruise():
    # 50 -> 35 km/h, then 35 km/h: the 3 -> 2 down-shift at 36 km/h lies within 3.5 km/h above 35.
    trace = np.concatenate((np.full(10, 50.0), np.linspace(50.0, 35.0, 10), np.full(30, 35.0)))
    limits = ShiftLimits("CMV", (10.0, 30.0, math.inf), (0.0, 5.0, 36.0))
    feasible = np.ones((trace.size, 4), dtype=bool)
    assert predict_gears(limits, trace, np.full(trace.size, 2.0), feasible)[-1] == 2
    assert predict_gears(limits, trace, np.full(trace.size, 2.0), feasible, nedc_cruise_correction=True)[-1] == 3


@pytest.mark.parametrize("wltc_class", ["3b", "2"])
def test_fit_limits_recovers_the_limits_that_generated_the_gears(wltc_class):
    cycle = cycles.wltc(wltc_class)
    velocity = np.asarray(cycle.velocity_kmh, dtype=float)
    truth = ShiftLimits("CMV", (17.0, 33.0, 48.0, 63.0, 82.0, math.inf), (0.0, 11.0, 24.0, 38.0, 52.0, 68.0))
    gears = predict_gears(truth, velocity, np.zeros(velocity.size), all_feasible(velocity.size))
    fitted = fit_limits(gears, velocity, np.zeros(velocity.size), 6, "CMV")
    used = set(np.unique(gears[velocity > 0]))
    for gear in range(1, 7):
        # A shift is seen one sample after the crossing: within one second of the trace's acceleration.
        if gear < 6 and gear + 1 in used:
            assert fitted.up_kmh[gear - 1] == pytest.approx(truth.up_kmh[gear - 1], abs=1.5)
        if gear > 1 and gear in used and gear - 1 in used:
            assert fitted.down_kmh[gear - 1] == pytest.approx(truth.down_kmh[gear - 1], abs=1.5)
    refit_gears = predict_gears(fitted, velocity, np.zeros(velocity.size), all_feasible(velocity.size))
    assert np.mean(refit_gears == gears) > 0.95


def test_fit_limits_recovers_gspv_power_slopes():
    velocity, power = wltc_with_wheel_power()
    slopes = (0.3,) * 6
    truth = ShiftLimits("GSPV", (15.0, 30.0, 45.0, 60.0, 78.0, math.inf), (0.0, 8.0, 20.0, 33.0, 46.0, 62.0),
                        up_slope_kmh_per_kw=slopes, down_slope_kmh_per_kw=slopes)
    feasible = all_feasible(velocity.size)
    gears = predict_gears(truth, velocity, power, feasible)
    gspv = fit_limits(gears, velocity, power, 6, "GSPV")
    cmv = fit_limits(gears, velocity, power, 6, "CMV")
    assert gspv.kind == "GSPV"
    # Up-shifts out of 2nd-4th happen under widely varying load on the WLTC: their slopes are identifiable.
    for gear in (2, 3, 4):
        assert gspv.up_slope_kmh_per_kw[gear - 1] == pytest.approx(0.3, abs=0.1)
    gspv_match = np.mean(predict_gears(gspv, velocity, power, feasible) == gears)
    cmv_match = np.mean(predict_gears(cmv, velocity, power, feasible) == gears)
    assert gspv_match > 0.97 and gspv_match > cmv_match


def test_a_gear_whose_seconds_leave_its_slope_open_takes_the_slope_the_other_gears_decide():
    velocity, power = wltc_with_wheel_power()
    slopes = (0.3,) * 6
    truth = ShiftLimits("GSPV", (15.0, 30.0, 45.0, 60.0, 78.0, math.inf), (0.0, 8.0, 20.0, 33.0, 46.0, 62.0),
                        up_slope_kmh_per_kw=slopes, down_slope_kmh_per_kw=slopes)
    gears = predict_gears(truth, velocity, power, all_feasible(velocity.size))
    fitted = fit_limits(gears, velocity, power, 6, "GSPV")
    # First gear is left in launches only, where every slope separates the seconds equally well: the lowest
    # slope would hold first up to 17 km/h at any load, the true box leaves it at 15 km/h on a light cruise.
    assert fitted.up_slope_kmh_per_kw[0] == pytest.approx(0.3, abs=0.05)
    assert fitted.up_kmh[0] == pytest.approx(15.0, abs=0.5)


def test_shifted_limits_move_together_and_the_calibration_keeps_the_offset_with_the_least_speed_error():
    from simcore.calibrate.shifting import calibrate_shifting, observe_shifting, shifted

    limits = ShiftLimits("CMV", (17.0, 33.0, math.inf), (0.0, 11.0, 24.0))
    moved = shifted(limits, 1.5)
    assert moved.up_kmh == (18.5, 34.5, math.inf) and moved.down_kmh == (0.0, 12.5, 25.5)
    # Gears from load-dependent limits that a plain CMV fits only on average: the offset must not lose to it.
    cycle = cycles.wltc("3b")
    velocity = np.asarray(cycle.velocity_kmh, dtype=float)
    power = np.abs(np.gradient(velocity)) * 8.0 + 2.0
    svr = np.array([0.0, 120.0, 65.0, 42.0, 31.0, 25.0, 21.0])
    feasible = np.ones((velocity.size, 7), dtype=bool)
    truth = ShiftLimits("GSPV", (15.0, 30.0, 45.0, 60.0, 78.0, math.inf), (0.0, 10.0, 22.0, 35.0, 50.0, 64.0),
                        (0.4, 0.6, 0.6, 0.8, 0.8, 0.0), (0.0, 0.1, 0.2, 0.3, 0.3, 0.3))
    gears = predict_gears(truth, velocity, power, feasible)
    full_load = (np.array([0.0, 9000.0]), np.array([500.0, 500.0]))
    chosen, scores, offset = calibrate_shifting(
        [observe_shifting(gears, velocity, power, power, velocity * svr[gears], svr, 0.0, full_load, velocity)])
    moving = velocity > 0.0
    predicted = predict_gears(chosen, velocity, power, feasible)
    error = float(np.mean(np.abs(velocity[moving] * (svr[predicted[moving]] - svr[gears[moving]]))))
    assert error <= min(scores.values()) + 1e-9
    assert offset in np.arange(-4.0, 4.01, 0.5)


def test_seconds_in_gear_count_from_each_change():
    assert seconds_in_gear(np.array([1, 1, 2, 2, 2, 3, 1])).tolist() == [1, 2, 1, 2, 3, 1, 1]


def test_a_box_that_holds_its_gears_shifts_once_per_decision_and_holds_each_gear_its_minimum_time():
    # From 5 km/h to a speed above three up-shift limits at once.
    velocity = np.array([0.0, 5.0] + [50.0] * 8)
    feasible = all_feasible(velocity.size)
    free = predict_gears(CMV, velocity, np.zeros(velocity.size), feasible)
    held = predict_gears(replace(CMV, min_time_in_gear_s=3), velocity, np.zeros(velocity.size), feasible)
    assert free.tolist() == [1, 1, 4, 4, 4, 4, 4, 4, 4, 4]
    assert held.tolist() == [1, 1, 2, 2, 2, 3, 3, 3, 4, 4]


def test_fit_limits_leaves_out_the_seconds_a_gear_is_held_because_it_was_just_engaged():
    # An 8-speed box with limits a few km/h apart, holding each gear 3 s: through the WLTC's accelerations it
    # often could shift again before its 3 s are up.
    velocity = np.asarray(cycles.wltc("3b").velocity_kmh, dtype=float)
    power = np.zeros(velocity.size)
    truth = ShiftLimits("CMV", (12.0, 18.0, 25.0, 32.0, 40.0, 50.0, 62.0, math.inf),
                        (0.0, 7.0, 12.0, 18.0, 24.0, 31.0, 40.0, 50.0), min_time_in_gear_s=3)
    feasible = all_feasible(velocity.size, 8)
    gears = predict_gears(truth, velocity, power, feasible)
    aware = fit_limits(gears, velocity, power, 8, "CMV", feasible, min_time_in_gear_s=3)
    naive = fit_limits(gears, velocity, power, 8, "CMV", feasible)
    # Counting the held seconds right after each up-shift as "below the limit" lifts the limits.
    assert np.allclose(aware.up_kmh[2:6], truth.up_kmh[2:6], atol=1.0)
    assert naive.up_kmh[4] > truth.up_kmh[4] + 3.0
    assert np.mean(predict_gears(aware, velocity, power, feasible) == gears) > 0.99
    assert np.mean(predict_gears(naive, velocity, power, feasible) == gears) < 0.9


def test_the_calibration_finds_the_minimum_time_in_gear_by_the_engine_speed_it_reproduces():
    from simcore.calibrate.shifting import calibrate_shifting, observe_shifting

    velocity, power = wltc_with_wheel_power()
    svr = np.array([0.0, 150.0, 100.0, 75.0, 58.0, 47.0, 38.0, 31.0, 25.0])
    full_load = (np.array([600.0, 6000.0]), np.array([200.0, 200.0]))
    for min_time_s in (1, 3):
        truth = ShiftLimits("CMV", (12.0, 18.0, 25.0, 32.0, 40.0, 50.0, 62.0, math.inf),
                            (0.0, 7.0, 12.0, 18.0, 24.0, 31.0, 40.0, 50.0), min_time_in_gear_s=min_time_s)
        gears = predict_gears(truth, velocity, power, all_feasible(velocity.size, 8))
        speed = velocity * svr[gears]
        limits, _, _ = calibrate_shifting([observe_shifting(gears, velocity, power, power, speed, svr, 0.0, full_load,
                                                            cycles.nedc("automatic").velocity_kmh)])
        assert limits.min_time_in_gear_s == min_time_s


def test_a_family_calibrates_one_box_on_both_its_loads():
    """Vehicle L drives the WLTC light, vehicle H heavy, and the box's limits rise with the wheel power (GSPV).
    Each test alone extrapolates its limits to its NEDC's light cruises from its own load; both together see
    how the limits move with the load, and predict each vehicle's NEDC gears closer to the box's."""
    from simcore.calibrate.shifting import calibrate_shifting, observe_shifting

    svr = np.array([0.0, 150.0, 100.0, 75.0, 58.0, 47.0, 38.0, 31.0, 25.0])
    full_load = (np.array([600.0, 6000.0]), np.array([400.0, 400.0]))
    truth = ShiftLimits("GSPV", (10.0, 16.0, 23.0, 30.0, 38.0, 48.0, 60.0, math.inf),
                        (0.0, 6.0, 11.0, 17.0, 23.0, 30.0, 38.0, 48.0),
                        (1.0,) * 7 + (0.0,), (0.0,) + (0.5,) * 7, min_time_in_gear_s=2)
    nedc = np.asarray(cycles.nedc("automatic").velocity_kmh, dtype=float)

    def observed(velocity: np.ndarray, load_factor: float):
        power = (1500.0 * np.gradient(velocity / 3.6) + 150.0 + 0.04 * velocity**2) * velocity / 3600.0 * load_factor
        gears = predict_gears(truth, velocity, power, all_feasible(velocity.size, 8))
        return observe_shifting(gears, velocity, power, power, velocity * svr[gears], svr, 0.0, full_load, nedc)

    wltc = np.asarray(cycles.wltc("3b").velocity_kmh, dtype=float)
    loads = {"L": 0.6, "H": 1.6}
    wltp = {vehicle: observed(wltc, load) for vehicle, load in loads.items()}
    together = calibrate_shifting(list(wltp.values()))[0]
    reversed_order = calibrate_shifting(list(reversed(wltp.values())))[0]
    assert np.allclose(together.up_kmh, reversed_order.up_kmh) and np.allclose(together.down_kmh, reversed_order.down_kmh)
    error_alone = error_together = 0.0
    for vehicle, load in loads.items():
        own_nedc = observed(nedc, load)
        error_alone += own_nedc.engine_speed_error_rpm(calibrate_shifting([wltp[vehicle]])[0])
        error_together += own_nedc.engine_speed_error_rpm(together)
    assert error_together < 0.5 * error_alone


def test_tests_of_different_boxes_are_not_calibrated_together():
    from simcore.calibrate.shifting import calibrate_shifting, observe_shifting

    full_load = (np.array([600.0, 6000.0]), np.array([400.0, 400.0]))
    velocity = np.asarray(cycles.wltc("3b").velocity_kmh, dtype=float)
    power = 0.02 * velocity

    def observed(svr: np.ndarray):
        gears = np.where(velocity > 0.0, 1, 0)
        return observe_shifting(gears, velocity, power, power, velocity * svr[gears], svr, 0.0, full_load, velocity)

    six, eight = observed(np.r_[0.0, np.linspace(150.0, 30.0, 6)]), observed(np.r_[0.0, np.linspace(150.0, 25.0, 8)])
    with pytest.raises(ValueError, match="same number of gears"):
        calibrate_shifting([six, eight])


def _throttle_map_gears(velocity_kmh: np.ndarray, power_kw: np.ndarray, lift) -> np.ndarray:
    """The gears of an 8-speed box whose limits are not lines in the load: each up-shift speed is a light-load
    speed times ``lift(power)``, each down-shift speed 0.8 of the up-shift speed below."""
    light_load_up_kmh = (12.0, 22.0, 33.0, 45.0, 58.0, 72.0, 88.0)
    gear, gears = 1, []
    for v, p in zip(velocity_kmh, np.maximum(power_kw, 0.0), strict=True):
        factor = lift(p)
        if v <= 0.0:
            gear = 1
        while v > 0.0 and gear < 8 and v > light_load_up_kmh[gear - 1] * factor:
            gear += 1
        while gear > 1 and v < 0.8 * light_load_up_kmh[gear - 2] * factor:
            gear -= 1
        gears.append(gear)
    return np.array(gears)


@pytest.mark.parametrize("lift, linear", [(lambda p: 1.0 + 0.3 * (1.0 - math.exp(-p / 5.0)), False),
                                          (lambda p: 1.0 + 0.02 * p, True)])
def test_limits_fitted_for_the_nedc_predict_its_gears_where_the_wltp_seconds_alone_extrapolate(lift, linear):
    """A shift map that saturates with the load, as a throttle map does: fitted on the WLTC's seconds alike,
    the lines extrapolate its accelerations to the NEDC's light cruises and put the box in the wrong gear there;
    the seconds weighted to the NEDC's operating classes predict its gears. A map linear in the load is fitted
    either way."""
    from simcore.calibrate.shifting import operating_weights

    wltc_velocity, wltc_power = wltc_with_wheel_power()
    nedc_velocity = np.asarray(cycles.nedc("automatic").velocity_kmh, dtype=float)
    nedc_power = (1500.0 * np.gradient(nedc_velocity / 3.6) + 150.0 + 0.04 * nedc_velocity**2) * nedc_velocity / 3600.0
    truth_wltc = _throttle_map_gears(wltc_velocity, wltc_power, lift)
    truth_nedc = _throttle_map_gears(nedc_velocity, nedc_power, lift)
    svr = np.array([0.0, 150.0, 100.0, 75.0, 58.0, 47.0, 38.0, 31.0, 25.0])
    moving = nedc_velocity > 0.0

    def nedc_speed_error_rpm(weights):
        limits = fit_limits(truth_wltc, wltc_velocity, wltc_power, 8, "GSPV", all_feasible(wltc_velocity.size, 8),
                            1, weights)
        predicted = predict_gears(limits, nedc_velocity, nedc_power, all_feasible(nedc_velocity.size, 8))
        return float(np.mean(np.abs(nedc_velocity[moving] * (svr[predicted[moving]] - svr[truth_nedc[moving]]))))

    plain, weighted = nedc_speed_error_rpm(None), nedc_speed_error_rpm(operating_weights(wltc_velocity, nedc_velocity))
    if linear:
        assert plain < 5.0 and weighted < 5.0
    else:
        assert plain > 100.0
        assert weighted < 0.3 * plain


def test_operating_weights_carry_a_trace_to_the_targets_operating_classes():
    from simcore.calibrate.shifting import operating_class, operating_weights

    velocity = np.asarray(cycles.wltc("3b").velocity_kmh, dtype=float)
    own = operating_weights(velocity, velocity)
    assert np.allclose(own[velocity > 0.0], 1.0) and np.all(own[velocity <= 0.0] == 0.0)
    # A target cruising at 50 km/h: only the trace's steady seconds in the 40-60 km/h band count, and their
    # weights sum to the trace's moving seconds (the target's shares over the trace's).
    target = np.full(100, 50.0)
    weights = operating_weights(velocity, target)
    cruise_class = operating_class(target)[0]
    in_class = (operating_class(velocity) == cruise_class) & (velocity > 0.0)
    assert np.all(weights[~in_class] == 0.0)
    assert weights.sum() == pytest.approx(np.count_nonzero(velocity > 0.0))


def test_a_weighted_stump_counts_each_misclassified_sample_with_its_weight():
    from simcore.calibrate.stumps import best_threshold, best_thresholds

    values = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    exceeds = np.array([False, False, True, False, True, True])
    assert best_threshold(values, exceeds) == 2.5  # one sample misclassified either at 2.5 or at 4.5
    weights = np.array([1.0, 1.0, 1.0, 5.0, 1.0, 1.0])
    assert best_threshold(values, exceeds, weights) == 4.5
    thresholds, misclassified = best_thresholds(values[None, :], exceeds, weights)
    assert thresholds[0] == 4.5 and misclassified[0] == 1.0
