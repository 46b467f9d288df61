"""Final drive: the power between the gearbox output and the wheels.

The final drive loses a fixed fraction of the power it transmits, in both directions (driving and
overrun); its ratio enters the gearbox's speed-to-velocity ratios.
"""

from __future__ import annotations

import numpy as np

FINAL_DRIVE_EFFICIENCY = 0.98


def final_drive_power_in_kw(
    wheel_power_kw: np.ndarray, efficiency: float = FINAL_DRIVE_EFFICIENCY
) -> np.ndarray:
    """Power at the final-drive input [kW].

    Driving (positive) power is divided by the efficiency; overrun (negative) power reaching the
    gearbox is the wheel power times the efficiency.
    """
    power = np.asarray(wheel_power_kw, dtype=float)
    return np.where(power >= 0.0, power / efficiency, power * efficiency)
