"""Final drive: the power between the gearbox output and the wheels.

The final drive loses a fixed fraction of the power it transmits, in both directions (driving and
overrun); its ratio enters the gearbox's speed-to-velocity ratios. A car driving four wheels in a test
also turns its transfer case, propeller shaft and second differential: one point of efficiency more
is lost per driven wheel beyond two (the official tool's default, Fontaras et al. 2018), so a 4WD car
tested 4WD on the WLTP and 2WD on the NEDC carries that loss into the WLTP calibration only.
"""

from __future__ import annotations

import numpy as np

FINAL_DRIVE_EFFICIENCY = 0.98
EFFICIENCY_LOSS_PER_EXTRA_DRIVEN_WHEEL = 0.01


def final_drive_efficiency(n_wheel_drive: int) -> float:
    """Efficiency [-] of the final drive with the driven wheels of a test (2 or 4)."""
    if isinstance(n_wheel_drive, bool) or n_wheel_drive not in (2, 4):
        raise ValueError(f"n_wheel_drive={n_wheel_drive!r} must be 2 or 4")
    return FINAL_DRIVE_EFFICIENCY - EFFICIENCY_LOSS_PER_EXTRA_DRIVEN_WHEEL * (n_wheel_drive - 2)


def final_drive_power_in_kw(
    wheel_power_kw: np.ndarray, efficiency: float = FINAL_DRIVE_EFFICIENCY
) -> np.ndarray:
    """Power at the final-drive input [kW].

    Driving (positive) power is divided by the efficiency; overrun (negative) power reaching the
    gearbox is the wheel power times the efficiency.
    """
    power = np.asarray(wheel_power_kw, dtype=float)
    return np.where(power >= 0.0, power / efficiency, power * efficiency)
