"""Calibration of the extended Willans parameters on the WLTP bag values (and the OBD engine load).

The fit is a maximum a posteriori estimate: one weighted least-squares problem over the parameters with

* the measured bags: each phase's simulated CO2 against its bag, within the bags' measurement uncertainty;
* the OBD engine load, where given and where it reads as a fuel flow (below): within each phase the bag is
  apportioned second by second along the fuel flow the signal stands for, which rebuilds the instantaneous
  CO2; the simulated CO2 is fitted to it over blocks of a few seconds, with an uncertainty that leaves the
  bags in charge of the totals;
* without a usable load signal, the declared hot idle consumption continued by the warm map at idle speed,
  where the bags agree with that continuity (below);
* a prior per parameter (``co2_priors``): its engine-type value and a width saying how far the data may
  move it cheaply.

What an engine-load column means depends on the car: the official demo files carry a column proportional to
the fuel rate; an OBD *calculated load* (SAE J1979 PID 0x04) is the air or fuel per stroke over a maximum: over
one fixed maximum the fuel rate is that load times the engine speed; over the full-load charge at the current
speed, as the standard defines it, the fuel rate is that load times the full-load fuel rate at that speed (the
prior map's at the full-load curve); a percent-torque signal is the brake torque over the full-load torque,
which says nothing about fuel the power model does not already know. A column may carry an offset (an affine
signal, not zero at zero fuel): it is zeroed on the seconds the engine cuts its fuel (``load_signal_zero_pct``).
A logger's column may run a second or two late against the dyno's series: each reading is first aligned on its
best-correlating lag (``MAX_LOAD_SIGNAL_LAG_S``, ``load_signal_lag_s``). The column is read
in each fuel form (``LOAD_SIGNAL_FORMS``) and kept in the form the evidence supports: the fitted map must
explain the rebuilt CO2 block by block (``MIN_LOAD_SIGNAL_R2``), and the rebuilt CO2 at idle must agree with
the declared hot idle consumption (``IDLE_AGREEMENT_RATIO``), the one operating point measured apart, raised
where the engine idles cold as the map fitted on the reading raises it. A start-stop engine idles warm for a
second or two in a whole test: its idle seconds are the cold ones before the system allows a stop.
A column that agrees in no form is left out, and the calibration says so (``LoadSignalReading``); one that agrees
is weighed once more by the NEDC it predicts against the bags' own (``simcore.correlate``), so the bags-only fits
are made beside it. A wrong
reading would shape the map after a signal that is not the fuel flow, and a bags-only fit is accurate. So is a
column whose idle cannot be judged (no declared idle consumption, ``MIN_IDLE_SAMPLES``): the R² alone does not
tell a percent-torque column read per revolution from a calculated load.

The continuity of the warm map at idle is a hypothesis, not a fact: some engines idle on a separate branch
of their control, well below their driving map. It is kept where the bags allow it: the fit with it is
compared with the fit without it, and dropped where it costs more than a 95 % likelihood-ratio test of one
constraint allows (``IDLE_CONTINUITY_CHI2_95``); forcing it there is what made the bags miss their check.
With the continuity the map's curvature ``a2`` is fitted too (``CONTINUITY_CURVATURE_SIGMA``): the map fitted
on the bags with its curvature held reaches the idle above the declared consumption on every dev vehicle (by 1 to
45 %, WLTP-H), and the gasoline manuals that miss it most over-predicted their UDC most (+2.4 to +5.9 % at 12 to
37 % above, +1.3 % at 8 %, −5.2 % at 1 %).

Without a usable load signal the map's speed shape is a prior, and the development sets hold two families of
engines (``simcore.co2.initial_co2_parameters``): the blend of both that the dev generator's engines follow, and the
official tool's own maps. The bags are fitted under each, and each is weighed by its posterior on the bags of the
family's tests (the same engine in each; ``shape_family_weights``), the prior odds set so that the two weigh the same
where the official map fits better by a 95 % test of one degree of freedom (``SHAPE_FAMILY_CHI2_95``; the heavier
one is the map reported, ``choose_shape_family``), each test's evidence divided by the dispersion of its better
fit where its bags scatter beyond their stated uncertainty (``shape_evidence``). The NEDC is the weighted mean of
both maps' predictions (``simcore.uncertainty.shape_mixture``): a hard choice made bags within their noise jump the
NEDC by the whole gap between the maps (case-013's noise-free bags, within 0.4 % of its measured ones, take the
official map and its NEDC 4.6 % lower); weighed, the dev values' σ falls from 1.51 to 1.44 % and the official
tool's 3 vehicles without their load signal go from −0.23, +0.64, +1.49 % to −0.14, +0.80, +0.51 %. On those 3
the official map fits better by 6.7 to 9.8 in the objective, 2.3 to 9.8 as evidence:
jrc-demo-0 gives it 0.95 (its NEDC −0.14 %, the blend's +1.78 %), the other two 0.31 and 0.46; the 24 dev
families give the blend 0.5 to 1 (3 of them would take the official map on the objective alone: case-013 H from +0.60
to −4.06 %); on simcore's own round trips with 0.5 % bag noise 1 of 36 single tests of the blend's or the
indicated map's engines takes the official map (a family sums the evidence of its tests).

With four bags the levels (efficiency ``a``, friction ``l``, cold exponent ``t``) are fitted and the shape
terms held at their priors; with the engine load the speed and load shape of the map is seen within the
phases and is fitted too. How far the data moved a
term is its posterior width against its prior width (``CO2Fit.identification``), from the covariance of
the final fit (the inverse of JᵀJ of the weighted residuals).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from simcore.calibrate.solvers import bounded_least_squares
from simcore.co2 import (
    CO2Parameters,
    EngineMapContext,
    co2_rate_g_s,
    fuel_rate_and_gradient_at_points_g_s,
    fuel_rate_at_points_g_s,
    fuel_rate_g_s,
    operating_points,
    temperature_ratio,
)
from simcore.cycles import phase_distances_km, phase_integral_weights, phase_integrals

# Bounds of the parameters. A bound of 0 is the physical sign of a term (friction is a loss, the efficiency
# does not rise with load, a cold engine does not burn less): a fit may rest there. At any other bound the
# fit is compensating for bad data or a structure it lacks, and the calibration fails its check.
BOUNDS: dict[str, tuple[float, float]] = {
    "a": (0.2, 0.65),
    "b": (-0.05, 0.1),
    "c": (-0.012, 0.012),
    "a2": (-0.02, 0.0),
    "l": (-6.0, 0.0),
    "l1": (-1.0, 1.0),
    "l2": (-0.05, 0.0),
    "t": (0.0, 8.0),
}
# The bags' measurement uncertainty (1 σ, relative): a spread of ±0.5 % is a standard deviation of about
# 0.3 %. Fitting the bags more tightly than that fits their noise.
BAG_SIGMA_RELATIVE = 0.003
# The rebuilt CO2 is compared with the model over blocks of this many seconds: the load signal and the
# dyno velocity (from which the model's power follows) each carry a second or two of lag and jitter, which
# would otherwise be fitted; the map's speed and load shape varies over tens of seconds.
LOAD_BLOCK_S = 5.0
# A logger's engine-load column may run a few seconds late against the dyno's series (its own sampling and
# transport delay); it is aligned on the whole-second lag, within this many seconds, that correlates its fuel flow
# best with the prior map's fuel flow along the test's power and speed, before it is read. Two seconds of lag
# otherwise take a right reading below ``MIN_LOAD_SIGNAL_R2`` (on the shared official vehicles), and the
# calibration does without the column.
MAX_LOAD_SIGNAL_LAG_S = 5
# Below its motoring drag a running engine in gear cuts its fuel (the prior map burns nothing there): a column that
# stands for the fuel flow reads zero on those seconds (every official demo column, in every form, reads exactly 0 on
# each of its 113-267 such seconds of a WLTP), and a column that reads otherwise there carries an offset, subtracted
# before it is read: its median over those seconds, where there are at least this many (a few seconds at the edges of
# a cut-off, where the prior map and the engine disagree, do not move a median).
MIN_FUEL_CUT_SAMPLES = 20
# The rebuilt CO2 of one block against the model (1 σ, relative to the phase's mean per block): the load
# signal is a proxy of the fuel flow, not a measurement of it.
BLOCK_SIGMA_RELATIVE = 0.15
# The fuel flows an engine-load column may stand for: the load itself (a signal proportional to the fuel
# rate, as in the official demo files), the load times the engine speed (a calculated load over a fixed maximum:
# fuel per stroke), or the load times the full-load fuel rate at that speed (a calculated load over the full-load
# charge at the current speed, SAE J1979's definition).
LOAD_SIGNAL_FORMS = ("fuel_rate", "fuel_per_revolution", "full_load_fuel_share")
# ``co2_fits``' name of the fit a reading of the load column shaped (the others are named by shape family).
LOAD_SIGNAL_FIT = "load_signal"
# A reading of the load column is kept only where the fitted map explains this share of the rebuilt CO2's
# block-to-block variance. The right reading of the shared files explains 0.9985-0.9994, a wrong one 0.960-0.997
# (``co2ta constants`` prints them per set): the idle below rejects every wrong one, so this limit is the map's
# agreement with a column of the right form: the official demo files whose own fuel columns fit 0.9916 and 0.9948
# come out worse read (−2.49 and −5.37 % with the limit at 0.99, against −1.21 and −3.91 % without them). A
# noisier true signal that falls below is left out and the bags alone decide, which is accurate, while a column
# kept shapes the map after it.
MIN_LOAD_SIGNAL_R2 = 0.995
# The rebuilt CO2 at idle over what the declared hot idle consumption gives there (raised while the engine is cold,
# and with its idle speed, as the map fitted on the reading raises it: ``simcore.co2``) must lie within this ratio
# of 1 (either way): a right reading of the shared files gives 0.97-1.09, a wrong one 0.04-0.33 (percent torque),
# 0.49-0.53 (a fuel rate read per revolution), 1.72-1.77 (fuel per revolution read as a fuel rate) or 0.23-0.55 (a
# fuel rate or fuel per revolution read over the full-load charge: the full-load fuel is lowest at idle). The declared
# idle consumption is itself a measurement with its own conditions (balanced battery, hot engine): a 30 %
# disagreement is beyond what those explain. Judged on the warm idle alone, a start-stop engine had too few
# seconds, and a percent-torque column read per revolution passed on its R² (0.998) alone.
IDLE_AGREEMENT_RATIO = 1.3
# Idle seconds needed for the idle agreement to be judged. Where it cannot be judged (fewer, or no declared idle
# consumption) the column is left out: the R² alone cannot tell a percent-torque column read per revolution
# (0.998 on an official demo vehicle without its declared idle: the NEDC 3.8 % off) from a calculated load (0.992-0.9995).
MIN_IDLE_SAMPLES = 10
# Without the engine load, the warm map at idle speed, driving the idle's own loads (the auxiliaries and the
# alternator supplying the electric load: the battery is balanced when the idle consumption is declared),
# continues the declared hot idle consumption (1 σ, relative): a fuel map is continuous, so the idle pins the
# friction at low speed, where the NEDC idles and cruises. With the load the data show the map there and the
# constraint is dropped: the official tool's own engines idle on a separate branch, up to 40 % below their map.
IDLE_CONTINUITY_SIGMA_RELATIVE = 0.05
# With the idle continuity the map's curvature a2 (the efficiency's fall with load) is fitted as well: the bags
# span the WLTP's loads and the idle is the map's zero-load end, so together they show how the map bends, where
# the bags alone extrapolate a straight line to the NEDC's lighter loads. Its prior is left weak, ten times the
# spread of engine types (``SHAPE_PRIOR_SIGMA``): the data decide it, within its bounds (on the dev cases the NEDC
# is the same from three times on).
CONTINUITY_CURVATURE_SIGMA = 0.01
# The 95 % quantile of χ² with one degree of freedom: the continuity is one constraint, dropped where the
# fit's objective rises by more than this when it is imposed (a likelihood-ratio test, not a fitted constant):
# where the idle lies off the map (the official tool's engines idle on their own branch), the curvature it
# would take hits its bound or the bags.
IDLE_CONTINUITY_CHI2_95 = 3.841
# The official tool's map shape is taken over the blend where it lowers the family's whole objective by more
# than this (the same 95 % quantile of χ² with one degree of freedom: the choice is one discrete parameter).
SHAPE_FAMILY_CHI2_95 = IDLE_CONTINUITY_CHI2_95
# Below this posterior weight a map shape is not simulated: the two shapes' NEDC values differ by at most 9 % on
# the shared sets, so it moves no value by more than 0.01 % (a cost cut, not a fitted constant).
NEGLIGIBLE_SHAPE_WEIGHT = 0.001
# Shape terms: the spread of real engines around the engine-type values (1 σ). It covers both the official
# tool's default maps (efficiency rising with piston speed, b ≈ 0.01-0.03) and an indicated-efficiency map
# whose friction alone rises with speed (b = 0, l1 and l2 from the classic friction correlation).
SHAPE_PRIOR_SIGMA = {"b": 0.02, "c": 0.002, "a2": 0.001, "l1": 0.05, "l2": 0.004}


@dataclass(frozen=True)
class Prior:
    """A parameter's prior: its mean and standard deviation (0: held at the mean)."""

    mean: float
    sigma: float


