"""Cycles against the regulation's figures (distances, durations, speeds, R83 gear schedule)."""

import hashlib
import json

import numpy as np
import pytest
from helpers.shared_data import SHARED_DATA

from simcore import cycles
from simcore._tables import data_file_bytes

# Distances [km] per regulatory phase, from shared/data/cycles/README.md (4-decimal rounding).
NEDC_MANUAL_KM = {"udc": 4 * 1.0183, "eudc": 6.9549}
NEDC_AUTOMATIC_KM = {"udc": 4 * 1.0057, "eudc": 6.9139}
WLTC_PHASE_KM = {
    "1": (3.3301, 4.7674, 3.3301),
    "2": (3.1006, 4.7373, 6.7918, 8.0194),
    "3a": (3.0945, 4.7210, 7.1239, 8.2541),
    "3b": (3.0945, 4.7559, 7.1617, 8.2541),
}
WLTC_MAX_VELOCITY_KMH = {"1": 64.4, "2": 123.1, "3a": 131.3, "3b": 131.3}
# Sum of the 1 Hz speeds per phase [km/h], the checksums published with the JRC `wltp` package.
WLTC_3B_PHASE_SPEED_SUMS_KMH = (11140.3, 17121.2, 25782.2, 29714.9)
WLTC_SPEED_SUMS_KMH = {"2": 81536.9, "3a": 83496.9, "3b": 83758.6}

# shared/ lies beside the repository (in a session and in CI alike).
SHARED_CYCLE_CHECKS = [SHARED_DATA / "cycles" / "cycle_checks.json"]


def distances(cycle: cycles.Cycle) -> np.ndarray:
    return cycles.phase_distances_km(cycle.times_s, cycle.velocity_kmh, cycle.phase_bounds_s)


def test_nedc_manual_distance_is_11_03_km_with_udc_and_eudc():
    cycle = cycles.nedc("manual")
    assert cycle.phase_names == ("udc", "eudc")
    assert cycle.phase_bounds_s == (0, 780, 1180)
    assert distances(cycle).sum() == pytest.approx(11.0282, abs=5e-5)
    assert distances(cycle) == pytest.approx([NEDC_MANUAL_KM["udc"], NEDC_MANUAL_KM["eudc"]], abs=2e-4)
    assert cycle.gears is None and cycle.clutch_disengaged is None


@pytest.mark.parametrize("gearbox_type", ["automatic", "cvt", "Automatic"])
def test_nedc_automatic_trace_is_shorter(gearbox_type):
    cycle = cycles.nedc(gearbox_type)
    assert distances(cycle).sum() == pytest.approx(10.9367, abs=5e-5)
    assert distances(cycle) == pytest.approx([NEDC_AUTOMATIC_KM["udc"], NEDC_AUTOMATIC_KM["eudc"]], abs=2e-4)
    assert cycle.gears is None


@pytest.mark.parametrize("gearbox_type", ["manual", "automatic"])
def test_nedc_duration_speed_and_sampling(gearbox_type):
    cycle = cycles.nedc(gearbox_type)
    assert cycle.times_s[0] == 0 and cycle.times_s[-1] == 1180
    assert np.all(np.diff(cycle.times_s) == 1.0)
    assert cycle.velocity_kmh.max() == 120.0
    # ECE-15 peaks at 50 km/h; EUDC holds 120 km/h.
    assert cycle.velocity_kmh[:781].max() == 50.0
    assert np.all(cycle.velocity_kmh[np.asarray(cycle.phase_bounds_s, dtype=int)] == 0)


@pytest.mark.parametrize("wltc_class", ["1", "2", "3a", "3b"])
def test_wltc_phase_distances_durations_and_max_speed(wltc_class):
    cycle = cycles.wltc(wltc_class)
    assert cycle.name == f"WLTC class {wltc_class}"
    expected_km = WLTC_PHASE_KM[wltc_class]
    assert distances(cycle) == pytest.approx(expected_km, abs=5e-5)
    assert cycle.velocity_kmh.max() == WLTC_MAX_VELOCITY_KMH[wltc_class]
    assert np.all(np.diff(cycle.times_s) == 1.0) and cycle.times_s[0] == 0
    assert np.diff(cycle.phase_bounds_s) == pytest.approx(
        (590, 433, 588) if wltc_class == "1" else (590, 433, 455, 322)
    )
    assert cycle.times_s[-1] == cycle.phase_bounds_s[-1]
    assert np.all(cycle.velocity_kmh[np.asarray(cycle.phase_bounds_s, dtype=int)] == 0)


