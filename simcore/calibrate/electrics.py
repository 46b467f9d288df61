"""Calibration of the electrics from the measured alternator and battery currents."""

from __future__ import annotations

import numpy as np

from simcore.electrics import WLTP_INITIAL_SOC_PCT, ElectricsModel
from simcore.types import Electrics

# Without current measurements: an electric load of a quarter of the alternator's nominal current.
DEFAULT_LOAD_SHARE = 0.25
# A state-of-charge strategy is read only from this many running seconds of each status, charging currents
# this far apart [A], and a state of charge that tells the statuses apart in this share of the seconds.
MIN_STATUS_SECONDS = 60
MIN_STATUS_CURRENT_GAP_A = 10.0
MIN_STATUS_ACCURACY = 0.9
SOC_GRID_LEVELS = 25


def _two_levels(current_a: np.ndarray) -> np.ndarray | None:
    """Which samples belong to the higher of two current levels (the split with the largest between-level
    variance, Otsu's rule), or None where the samples do not form two levels."""
    x = np.sort(current_a)
    n = x.size
    if n < 2 * MIN_STATUS_SECONDS:
        return None
    k = np.arange(MIN_STATUS_SECONDS, n - MIN_STATUS_SECONDS + 1)
    cumulative = np.concatenate(([0.0], np.cumsum(x)))
    low_mean, high_mean = cumulative[k] / k, (cumulative[n] - cumulative[k]) / (n - k)
    best = int(np.argmax(k * (n - k) * (high_mean - low_mean) ** 2))
    split = 0.5 * (x[k[best] - 1] + x[k[best]])
    high = current_a > split
    if min(high.sum(), (~high).sum()) < MIN_STATUS_SECONDS:  # ties at the split
        return None
    if np.median(current_a[high]) - np.median(current_a[~high]) < MIN_STATUS_CURRENT_GAP_A:
        return None
    return high


def _soc_strategy(delivered_a: np.ndarray, soc_pct: np.ndarray, classified: np.ndarray) -> tuple[float, float, float, float] | None:
    """(running current, charging current, charge-from SOC, charge-to SOC) where the ``classified`` seconds
    of a test deliver at two current levels and a hysteresis on the state of charge (``simcore.electrics``)
    tells them apart; None where it does not.

    Every pair of levels on a grid of the test's states of charge is walked over the whole test at once
    (the status carries over the seconds not classified: braking, engine off); the pair with the fewest
    misclassified seconds wins, the lowest levels among equals.
    """
    charging = _two_levels(delivered_a[classified])
    if charging is None:
        return None
    status = np.zeros(soc_pct.size, dtype=bool)
    status[classified] = charging
    levels = np.unique(np.quantile(soc_pct[classified], np.linspace(0.0, 1.0, SOC_GRID_LEVELS)))
    start, stop = (grid.ravel() for grid in np.meshgrid(levels, levels, indexing="ij"))
    keep = stop >= start
    start, stop = start[keep], stop[keep]
    mode = np.zeros(start.size, dtype=bool)
    errors = np.zeros(start.size, dtype=int)
    for soc, counted, observed in zip(soc_pct.tolist(), classified.tolist(), status.tolist(), strict=True):
        mode = np.where(mode, soc < stop, soc < start)
        if counted:
            errors += mode != observed
    best = int(np.argmin(errors))
    smaller_class = min(int(charging.sum()), int((~charging).sum()))
    if errors[best] > (1.0 - MIN_STATUS_ACCURACY) * charging.size or errors[best] > 0.5 * smaller_class:
        return None
    levels_a = delivered_a[classified]
    return float(np.median(levels_a[~charging])), float(np.median(levels_a[charging])), float(start[best]), float(stop[best])


def calibrate_electrics(
    spec: Electrics,
    alternator_current_a: np.ndarray | None,
    battery_current_a: np.ndarray | None,
    engine_on: np.ndarray,
    braking: np.ndarray,
) -> tuple[ElectricsModel, list[str]]:
    """Load, running and recuperation currents [A] as robust medians of the measured states, and the
    state-of-charge strategy where the test shows one (``simcore.electrics``).

    Alternator current is negative while delivering and battery current positive while charging, so
    the vehicle's load is (−I_alternator) − I_battery. The state of charge is the test's from the WLTP's
    initial one, as the prediction will simulate it; the running seconds off braking are split into two
    current levels and a stump on that state of charge must tell them apart.
    """
    warnings: list[str] = []
    nominal_current = spec.alternator_nominal_power_kw * 1000.0 / spec.alternator_nominal_voltage_v
    base = dict(
        alternator_voltage_v=spec.alternator_nominal_voltage_v,
        alternator_efficiency=spec.alternator_efficiency,
        battery_capacity_ah=spec.battery_capacity_ah,
        has_energy_recuperation=spec.has_energy_recuperation,
    )
    if alternator_current_a is None or battery_current_a is None:
        warnings.append(
            "alternator or battery currents missing: the electric load is taken as "
            f"{DEFAULT_LOAD_SHARE:.0%} of the alternator's nominal current"
        )
        load = DEFAULT_LOAD_SHARE * nominal_current
        return ElectricsModel(load, load, nominal_current if spec.has_energy_recuperation else load, **base), warnings
    delivered = -np.asarray(alternator_current_a, dtype=float)
    battery = np.asarray(battery_current_a, dtype=float)
    on = np.asarray(engine_on, dtype=bool)
    load_samples = (delivered - battery)[on] if on.any() else -battery
    load = float(max(np.median(load_samples), 0.0))
    normal = on & ~np.asarray(braking, dtype=bool)
    running = float(max(np.median(delivered[normal]), 0.0)) if normal.any() else load
    charged_ah = np.concatenate(([0.0], np.cumsum(battery)[:-1])) / 3600.0
    soc = WLTP_INITIAL_SOC_PCT + 100.0 * charged_ah / spec.battery_capacity_ah
    strategy = _soc_strategy(delivered, soc, normal)
    charging: dict[str, float] = {}
    if strategy is not None:
        running, charging_current, charge_from, charge_to = strategy
        charging = {"charging_current_a": max(charging_current, 0.0), "charge_from_soc_pct": charge_from,
                    "charge_to_soc_pct": charge_to}
    recuperating = on & np.asarray(braking, dtype=bool)
    if spec.has_energy_recuperation and recuperating.sum() >= 5:
        recuperation = float(np.median(delivered[recuperating]))
    else:
        recuperation = running
    return ElectricsModel(load, max(running, 0.0), max(recuperation, 0.0), **base, **charging), warnings