@dataclass(frozen=True)
class OperatingSeries:
    """The measured WLTP operation the fuel map is fitted on (1 Hz)."""

    times_s: np.ndarray
    velocity_kmh: np.ndarray
    engine_speed_rpm: np.ndarray  # 0 while the engine is off
    engine_power_kw: np.ndarray
    coolant_temperature_c: np.ndarray
    idling: np.ndarray  # running and disengaged from the wheels
    full_load_power_kw: np.ndarray  # the full-load curve at each second's engine speed


@dataclass(frozen=True)
class LoadSignalReading:
    """One reading of the engine-load column as a fuel flow, and the evidence for it.

    ``explained_share`` is the block R² of the map fitted on it; ``idle_ratio`` the rebuilt CO2 at idle over
    what the declared hot idle consumption gives there (``idle_ratio``; None where that cannot be judged, and then
    the reading does not agree).
    """

    form: str
    explained_share: float
    idle_ratio: float | None
    lag_s: int = 0  # how late the column ran against the dyno's series, aligned before it was read
    zero_pct: float = 0.0  # the column's reading at fuel cut-off, subtracted before it was read

    @property
    def agrees(self) -> bool:
        idle_ok = self.idle_ratio is not None and 1.0 / IDLE_AGREEMENT_RATIO <= self.idle_ratio <= IDLE_AGREEMENT_RATIO
        return self.explained_share >= MIN_LOAD_SIGNAL_R2 and idle_ok

    def describe(self) -> str:
        idle = (f", its idle not judged (no declared idle consumption, or fewer than {MIN_IDLE_SAMPLES} idle seconds)"
                if self.idle_ratio is None else f", its idle at {self.idle_ratio:.2f} × the declared idle consumption")
        lag = f" (aligned {self.lag_s:+d} s)" if self.lag_s else ""
        return f"as {self.form.replace('_', ' ')}{lag} it explains {100 * self.explained_share:.1f} % of the block-to-block CO2{idle}"