def test_wltc_3b_distance_is_23_27_km_and_matches_published_checksums():
    cycle = cycles.wltc("3b")
    assert cycle.phase_names == ("low", "medium", "high", "extra_high")
    assert distances(cycle).sum() == pytest.approx(23.2663, abs=5e-5)
    sample_phase_ends = (590, 1023, 1478, 1801)
    phase_sums = np.add.reduceat(cycle.velocity_kmh, (0,) + sample_phase_ends[:-1])
    assert phase_sums == pytest.approx(WLTC_3B_PHASE_SPEED_SUMS_KMH, abs=0.05)


@pytest.mark.parametrize("wltc_class", ["2", "3a", "3b"])
def test_wltc_speed_sum_checksums(wltc_class):
    assert cycles.wltc(wltc_class).velocity_kmh.sum() == pytest.approx(
        WLTC_SPEED_SUMS_KMH[wltc_class], abs=0.05
    )


def test_wltc_class1_repeats_low_phase():
    cycle = cycles.wltc("1")
    assert cycle.phase_names == ("low", "medium", "low_2")
    assert cycle.times_s[-1] == 1611
    np.testing.assert_array_equal(cycle.velocity_kmh[1023:], cycle.velocity_kmh[1:590])


@pytest.mark.parametrize("spelling", ["3b", "class3b", "Class 3B", " class_3b "])
def test_wltc_accepts_class_spellings(spelling):
    assert cycles.wltc(spelling).name == "WLTC class 3b"


@pytest.mark.parametrize("bad", ["4", "3c", "", "class", "3", 3])
def test_wltc_rejects_unknown_class_naming_it(bad):
    with pytest.raises(ValueError, match=repr(bad).replace("(", r"\(")):
        cycles.wltc(bad)


def test_nedc_rejects_unknown_gearbox_and_bad_gear_counts():
    with pytest.raises(ValueError, match="'planetary'"):
        cycles.nedc("planetary")
    with pytest.raises(ValueError, match="n_gears=0"):
        cycles.nedc("manual", 0)
    with pytest.raises(ValueError, match="n_gears=5.5"):
        cycles.nedc("manual", 5.5)
    with pytest.raises(ValueError, match="only for manual"):
        cycles.nedc("automatic", 5)


# ---- R83 Annex 4a manual gear schedule, written from the table in shared/data/cycles/README.md ----
# (start s, end s, gear, clutch disengaged) relative to the start of each ECE-15 / of the EUDC.
ECE15_SCHEDULE = [
    (0, 6, 0, False),
    (6, 11, 1, True),
    (11, 25, 1, False),
    (25, 28, 1, True),
    (28, 44, 0, False),
    (44, 49, 1, True),
    (49, 55, 1, False),
    (55, 93, 2, False),
    (93, 96, 2, True),
    (96, 112, 0, False),
    (112, 117, 1, True),
    (117, 123, 1, False),
    (123, 134, 2, False),
    (134, 177, 3, False),
    (177, 185, 2, False),
    (185, 188, 2, True),
    (188, 195, 0, False),
]
TOP = "top"
EUDC_SCHEDULE = [
    (0, 20, 1, True),
    (20, 26, 1, False),
    (26, 37, 2, False),
    (37, 47, 3, False),
    (47, 61, 4, False),
    (61, 115, 5, False),
    (115, 201, 4, False),
    (201, 286, 5, False),
    (286, 370, TOP, False),
    (370, 380, TOP, True),
    (380, 400, 0, False),
]


def expected_schedule(top_gear: int) -> list[tuple[float, float, int, bool]]:
    absolute = []
    for ece_start in (0, 195, 390, 585):
        absolute += [(ece_start + s, ece_start + e, g, k) for s, e, g, k in ECE15_SCHEDULE]
    absolute += [(780 + s, 780 + e, top_gear if g == TOP else g, k) for s, e, g, k in EUDC_SCHEDULE]
    return absolute


