"""Calibration of the electrics from the measured alternator and battery currents."""

from __future__ import annotations

import numpy as np

from simcore.electrics import ElectricsModel
from simcore.types import Electrics

# Without current measurements: an electric load of a quarter of the alternator's nominal current.
DEFAULT_LOAD_SHARE = 0.25


def calibrate_electrics(
    spec: Electrics,
    alternator_current_a: np.ndarray | None,
    battery_current_a: np.ndarray | None,
    engine_on: np.ndarray,
    braking: np.ndarray,
) -> tuple[ElectricsModel, list[str]]:
    """Load, running and recuperation currents [A] as robust medians of the measured states.

    Alternator current is negative while delivering and battery current positive while charging, so
    the vehicle's load is (−I_alternator) − I_battery.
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
    recuperating = on & np.asarray(braking, dtype=bool)
    if spec.has_energy_recuperation and recuperating.sum() >= 5:
        recuperation = float(np.median(delivered[recuperating]))
    else:
        recuperation = running
    return ElectricsModel(load, running, max(recuperation, 0.0), **base), warnings