def left_out_load_signal_note(readings: tuple[LoadSignalReading, ...]) -> str:
    """Why a load column agreeing in no form was left out, in one sentence."""
    zero = readings[0].zero_pct if readings else 0.0
    zeroed = f"zeroed at its fuel cut-off reading {zero:.3g} %, " if zero else ""
    return (
        "the engine-load column was left out: it cannot be reconciled with the bags and the engine ("
        + zeroed
        + "; ".join(reading.describe() for reading in readings)
        + f"; a reading is kept at {100 * MIN_LOAD_SIGNAL_R2:.1f} % and an idle within ×/÷ {IDLE_AGREEMENT_RATIO:g})"
    )


@dataclass(frozen=True)
class CO2Fit:
    """The calibrated parameters and what the fit knows about them.

    ``covariance`` is over ``fitted`` (in that order); ``identification`` maps each fitted name to its
    posterior standard deviation over its prior one (near 1: the data did not inform it). ``identified_co2_g_s``
    is the instantaneous CO2 the fit believes in: the load-rebuilt series, or the fitted model scaled per
    phase to its bag.
    """

    parameters: CO2Parameters
    phase_errors_pct: tuple[float, ...]
    fitted: tuple[str, ...]
    covariance: np.ndarray
    identification: dict[str, float]
    at_bounds: tuple[str, ...]
    load_signal_readings: tuple[LoadSignalReading, ...]
    load_signal_form: str | None  # the reading used; None: the bags alone
    idle_continuity_used: bool
    identified_co2_g_s: np.ndarray
    shape_family: str = "blended"  # the prior's map shape (``simcore.co2.SHAPE_FAMILIES``)
    # How much better the official shape fits the bags than the blend (``shape_evidence``); None where the load
    # signal shaped the map.
    shape_evidence: float | None = None

    @property
    def load_signal_used(self) -> bool:
        return self.load_signal_form is not None

    @property
    def load_signal_r2(self) -> float | None:
        """The explained share of the reading used, or of the best one where none was."""
        shares = [r.explained_share for r in self.load_signal_readings
                  if self.load_signal_form is None or r.form == self.load_signal_form]
        return max(shares) if shares else None