def assert_follows_schedule(cycle: cycles.Cycle, schedule, max_gear: int) -> None:
    """Inside every interval the sample must carry that interval's state; a sample exactly at a
    change instant may carry either neighbouring state (R83 tolerance ±1 s)."""
    for start, end, gear, clutch in schedule:
        expected_gear = min(gear, max_gear)
        inside = (cycle.times_s > start) & (cycle.times_s < end)
        assert np.all(cycle.gears[inside] == expected_gear), (start, end, gear)
        assert np.all(cycle.clutch_disengaged[inside] == clutch), (start, end, clutch)
    boundaries = {start for start, *_ in schedule} | {end for _, end, *_ in schedule}
    for time in boundaries:
        neighbours = [
            (min(gear, max_gear), clutch) for start, end, gear, clutch in schedule if start <= time <= end
        ]
        state = (cycle.gears[int(time)], bool(cycle.clutch_disengaged[int(time)]))
        assert state in neighbours, (time, state, neighbours)


@pytest.mark.parametrize(("n_gears", "top_gear"), [(5, 5), (6, 6), (7, 6)])
def test_nedc_gear_schedule_equals_r83_table(n_gears, top_gear):
    cycle = cycles.nedc("manual", n_gears)
    assert cycle.gears.dtype.kind == "i" and cycle.clutch_disengaged.dtype == bool
    assert_follows_schedule(cycle, expected_schedule(top_gear), max_gear=n_gears)


def test_nedc_gear_schedule_spot_checks():
    five, six = cycles.nedc("manual", 5), cycles.nedc("manual", 6)
    for cycle in (five, six):
        assert np.all(cycle.gears[56:94] == 2)  # ECE 55-93 s in 2nd
        assert np.all(cycle.gears[780 + 62 : 780 + 116] == 5)  # EUDC 61-115 s in 5th
        np.testing.assert_array_equal(cycle.velocity_kmh, cycles.nedc("manual").velocity_kmh)
    assert np.all(six.gears[780 + 287 : 780 + 371] == 6)
    assert np.all(five.gears[780 + 287 : 780 + 371] == 5)


def test_nedc_gear_schedule_for_small_gearboxes_uses_the_top_gear():
    five, four = cycles.nedc("manual", 5), cycles.nedc("manual", 4)
    assert four.gears.max() == 4
    np.testing.assert_array_equal(four.gears, np.minimum(five.gears, 4))
    assert_follows_schedule(four, expected_schedule(5), max_gear=4)


def test_cycle_arrays_are_read_only_and_cache_stays_intact():
    cycle = cycles.nedc("manual", 6)
    for array in (cycle.times_s, cycle.velocity_kmh, cycle.gears, cycle.clutch_disengaged):
        with pytest.raises(ValueError):
            array[100] = 99
    assert cycles.wltc("3b").velocity_kmh.max() == 131.3


def test_phase_integrals_of_a_constant_is_duration_times_constant():
    times = np.arange(0.0, 101.0)
    rate = np.full_like(times, 2.5)
    np.testing.assert_allclose(
        cycles.phase_integrals(times, rate, (0, 10, 55.5, 100)), [25.0, 113.75, 111.25]
    )


def test_phase_integrals_of_a_linear_rate():
    times = np.arange(0.0, 21.0)
    # ∫ t dt over [0, 10] = 50 and over [10, 20] = 150, exact for trapezoids.
    np.testing.assert_allclose(cycles.phase_integrals(times, times, (0, 10, 20)), [50.0, 150.0])


@pytest.mark.parametrize("bounds", [(0, 589, 1022, 1477, 1800), (0.0, 589.5, 1022.25, 1800.0), (3.2, 780.0, 1180.0)])
def test_the_phase_integral_weights_integrate_as_the_trapezoids_do(bounds):
    """One product with the weights gives each phase's integral, bounds between samples and uneven steps included."""
    rng = np.random.default_rng(5)
    for times in (np.arange(0.0, 1801.0), np.concatenate(([0.0], np.cumsum(rng.uniform(0.5, 1.5, 2400))))):
        rates = rng.random((3, times.size))
        weights = cycles.phase_integral_weights(times, bounds)
        for rate in rates:
            np.testing.assert_allclose(weights @ rate, cycles.phase_integrals(times, rate, bounds), rtol=1e-12)


def test_the_phase_integral_weights_refuse_what_the_integrals_refuse():
    with pytest.raises(ValueError, match="within"):
        cycles.phase_integral_weights(np.arange(11.0), (0, 11))


