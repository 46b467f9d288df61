"""Type-approval driving cycles: NEDC (manual and automatic traces, R83 manual gear schedule) and WLTC.

Speed traces are 1 Hz package data copied from ``shared/data/cycles`` (see ``simcore/data/README.md``):

* NEDC = 4 × ECE-15 (UDC, 0-780 s) + EUDC (780-1180 s), UNECE R83 Annex 4a, as driven by CO2MPAS;
  the automatic trace replaces the accelerations that contain gear-change pauses by straight lines.
* WLTC class 1, 2, 3a, 3b, UN GTR 15 Annex 1 (phases Low, Medium, High, Extra High; class 1 is
  Low1 + Medium1 + Low1).

Phase integration bounds are the CO2MPAS ``INTEGRATION_TIMES``: NEDC (0, 780, 1180), WLTC
(0, 590, 1023, 1478, 1800), class 1 (0, 590, 1023, 1611). Every bound lies at standstill.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simcore._tables import read_table

NEDC_PHASE_NAMES = ("udc", "eudc")
NEDC_PHASE_BOUNDS_S = (0.0, 780.0, 1180.0)
WLTC_PHASE_NAMES = ("low", "medium", "high", "extra_high")
WLTC_PHASE_BOUNDS_S = (0.0, 590.0, 1023.0, 1478.0, 1800.0)
WLTC_CLASS1_PHASE_NAMES = ("low", "medium", "low_2")
WLTC_CLASS1_PHASE_BOUNDS_S = (0.0, 590.0, 1023.0, 1611.0)

WLTC_CLASSES = ("1", "2", "3a", "3b")
NEDC_GEARBOX_TYPES = ("manual", "automatic", "cvt")

# GTR 15 Annex 1 §2: the class follows the power-to-mass ratio (rated power / mass in running order
# minus driver, W/kg); class 3 is split at a maximum vehicle speed of 120 km/h.
WLTC_CLASS1_MAX_PMR_W_PER_KG = 22.0
WLTC_CLASS2_MAX_PMR_W_PER_KG = 34.0
WLTC_CLASS3B_MIN_VELOCITY_KMH = 120.0
DRIVER_MASS_KG = 75.0
# GTR 15 Annex 1 §8.3: the rotating masses' allowance (3 %) in the power the downscaling checks.
DOWNSCALING_ROTATING_MASS_FACTOR = 1.03
# Below this factor (rounded to three decimals) the cycle is driven unscaled (Sub-Annex 1 §8.3).
DOWNSCALING_MIN_FACTOR = 0.01


@dataclass(frozen=True)
class Downscaling:
    """GTR 15 Annex 1 §8 for one class: the scaled stretch [s] (start, turning point, end), the second
    whose power demand decides, and f_dsc = a1 · r_max + b1 where r_max = P_req / P_rated ≥ r0."""

    start_s: int
    turning_s: int
    end_s: int
    reference_s: int
    r0: float
    a1: float
    b1: float


DOWNSCALING = {
    "1": Downscaling(651, 848, 906, 764, 0.978, 0.680, -0.665),
    "2": Downscaling(1520, 1725, 1742, 1574, 0.866, 0.606, -0.525),
    "3a": Downscaling(1533, 1724, 1762, 1566, 0.867, 0.588, -0.510),
    "3b": Downscaling(1533, 1724, 1762, 1566, 0.867, 0.588, -0.510),
}


@dataclass(frozen=True)
class Cycle:
    """A 1 Hz speed trace with its phases.

    ``phase_bounds_s`` has one more entry than ``phase_names``: phase *i* is integrated over
    ``[phase_bounds_s[i], phase_bounds_s[i + 1]]``. ``gears`` (int, 0 = neutral) and
    ``clutch_disengaged`` (bool, R83 "K" periods: gear engaged, clutch pressed) are the R83 manual
    schedule, present only when asked for. All arrays are read-only.
    """

    name: str
    times_s: np.ndarray
    velocity_kmh: np.ndarray
    phase_names: tuple[str, ...]
    phase_bounds_s: tuple[float, ...]
    gears: np.ndarray | None = None
    clutch_disengaged: np.ndarray | None = None


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def nedc(gearbox_type: str = "manual", n_gears: int | None = None) -> Cycle:
    """The NEDC for a gearbox type.

    ``manual``: the CO2MPAS manual trace; with ``n_gears`` also the UNECE R83 Annex 4a gear schedule
    (k1 = 1, k2 = 2, k5 = top gear). R83 prescribes gears up to 5th; a 5-speed (or smaller) box uses
    the 5-speed schedule with every gear above ``n_gears`` replaced by ``n_gears``; a box with 6 or
    more gears uses the 6-speed schedule (6th in the EUDC 286-370 s cruise), which never exceeds 6th.
    ``automatic`` / ``cvt``: the automatic trace (straight-line accelerations), no gears.

    Raises ``ValueError`` for an unknown gearbox type, for ``n_gears`` with a non-manual gearbox and
    for ``n_gears`` < 1.
    """
    kind = gearbox_type.strip().lower() if isinstance(gearbox_type, str) else gearbox_type
    if kind not in NEDC_GEARBOX_TYPES:
        raise ValueError(f"gearbox_type {gearbox_type!r} is not one of {', '.join(NEDC_GEARBOX_TYPES)}")
    if kind != "manual" and n_gears is not None:
        raise ValueError(
            f"n_gears={n_gears!r}: the NEDC gear schedule exists only for manual gearboxes, "
            f"not for gearbox_type {gearbox_type!r}"
        )
    if n_gears is not None and (isinstance(n_gears, bool) or not isinstance(n_gears, int | np.integer) or n_gears < 1):
        raise ValueError(f"n_gears={n_gears!r} must be a whole number of gears >= 1")
    table = read_table("nedc.csv" if kind == "manual" else "nedc_automatic.csv")
    gears = clutch_disengaged = None
    if n_gears is not None:
        schedule = read_table("nedc_manual_gears.csv")
        column = "gear_6speed" if n_gears >= 6 else "gear_5speed"
        gears = _read_only(np.minimum(schedule[column], n_gears).astype(int))
        clutch_disengaged = _read_only(schedule["clutch_disengaged"] == 1)
    return Cycle(
        name="NEDC",
        times_s=table["time_s"],
        velocity_kmh=table["velocity_kmh"],
        phase_names=NEDC_PHASE_NAMES,
        phase_bounds_s=NEDC_PHASE_BOUNDS_S,
        gears=gears,
        clutch_disengaged=clutch_disengaged,
    )


def _normalised_wltc_class(wltc_class: str) -> str:
    if not isinstance(wltc_class, str):
        raise ValueError(f"wltc_class {wltc_class!r} is not one of {', '.join(WLTC_CLASSES)}")
    text = wltc_class.strip().lower().removeprefix("class").strip(" _-")
    if text not in WLTC_CLASSES:
        raise ValueError(
            f"wltc_class {wltc_class!r} is not one of {', '.join(WLTC_CLASSES)} "
            "(optionally prefixed 'class', e.g. 'class3b')"
        )
    return text


def wltc(wltc_class: str = "3b") -> Cycle:
    """The full (not downscaled) WLTC of a class: ``"1"``, ``"2"``, ``"3a"``, ``"3b"`` (or ``"class3b"``).

    Raises ``ValueError`` naming the value for anything else.
    """
    key = _normalised_wltc_class(wltc_class)
    table = read_table(f"wltc_class{key}.csv")
    names, bounds = (
        (WLTC_CLASS1_PHASE_NAMES, WLTC_CLASS1_PHASE_BOUNDS_S)
        if key == "1"
        else (WLTC_PHASE_NAMES, WLTC_PHASE_BOUNDS_S)
    )
    return Cycle(
        name=f"WLTC class {key}",
        times_s=table["time_s"],
        velocity_kmh=table["velocity_kmh"],
        phase_names=names,
        phase_bounds_s=bounds,
    )


def wltc_class(power_to_mass_w_per_kg: float, max_velocity_kmh: float) -> str:
    """The WLTC class of a vehicle (UN GTR 15 Annex 1 §2).

    Class 1: PMR <= 22 W/kg; class 2: 22 < PMR <= 34 W/kg; class 3: PMR > 34 W/kg, subdivided into
    3a (v_max < 120 km/h) and 3b (v_max >= 120 km/h). PMR = rated power / (mass in running order −
    75 kg driver), W/kg.
    """
    for field_name, value in (
        ("power_to_mass_w_per_kg", power_to_mass_w_per_kg),
        ("max_velocity_kmh", max_velocity_kmh),
    ):
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"{field_name}={value!r} must be a positive finite number")
    if power_to_mass_w_per_kg <= WLTC_CLASS1_MAX_PMR_W_PER_KG:
        return "1"
    if power_to_mass_w_per_kg <= WLTC_CLASS2_MAX_PMR_W_PER_KG:
        return "2"
    return "3a" if max_velocity_kmh < WLTC_CLASS3B_MIN_VELOCITY_KMH else "3b"


def power_to_mass_ratio_w_per_kg(rated_power_kw: float, mass_in_running_order_kg: float) -> float:
    """PMR [W/kg]: rated power over the mass in running order without the 75 kg driver (GTR 15 Annex 1 §2)."""
    return rated_power_kw * 1000.0 / max(mass_in_running_order_kg - DRIVER_MASS_KG, 1.0)


def downscaling_factor(
    wltc_class: str, rated_power_kw: float, test_mass_kg: float, f0_n: float, f1_n_per_kmh: float, f2_n_per_kmh2: float
) -> float:
    """f_dsc of GTR 15 Annex 1 §8.3 for a vehicle on its class's cycle (0 when the cycle is not scaled).

    The decisive power demand is the road load plus 1.03 × the inertia force at the class's reference
    second, P_req [kW] = (f0·v + f1·v² + f2·v³ + 1.03 · TM · a · v) / 3600 (v in km/h, a in m/s²);
    r_max = P_req / P_rated. f_dsc is rounded to three decimals and applied only above 0.01.
    """
    key = _normalised_wltc_class(wltc_class)
    rule = DOWNSCALING[key]
    trace = wltc(key).velocity_kmh
    v = float(trace[rule.reference_s])
    a = float(trace[rule.reference_s + 1] - trace[rule.reference_s]) / 3.6
    required_kw = (
        f0_n * v + f1_n_per_kmh * v**2 + f2_n_per_kmh2 * v**3 + DOWNSCALING_ROTATING_MASS_FACTOR * test_mass_kg * a * v
    ) / 3600.0
    ratio = required_kw / rated_power_kw
    factor = round(rule.a1 * ratio + rule.b1, 3) if ratio >= rule.r0 else 0.0
    return factor if factor > DOWNSCALING_MIN_FACTOR else 0.0


def downscaled(cycle: Cycle, wltc_class: str, factor: float) -> Cycle:
    """The class's WLTC with its scaled stretch slowed by ``factor`` (GTR 15 Annex 1 §8.2).

    Up to the turning point each second's acceleration is reduced by (1 − f_dsc); after it the
    deceleration is stretched so the trace meets the original again at the end of the stretch:
    v_{i+1} = v_i + a_i · (1 − f_dsc) · 3.6 up to the turning point, then v_{i+1} = v_i + a_i · f_corr · 3.6
    with f_corr = (v_dsc,turn − v_end) / (v_turn − v_end). ``factor`` 0 returns the cycle unchanged.
    """
    if factor <= 0.0:
        return cycle
    rule = DOWNSCALING[_normalised_wltc_class(wltc_class)]
    original = np.asarray(cycle.velocity_kmh, dtype=float)
    steps = np.diff(original)
    velocity = original.copy()
    start, turn, end = rule.start_s, rule.turning_s, rule.end_s
    velocity[start + 1 : turn + 1] = original[start] + np.cumsum(steps[start:turn] * (1.0 - factor))
    correction = (velocity[turn] - original[end]) / (original[turn] - original[end])
    velocity[turn + 1 : end + 1] = velocity[turn] + np.cumsum(steps[turn:end] * correction)
    return Cycle(
        name=f"{cycle.name} downscaled f_dsc={factor:.3f}",
        times_s=cycle.times_s,
        velocity_kmh=_read_only(velocity),
        phase_names=cycle.phase_names,
        phase_bounds_s=cycle.phase_bounds_s,
    )


def phase_integral_weights(times_s: np.ndarray, phase_bounds_s: tuple[float, ...]) -> np.ndarray:
    """The matrix W [s] (phases × samples) with W @ rate = ``phase_integrals(times_s, rate, phase_bounds_s)``: the
    same trapezoids, as one product for the many series a calibration integrates over the same phases."""
    times = np.asarray(times_s, dtype=float)
    _check_phase_trace(times, times, phase_bounds_s)
    steps = np.diff(times)
    running = np.zeros((len(phase_bounds_s), times.size))
    for row, bound in zip(running, phase_bounds_s, strict=True):
        k = min(int(np.searchsorted(times, bound, side="right")) - 1, times.size - 2)
        fraction = (bound - times[k]) / steps[k]
        row[:k] += 0.5 * steps[:k]
        row[1:k + 1] += 0.5 * steps[:k]
        row[k:k + 2] += 0.5 * fraction * steps[k]
    return np.diff(running, axis=0)


def phase_integrals(times_s: np.ndarray, rate: np.ndarray, phase_bounds_s: tuple[float, ...]) -> np.ndarray:
    """Trapezoidal integral of ``rate`` (a quantity per second) over each phase, e.g. g/s → g.

    The running trapezoidal integral is evaluated at the bounds by linear interpolation, so bounds
    between samples are allowed; phase *i* spans ``[phase_bounds_s[i], phase_bounds_s[i + 1]]``.
    Raises ``ValueError`` for mismatched lengths, non-increasing bounds or bounds outside the trace.
    """
    times = np.asarray(times_s, dtype=float)
    values = np.asarray(rate, dtype=float)
    bounds = _check_phase_trace(times, values, phase_bounds_s)
    step_integrals = 0.5 * (values[1:] + values[:-1]) * np.diff(times)
    running_integral = np.concatenate(([0.0], np.cumsum(step_integrals)))
    return np.diff(np.interp(bounds, times, running_integral))


def _check_phase_trace(times: np.ndarray, values: np.ndarray, phase_bounds_s: tuple[float, ...]) -> np.ndarray:
    """The bounds as an array, once a 1-D trace, a series of its shape and the bounds are checked: mismatched
    lengths, non-increasing bounds or bounds outside the trace raise ``ValueError``."""
    bounds = np.asarray(phase_bounds_s, dtype=float)
    if times.ndim != 1 or values.shape != times.shape:
        raise ValueError(
            f"rate has shape {values.shape} but times_s has shape {times.shape}: they must be equal 1-D"
        )
    if bounds.size < 2 or np.any(np.diff(bounds) <= 0):
        raise ValueError(f"phase_bounds_s {tuple(phase_bounds_s)} must be >= 2 strictly increasing times")
    if bounds[0] < times[0] or bounds[-1] > times[-1]:
        raise ValueError(
            f"phase_bounds_s {tuple(phase_bounds_s)} must lie within the trace "
            f"[{times[0]:g}, {times[-1]:g}] s"
        )
    return bounds


def phase_distances_km(
    times_s: np.ndarray, velocity_kmh: np.ndarray, phase_bounds_s: tuple[float, ...]
) -> np.ndarray:
    """Distance driven in each phase, km: trapezoidal integral of v [km/h] / 3600 over time [s]."""
    return phase_integrals(times_s, np.asarray(velocity_kmh, dtype=float) / 3600.0, phase_bounds_s)