def co2_priors(initial: CO2Parameters, has_cold_start: bool, has_load_signal: bool) -> dict[str, Prior]:
    """Priors around the engine-type values of ``initial`` (``simcore.co2.initial_co2_parameters``).

    The levels are weakly held: the bags always inform them. The shape terms are fitted only on the engine
    load: four bags cannot tell a speed effect from a load effect (along the WLTP both rise from phase to
    phase), so without it a free shape term fits the bags' noise and extrapolates it to the NEDC (on the
    development set without load signals, free shape terms doubled the spread of the NEDC error). The one
    exception is the curvature a2 where the declared idle consumption joins the bags (``co2_fits``:
    ``CONTINUITY_CURVATURE_SIGMA``). Without a cold part in the test the cold exponent has nothing to be fitted
    on and keeps its value.
    """
    shape_sigma = SHAPE_PRIOR_SIGMA if has_load_signal else dict.fromkeys(SHAPE_PRIOR_SIGMA, 0.0)
    return {
        "a": Prior(initial.a, 0.1),
        "l": Prior(initial.l, 1.0),
        "t": Prior(initial.t, 1.5 if has_cold_start else 0.0),
        **{name: Prior(getattr(initial, name), sigma) for name, sigma in shape_sigma.items()},
    }


def fuel_flow_proxy(form: str, engine_load_pct: np.ndarray, engine_speed_rpm: np.ndarray,
                    full_load_fuel_g_s: np.ndarray) -> np.ndarray:
    """The fuel flow, up to a factor, that an engine-load column stands for in ``form`` (``LOAD_SIGNAL_FORMS``);
    ``full_load_fuel_g_s`` is the engine's fuel rate at full load at each second's speed (``full_load_fuel_g_s``)."""
    load = np.maximum(np.asarray(engine_load_pct, dtype=float), 0.0)
    if form == "fuel_rate":
        return load
    if form == "fuel_per_revolution":
        return load * np.maximum(np.asarray(engine_speed_rpm, dtype=float), 0.0)
    if form == "full_load_fuel_share":
        return load * full_load_fuel_g_s
    raise ValueError(f"unknown load-signal form {form!r}")