@pytest.mark.parametrize(
    ("rate_length", "bounds", "message"),
    [(10, (0, 5), "shape"), (11, (0, 11), "within"), (11, (5, 5), "increasing"), (11, (3,), "increasing")],
)
def test_phase_integrals_rejects_bad_input(rate_length, bounds, message):
    with pytest.raises(ValueError, match=message):
        cycles.phase_integrals(np.arange(11.0), np.ones(rate_length), bounds)


@pytest.mark.parametrize(
    ("pmr", "v_max", "expected"),
    [
        (10.0, 90.0, "1"),
        (22.0, 130.0, "1"),
        (22.01, 130.0, "2"),
        (34.0, 150.0, "2"),
        (34.01, 119.9, "3a"),
        (34.01, 120.0, "3b"),
        (80.0, 250.0, "3b"),
    ],
)
def test_wltc_class_boundaries_gtr15(pmr, v_max, expected):
    assert cycles.wltc_class(pmr, v_max) == expected


@pytest.mark.parametrize(
    ("pmr", "v_max", "field"), [(0.0, 120.0, "power_to_mass"), (40.0, float("nan"), "max_velocity")]
)
def test_wltc_class_rejects_bad_input(pmr, v_max, field):
    with pytest.raises(ValueError, match=field):
        cycles.wltc_class(pmr, v_max)


def test_power_to_mass_ratio_leaves_out_the_driver():
    assert cycles.power_to_mass_ratio_w_per_kg(85.0, 1325.0) == pytest.approx(85_000.0 / 1250.0)


def test_downscaling_factor_follows_the_decisive_power_demand():
    # Class 3 decides at 1566 s: 111.9 km/h, 0.5 m/s². P_req = (120·111.9 + 0.5·111.9² + 0.03·111.9³
    # + 1.03·1300·0.5·111.9) / 3600 = 37.96 kW; r_max = 0.949 ≥ 0.867, f_dsc = 0.588·0.949 − 0.510 = 0.048.
    assert cycles.downscaling_factor("3b", 40.0, 1300.0, 120.0, 0.5, 0.03) == 0.048
    # r_max below r0: the cycle is driven unscaled.
    assert cycles.downscaling_factor("3b", 100.0, 1300.0, 120.0, 0.5, 0.03) == 0.0
    # 43 kW: r_max = 0.883 ≥ r0 but f_dsc = 0.009 ≤ 0.01, not applied; 42 kW: r_max = 0.904, f_dsc = 0.021.
    assert cycles.downscaling_factor("3b", 43.0, 1300.0, 120.0, 0.5, 0.03) == 0.0
    assert cycles.downscaling_factor("3b", 42.0, 1300.0, 120.0, 0.5, 0.03) == 0.021


@pytest.mark.parametrize("factor", [0.05, 0.2])
def test_downscaling_slows_only_the_scaled_stretch_and_rejoins_the_trace(factor):
    original = cycles.wltc("3b")
    scaled = cycles.downscaled(original, "3b", factor)
    rule = cycles.DOWNSCALING["3b"]
    np.testing.assert_array_equal(scaled.velocity_kmh[: rule.start_s + 1], original.velocity_kmh[: rule.start_s + 1])
    np.testing.assert_allclose(scaled.velocity_kmh[rule.end_s :], original.velocity_kmh[rule.end_s :], atol=1e-9)
    # Up to the turning point every acceleration is cut by (1 − f_dsc).
    stretch = slice(rule.start_s, rule.turning_s)
    np.testing.assert_allclose(
        np.diff(scaled.velocity_kmh)[stretch], (1.0 - factor) * np.diff(original.velocity_kmh)[stretch], atol=1e-9
    )
    assert scaled.velocity_kmh.max() < original.velocity_kmh.max()
    assert np.all(scaled.velocity_kmh <= original.velocity_kmh + 1e-9)
    assert cycles.downscaled(original, "3b", 0.0) is original


def test_shipped_cycle_files_match_shared_checksums():
    checks_path = next((path for path in SHARED_CYCLE_CHECKS if path.exists()), None)
    if checks_path is None:
        pytest.skip("shared/data/cycles/cycle_checks.json not present")
    checks = json.loads(checks_path.read_text())
    shipped = ["nedc.csv", "nedc_automatic.csv", "nedc_manual_gears.csv"] + [
        f"wltc_class{name}.csv" for name in cycles.WLTC_CLASSES
    ]
    for file_name in shipped:
        assert hashlib.sha256(data_file_bytes(file_name)).hexdigest() == checks[file_name]["sha256"], (
            file_name
        )
