"""Values an older version of the template lacks, derived where the physics allows.

Input version 2.x declares the rated power only through the T1 map (``full_load_speeds`` /
``full_load_powers``): the map's peak is the rated power and its speed the speed at rated power, the
two values versions 3 and 4 ask for. The derivation runs on the document, before the schema, so that a
derived value is checked, stored and used like a given one; each is a warning naming its source.
"""

from __future__ import annotations

import numbers
from typing import Any

from app.inputs.rules import Findings


def derive_rated_power(document: dict[str, Any], findings: Findings) -> None:
    """Fill ``engine.max_power_kw`` and ``engine.speed_at_max_power_rpm``, where absent, with the T1
    map's peak. A map that is not a pair of number lists of one length is left to the schema's errors."""
    engine = document.get("engine")
    if not isinstance(engine, dict):
        return
    missing = [name for name in ("max_power_kw", "speed_at_max_power_rpm") if engine.get(name) is None]
    speeds, powers = engine.get("full_load_speeds_rpm"), engine.get("full_load_powers_kw")
    if not missing or not _numbers(speeds) or not _numbers(powers) or len(speeds) != len(powers):
        return
    peak = max(range(len(powers)), key=powers.__getitem__)
    peak_point = {"max_power_kw": float(powers[peak]), "speed_at_max_power_rpm": float(speeds[peak])}
    template_ids = {"max_power_kw": "engine_max_power", "speed_at_max_power_rpm": "engine_speed_at_max_power"}
    for name in missing:
        engine[name] = peak_point[name]
    findings.warn(
        "engine.full_load_powers_kw",
        "derived",
        f"No {' and '.join(template_ids[name] for name in missing)} (input version "
        f"{document.get('input_version') or 'not given'}): the peak of the T1 map (full_load_powers), "
        f"{peak_point['max_power_kw']:g} kW at {peak_point['speed_at_max_power_rpm']:g} rpm, is used.",
        peak_point[missing[0]],
    )


def _numbers(values: Any) -> bool:
    return (
        isinstance(values, list)
        and bool(values)
        and all(isinstance(value, numbers.Real) and not isinstance(value, bool) for value in values)
    )