def full_load_fuel_g_s(series: OperatingSeries, params: CO2Parameters, ctx: EngineMapContext) -> np.ndarray:
    """The warm map's fuel rate [g/s] at the full-load curve, at each second's engine speed (0 with the engine off):
    what a calculated load over the full-load charge at the current speed is a share of."""
    warm = np.full(series.times_s.shape, params.trg_c)
    return fuel_rate_g_s(series.full_load_power_kw, series.engine_speed_rpm, warm, params, ctx)


def load_signal_zero_pct(engine_load_pct: np.ndarray, fuel_cut: np.ndarray) -> float:
    """An engine-load column's reading where the engine cuts its fuel (``fuel_cut``: running, in gear, below its
    motoring drag): its median over those seconds, 0 with fewer than ``MIN_FUEL_CUT_SAMPLES`` of them."""
    if int(fuel_cut.sum()) < MIN_FUEL_CUT_SAMPLES:
        return 0.0
    return float(np.median(np.asarray(engine_load_pct, dtype=float)[fuel_cut]))


def load_signal_lag_s(fuel_flow: np.ndarray, reference_g_s: np.ndarray) -> int:
    """The whole seconds (within ``MAX_LOAD_SIGNAL_LAG_S``) a fuel-flow proxy runs late against a reference fuel or
    CO2 flow of the same test: the lag of their best correlation (negative: early)."""
    fuel_flow, reference = np.asarray(fuel_flow, dtype=float), np.asarray(reference_g_s, dtype=float)
    n = fuel_flow.size
    lags = np.arange(-MAX_LOAD_SIGNAL_LAG_S, MAX_LOAD_SIGNAL_LAG_S + 1)
    correlations = [_correlation(fuel_flow[max(lag, 0):n + min(lag, 0)], reference[max(-lag, 0):n + min(-lag, 0)])
                    for lag in lags]
    # a flat column (or reference) correlates at no lag: it stays where it is
    return int(lags[int(np.argmax(correlations))]) if max(correlations) > 0.0 else 0


