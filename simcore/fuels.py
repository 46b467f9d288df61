"""Fuel properties: lower heating value, CO2 per mass of fuel, density.

Defaults come from the CO2MPAS correlation tool's fuel table (``simcore/data/fuels_co2mpas_defaults.csv``,
from ``co2mpas/defaults.py``), except where that table is not physical:

* LPG: the table's 1.35 g CO2/g is impossible for a propane/butane mix (propane C3H8 gives 2.99,
  butane C4H10 3.03); simcore uses **3.00**. Its density 699.7 g/l is a "gasoline equivalent"
  (43200/46000 · 745), not a density; simcore uses **540 g/l**, liquid LPG of about 50 % propane /
  50 % butane at 15 °C (propane 510 g/l in the same table, butane about 580 g/l).
* NG: the table's 3.21 g CO2/g exceeds even a pure (CH2)n chain (3.14); simcore uses methane's
  **2.74** (12.011/16.043 · 44/12). The table's density is again a gasoline equivalent; natural gas
  is a gas, so simcore has **no** default density (no l/100 km unless the caller gives one).

Inputs override every default. ``co2_per_fuel_g_per_g`` from a carbon content (% m/m) is
``pct / 100 · 44 / 12``: the integer mass ratio CO2MPAS uses, so that declared C% give the same
g CO2/g fuel as in the official tool (the molar-mass ratio 44.0095/12.011 would differ by 0.07 %).
"""

from __future__ import annotations

import math
import numbers
from functools import lru_cache

from simcore._tables import read_table
from simcore.types import Fuel

CO2_TO_CARBON_MASS_RATIO = 44.0 / 12.0

# The corrections to the CO2MPAS table explained in the module docstring.
_PHYSICAL_CORRECTIONS: dict[str, dict[str, float | None]] = {
    "LPG": {"co2_per_fuel_g_per_g": 3.00, "density_g_l": 540.0},
    "NG": {"co2_per_fuel_g_per_g": 2.74, "density_g_l": None},
}
_ALIASES = {"petrol": "gasoline"}


@lru_cache(maxsize=1)
def _default_fuels() -> dict[str, dict[str, float | None]]:
    table = read_table("fuels_co2mpas_defaults.csv")
    fuels: dict[str, dict[str, float | None]] = {}
    for index, name in enumerate(table["fuel_type"]):
        fuels[str(name)] = {
            "lower_heating_value_kj_kg": float(table["lower_heating_value_kj_per_kg"][index]),
            "co2_per_fuel_g_per_g": float(table["co2_per_fuel_g_per_g"][index]),
            "density_g_l": float(table["density_g_per_l"][index]),
        }
        fuels[str(name)].update(_PHYSICAL_CORRECTIONS.get(str(name), {}))
    return fuels


FUEL_TYPES: tuple[str, ...] = tuple(_default_fuels())


def canonical_fuel_type(fuel_type: str) -> str:
    """The spelling of ``FUEL_TYPES`` for a fuel name given in any case (``"petrol"`` → ``"gasoline"``).

    Raises ``ValueError`` naming the value and the accepted names.
    """
    if isinstance(fuel_type, str):
        wanted = fuel_type.strip().lower()
        wanted = _ALIASES.get(wanted, wanted)
        for name in FUEL_TYPES:
            if name.lower() == wanted:
                return name
    accepted = ", ".join(FUEL_TYPES + tuple(f"{alias} (= {name})" for alias, name in _ALIASES.items()))
    raise ValueError(f"fuel_type {fuel_type!r} is not one of: {accepted}")


def _checked_positive(field_name: str, value: float, upper_limit: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{field_name}={value!r} must be a finite number")
    if not 0 < value <= upper_limit:
        limit = f" and at most {upper_limit:g}" if math.isfinite(upper_limit) else ""
        raise ValueError(f"{field_name}={value!r} must be greater than 0{limit}")
    return float(value)


def fuel_properties(
    fuel_type: str,
    lower_heating_value_kj_kg: float | None = None,
    carbon_content_pct: float | None = None,
    density_g_l: float | None = None,
) -> Fuel:
    """Properties of a fuel type, with the given values overriding the defaults.

    ``fuel_type``: one of ``FUEL_TYPES`` in any case, or ``"petrol"``. ``lower_heating_value_kj_kg``
    [kJ/kg] > 0; ``carbon_content_pct`` [% m/m] in (0, 100], converted to g CO2 / g fuel as
    pct / 100 · 44 / 12; ``density_g_l`` [g/l] > 0. Raises ``ValueError`` naming the bad field.
    """
    name = canonical_fuel_type(fuel_type)
    defaults = _default_fuels()[name]
    lower_heating_value = (
        defaults["lower_heating_value_kj_kg"]
        if lower_heating_value_kj_kg is None
        else _checked_positive("lower_heating_value_kj_kg", lower_heating_value_kj_kg)
    )
    co2_per_fuel = (
        defaults["co2_per_fuel_g_per_g"]
        if carbon_content_pct is None
        else _checked_positive("carbon_content_pct", carbon_content_pct, 100.0)
        / 100.0
        * CO2_TO_CARBON_MASS_RATIO
    )
    density = (
        defaults["density_g_l"] if density_g_l is None else _checked_positive("density_g_l", density_g_l)
    )
    return Fuel(
        fuel_type=name,
        lower_heating_value_kj_kg=lower_heating_value,
        co2_per_fuel_g_per_g=co2_per_fuel,
        density_g_l=density,
    )