def _correlation(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson's correlation of ``x`` and ``y``; 0 where either is flat."""
    x, y = x - x.mean(), y - y.mean()
    scale = float(np.sqrt((x @ x) * (y @ y)))
    return float(x @ y) / scale if scale > 0.0 else 0.0


def shifted_earlier(values: np.ndarray, lag_s: int) -> np.ndarray:
    """``values`` (1 Hz) moved ``lag_s`` seconds earlier (later where negative), the end value held at the edge."""
    values = np.asarray(values, dtype=float)
    if lag_s > 0:
        return np.concatenate((values[lag_s:], np.full(lag_s, values[-1])))
    if lag_s < 0:
        return np.concatenate((np.full(-lag_s, values[0]), values[:lag_s]))
    return values


def rebuilt_instantaneous_co2_g_s(
    times_s: np.ndarray, fuel_flow_proxy: np.ndarray, phase_bounds_s: tuple[float, ...], bag_g: np.ndarray
) -> np.ndarray:
    """Each phase's bag [g] apportioned second by second in proportion to a fuel-flow proxy [g/s]."""
    proxy = np.maximum(np.asarray(fuel_flow_proxy, dtype=float), 0.0)
    per_phase = phase_integrals(times_s, proxy, phase_bounds_s)
    scale = np.divide(bag_g, per_phase, out=np.zeros_like(bag_g), where=per_phase > 0.0)
    return proxy * scale[_phase_index(times_s, phase_bounds_s)]


def _phase_index(times_s: np.ndarray, bounds: tuple[float, ...]) -> np.ndarray:
    return np.clip(np.searchsorted(np.asarray(bounds[1:-1]), times_s, side="right"), 0, len(bounds) - 2)


def _co2_g_s(series: OperatingSeries, params: CO2Parameters, ctx: EngineMapContext) -> np.ndarray:
    fuel = fuel_rate_g_s(
        series.engine_power_kw, series.engine_speed_rpm, series.coolant_temperature_c, params, ctx, series.idling
    )
    return co2_rate_g_s(fuel, ctx)


def shape_evidence(fits: dict[str, tuple]) -> float:
    """How much better the official shape fits one test's bags than the blend: the fall of the whole objective
    (``_map_fit``), over the dispersion of the better fit's data where they scatter beyond their stated
    uncertainty (a quasi-likelihood: a bag off by more than its noise then decides nothing, as it widens the
    covariance in ``_co2_fit``)."""
    better = min(fits.values(), key=lambda fit: fit[5])
    _, names, _, data_chi2, data_count, _ = better
    dispersion = max(1.0, data_chi2 / max(data_count - len(names), 1))
    return (fits["blended"][5] - fits["official"][5]) / dispersion


def shape_family_weights(evidence: list[float]) -> dict[str, float]:
    """The posterior weight of each map shape of a family's engine from the bags of its tests (``shape_evidence``
    of each, summed: a fall of χ², so a likelihood ratio of exp(Δ/2)), with the prior odds of the official map
    exp(−``SHAPE_FAMILY_CHI2_95``/2): the two weigh the same where the test of one degree of freedom decides.
    A weight below ``NEGLIGIBLE_SHAPE_WEIGHT`` is dropped (the other family takes all)."""
    official = 1.0 / (1.0 + np.exp(-(sum(evidence) - SHAPE_FAMILY_CHI2_95) / 2.0))
    if official < NEGLIGIBLE_SHAPE_WEIGHT:
        return {"blended": 1.0}
    if official > 1.0 - NEGLIGIBLE_SHAPE_WEIGHT:
        return {"official": 1.0}
    return {"blended": float(1.0 - official), "official": float(official)}


def choose_shape_family(evidence: list[float]) -> str:
    """The map shape of a family's engine that weighs more (``shape_family_weights``): the official tool's where,
    summed, it fits the bags better by more than ``SHAPE_FAMILY_CHI2_95``; the blend at a tie."""
    weights = shape_family_weights(evidence)
    return max(weights, key=weights.get)


def co2_fits(
    series: OperatingSeries,
    bag_co2_g_km: np.ndarray,
    phase_bounds_s: tuple[float, ...],
    ctx: EngineMapContext,
    initial_by_shape: dict[str, CO2Parameters],
    has_cold_start: bool,
    engine_load_pct: np.ndarray | None = None,
) -> dict[str, CO2Fit]:
    """Willans parameters reproducing the measured bags (see the module docstring for the estimate), by name: one
    fit per map shape family of ``initial_by_shape`` (the priors of each, ``simcore.co2.SHAPE_FAMILIES``) on the bags
    alone, each carrying the evidence between them; and ``LOAD_SIGNAL_FIT``, where a reading of the engine load
    agrees and shaped the map."""
    initial = initial_by_shape["blended"]
    distances = phase_distances_km(series.times_s, series.velocity_kmh, phase_bounds_s)
    bag_g = np.asarray(bag_co2_g_km, dtype=float) * distances
    readings: list[LoadSignalReading] = []
    chosen = None
    if engine_load_pct is not None:
        priors = co2_priors(initial, has_cold_start, has_load_signal=True)
        blocks = _blocks(series.times_s, phase_bounds_s)
        prior_co2 = _co2_g_s(series, initial, ctx)
        full_load_fuel = full_load_fuel_g_s(series, initial, ctx)
        fuel_cut = (series.engine_speed_rpm > 0.0) & ~series.idling & (prior_co2 <= 0.0)
        zero = load_signal_zero_pct(engine_load_pct, fuel_cut)
        engine_load_pct = np.asarray(engine_load_pct, dtype=float) - zero
        for form in LOAD_SIGNAL_FORMS:
            lag = load_signal_lag_s(fuel_flow_proxy(form, engine_load_pct, series.engine_speed_rpm, full_load_fuel),
                                    prior_co2)
            proxy = fuel_flow_proxy(form, shifted_earlier(engine_load_pct, lag), series.engine_speed_rpm, full_load_fuel)
            rebuilt = rebuilt_instantaneous_co2_g_s(series.times_s, proxy, phase_bounds_s, bag_g)
            fit = _map_fit(series, bag_g, phase_bounds_s, ctx, priors, initial, rebuilt, idle_continuity=False)
            fitted_co2 = _co2_g_s(series, fit[0], ctx)
            r2 = _explained_share(_block_sums(fitted_co2, blocks), _block_sums(rebuilt, blocks))
            reading = LoadSignalReading(form, r2, idle_ratio(series, rebuilt, fitted_co2, ctx), lag, zero)
            readings.append(reading)
            if reading.agrees and (chosen is None or r2 > chosen[0].explained_share):
                chosen = (reading, fit, priors, rebuilt)
    # the bags alone, also beside a column that reads as the fuel flow: the correlation weighs one against the other
    fits = {name: _bags_only_fit(series, bag_g, phase_bounds_s, ctx, start, has_cold_start)
            for name, start in initial_by_shape.items()}
    evidence = shape_evidence({name: found[0] for name, found in fits.items()})
    found = {
        name: _co2_fit(series, bag_g, phase_bounds_s, ctx, fit, priors, tuple(readings), None, continuity, None,
                       name, evidence)
        for name, (fit, priors, continuity) in fits.items()
    }
    if chosen is not None:
        reading, fit, priors, rebuilt = chosen
        found[LOAD_SIGNAL_FIT] = _co2_fit(series, bag_g, phase_bounds_s, ctx, fit, priors, tuple(readings),
                                          reading.form, False, rebuilt, "blended", None)
    return found


def fit_of_shape_family(fits: dict[str, CO2Fit], shape_family: str | None, use_load_signal: bool = True) -> CO2Fit:
    """Of ``co2_fits``: the load signal's where it shaped the map (and ``use_load_signal``); else the bags-only fit
    under ``shape_family`` (a family's choice, ``choose_shape_family``), or under this test's own choice where None."""
    if use_load_signal and LOAD_SIGNAL_FIT in fits:
        return fits[LOAD_SIGNAL_FIT]
    evidence = bags_only_shape_evidence(fits)
    return fits[shape_family or choose_shape_family([evidence])]


def bags_only_shape_evidence(fits: dict[str, CO2Fit]) -> float | None:
    """The ``shape_evidence`` of ``co2_fits``' bags-only fits."""
    return next(fit for name, fit in fits.items() if name != LOAD_SIGNAL_FIT).shape_evidence


def _co2_fit(series, bag_g, bounds, ctx, fit, priors, readings, form, idle_continuity, rebuilt, family, evidence) -> CO2Fit:
    """The ``CO2Fit`` of one ``_map_fit`` result."""
    params, names, covariance, data_chi2, data_count, _ = fit
    # The bags (and load blocks) scattering more than their stated uncertainty widen the covariance.
    covariance = covariance * max(1.0, data_chi2 / max(data_count - len(names), 1))
    co2 = _co2_g_s(series, params, ctx)
    simulated = phase_integrals(series.times_s, co2, bounds)
    if rebuilt is not None:
        identified = rebuilt
    else:
        scale = np.divide(bag_g, simulated, out=np.ones_like(bag_g), where=simulated > 0.0)
        identified = co2 * scale[_phase_index(series.times_s, bounds)]
    sigma = np.sqrt(np.diag(covariance))
    return CO2Fit(
        parameters=params,
        phase_errors_pct=tuple(float(v) for v in (simulated / bag_g - 1.0) * 100.0),
        fitted=names,
        covariance=covariance,
        identification={name: float(s / priors[name].sigma) for name, s in zip(names, sigma, strict=True)},
        at_bounds=tuple(
            name for name in names
            if any(bound != 0.0 and np.isclose(getattr(params, name), bound) for bound in BOUNDS[name])
        ),
        load_signal_readings=readings,
        load_signal_form=form,
        idle_continuity_used=idle_continuity,
        identified_co2_g_s=identified,
        shape_family=family,
        shape_evidence=evidence,
    )


def _bags_only_fit(series, bag_g, bounds, ctx, initial: CO2Parameters, has_cold_start: bool):
    """The fit on the bags alone from ``initial``: (the ``_map_fit`` result, its priors, whether the idle
    continuity holds), the continuity kept where the likelihood-ratio test allows it."""
    priors = co2_priors(initial, has_cold_start, has_load_signal=False)
    fit = _map_fit(series, bag_g, bounds, ctx, priors, initial, None, idle_continuity=False)
    if ctx.idle_fuel_g_s is not None:
        curved = {**priors, "a2": Prior(initial.a2, CONTINUITY_CURVATURE_SIGMA)}
        continuous = _map_fit(series, bag_g, bounds, ctx, curved, initial, None, idle_continuity=True)
        if continuous[5] - fit[5] <= IDLE_CONTINUITY_CHI2_95:
            return continuous, curved, True
    return fit, priors, False


def idle_ratio(series: OperatingSeries, rebuilt_co2_g_s: np.ndarray, fitted_co2_g_s: np.ndarray,
               ctx: EngineMapContext) -> float | None:
    """The rebuilt CO2 [g/s] summed over the idle seconds (running, disengaged) over what the declared hot idle
    consumption gives there, raised while cold and with the idle speed as the fitted map raises it: the map's own
    CO2 of those seconds (``fitted_co2_g_s``; ``simcore.co2.fuel_rate_at_points_g_s`` burns the declared idle,
    raised, while idling); None without a declared idle or ``MIN_IDLE_SAMPLES`` idle seconds."""
    idle = series.idling & (series.engine_speed_rpm > 0.0)
    if ctx.idle_fuel_g_s is None or int(idle.sum()) < MIN_IDLE_SAMPLES:
        return None
    return float(rebuilt_co2_g_s[idle].sum() / fitted_co2_g_s[idle].sum())


def _blocks(times_s: np.ndarray, phase_bounds_s: tuple[float, ...]) -> np.ndarray:
    """Each sample's block of ``LOAD_BLOCK_S`` seconds, counted from its phase's start (no block spans two phases)."""
    phase = _phase_index(times_s, phase_bounds_s)
    offset = (times_s - np.asarray(phase_bounds_s)[phase]) // LOAD_BLOCK_S
    _, block = np.unique(np.column_stack((phase, offset)), axis=0, return_inverse=True)
    return block.ravel()


def _block_sums(values: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    return np.bincount(blocks, weights=values)


def _explained_share(model: np.ndarray, observed: np.ndarray) -> float:
    """1 − SS_res / SS_tot of ``observed`` against ``model``."""
    residual = observed - model
    spread = observed - observed.mean()
    total = float(spread @ spread)
    return 1.0 - float(residual @ residual) / total if total > 0.0 else 0.0


def _idle_point(ctx: EngineMapContext):
    """The warm map's operating point at the idle speed, driving what the engine drives at idle
    (``idle_load_power_kw``)."""
    return operating_points(np.array([max(ctx.idle_load_power_kw, 1e-6)]), np.array([ctx.idle_speed_rpm]), ctx)


def _map_idle_fuel_g_s(params: CO2Parameters, ctx: EngineMapContext) -> float:
    """The warm map's fuel [g/s] at its idle point (``_idle_point``)."""
    return float(fuel_rate_at_points_g_s(_idle_point(ctx), 1.0, params, ctx)[0])


def _map_fit(series, bag_g, bounds, ctx, priors, start: CO2Parameters, rebuilt, idle_continuity: bool):
    """The weighted least squares of the module docstring: (parameters, fitted names, their covariance, the χ²
    of the data residuals, their number, the whole objective with the priors)."""
    names = tuple(name for name, prior in priors.items() if prior.sigma > 0.0)
    fixed = {name: prior.mean for name, prior in priors.items() if prior.sigma == 0.0}
    base = replace(start, **fixed)
    mean = np.array([priors[k].mean for k in names])
    sigma = np.array([priors[k].sigma for k in names])
    lower = np.array([BOUNDS[k][0] for k in names])
    upper = np.array([BOUNDS[k][1] for k in names])
    x0 = np.clip(np.array([getattr(start, k) for k in names]), lower + 1e-9, upper - 1e-9)
    if rebuilt is not None:
        blocks = _blocks(series.times_s, bounds)
        observed = _block_sums(rebuilt, blocks)
        block_phase = np.bincount(blocks, weights=_phase_index(series.times_s, bounds)) / np.bincount(blocks)
        blocks_per_phase = np.bincount(block_phase.astype(int), minlength=len(bag_g))
        block_sigma = BLOCK_SIGMA_RELATIVE * (bag_g / blocks_per_phase)[block_phase.astype(int)]

    # The operating points, coolant ratio and phase trapezoids of the test, once for every evaluation of the map.
    points = operating_points(series.engine_power_kw, series.engine_speed_rpm, ctx, series.idling)
    theta = temperature_ratio(series.coolant_temperature_c, base.trg_c)
    integrals = phase_integral_weights(series.times_s, bounds)

    def parameters_of(x) -> CO2Parameters:
        return replace(base, **dict(zip(names, map(float, x), strict=True)))

    def data_residuals(x):
        params = parameters_of(x)
        co2 = co2_rate_g_s(fuel_rate_at_points_g_s(points, theta ** -params.t, params, ctx), ctx)
        parts = [(integrals @ co2 / bag_g - 1.0) / BAG_SIGMA_RELATIVE]
        if rebuilt is not None:
            parts.append((_block_sums(co2, blocks) - observed) / block_sigma)
        elif idle_continuity:
            parts.append([(_map_idle_fuel_g_s(params, ctx) / ctx.idle_fuel_g_s - 1.0) / IDLE_CONTINUITY_SIGMA_RELATIVE])
        return np.concatenate(parts)

    def residuals(x):
        return np.concatenate((data_residuals(x), (x - mean) / sigma))

    def jacobian(x):
        """d residuals / d x, the map's derivative taken analytically (``fuel_rate_and_gradient_at_points_g_s``)."""
        params = parameters_of(x)
        _, fuel_gradient = fuel_rate_and_gradient_at_points_g_s(points, theta, params, ctx, names)
        co2_gradient = co2_rate_g_s(fuel_gradient, ctx)
        parts = [(integrals @ co2_gradient.T) / bag_g[:, None] / BAG_SIGMA_RELATIVE]
        if rebuilt is not None:
            parts.append(np.column_stack([_block_sums(row, blocks) for row in co2_gradient]) / block_sigma[:, None])
        elif idle_continuity:
            _, idle_gradient = fuel_rate_and_gradient_at_points_g_s(_idle_point(ctx), 1.0, params, ctx, names)
            parts.append(idle_gradient.T / ctx.idle_fuel_g_s / IDLE_CONTINUITY_SIGMA_RELATIVE)
        return np.vstack((*parts, np.diag(1.0 / sigma)))

    fit = bounded_least_squares(residuals, x0, lower, upper, sigma, jacobian=jacobian)
    covariance = np.linalg.pinv(fit.jacobian.T @ fit.jacobian)
    data = data_residuals(fit.x)
    whole = residuals(fit.x)
    return parameters_of(fit.x), names, covariance, float(data @ data), data.size, float(whole @ whole)
