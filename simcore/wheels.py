"""Wheels: ISO metric tyre codes → rolling radius.

Tyre code (ISO 4000-1 / ETRTO designation): ``[P|LT|T|ST]`` width [mm] ``/`` aspect ratio [%]
construction (``R`` radial, ``ZR`` radial ≥ 240 km/h, ``B`` belted, ``D`` diagonal) rim [in] ``[C]``
(commercial) followed by an optional service description load index + speed rating, e.g.
``P215/60R17 96T``, ``205/55 R16 91V``, ``215/45 ZR17 91W``, ``205/65R16C 107/105T``.

The static unloaded radius is r = rim/2 + width · aspect; the dynamic rolling radius is
``DYNAMIC_ROLLING_COEFFICIENT`` · r (CO2MPAS ``tyre_dynamic_rolling_coefficient`` default, 3.05/3.14),
which calibration may replace by a value identified from engine speed and velocity.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

INCH_M = 0.0254
DYNAMIC_ROLLING_COEFFICIENT = 3.05 / 3.14

WIDTH_RANGE_MM = (100.0, 400.0)
ASPECT_RATIO_RANGE_PCT = (20.0, 100.0)
RIM_DIAMETER_RANGE_IN = (10.0, 25.0)

TYRE_CODE_FORMAT = (
    "[P|LT|T|ST]<width mm>/<aspect %>[Z]R<rim in>[C] [<load index><speed rating>], "
    "e.g. '205/55R16 91V' or 'P215/60 R17 96T'"
)

# Speed ratings of ISO 4000-1: A1-A8 and B-Y without I, O and X; "(Y)" for above 300 km/h.
_TYRE_CODE = re.compile(
    r"""^\s*
    (?:P|LT|ST|T)?\s*
    (?P<width>\d{3})\s*/\s*(?P<aspect>\d{2,3})\s*
    (?:Z?R|B|D)\s*
    (?P<rim>\d{2}(?:\.\d)?)(?:\s*C)?
    (?:\s+(?P<load>\d{2,3})(?:/\d{2,3})?\s*(?P<speed>A[1-8]|[B-HJ-NP-WYZ]|\(Y\)))?
    (?:\s+(?:XL|RF|REINF))?
    \s*$""",
    re.IGNORECASE | re.VERBOSE,
)


class TyreCodeError(ValueError):
    """A tyre code that is not an ISO metric designation or whose dimensions are implausible."""


@dataclass(frozen=True)
class TyreDimensions:
    """Dimensions read from a tyre code: section width [mm], aspect ratio [% of width], rim [in]."""

    width_mm: float
    aspect_ratio_pct: float
    rim_diameter_in: float
    load_index: int | None
    speed_rating: str | None


def _check_range(code: str, field_name: str, value: float, limits: tuple[float, float], unit: str) -> None:
    low, high = limits
    if not low <= value <= high:
        raise TyreCodeError(
            f"tyre_code {code!r}: {field_name} {value:g} {unit} is outside {low:g}-{high:g} {unit}"
        )


def parse_tyre_code(code: str) -> TyreDimensions:
    """Parse an ISO metric tyre code (see the module docstring) into its dimensions.

    Raises ``TyreCodeError`` naming the code and the expected format, or the dimension out of range
    (width 100-400 mm, aspect ratio 20-100 %, rim 10-25 in).
    """
    if not isinstance(code, str):
        raise TyreCodeError(f"tyre_code {code!r} must be a string like {TYRE_CODE_FORMAT}")
    match = _TYRE_CODE.match(code)
    if match is None:
        raise TyreCodeError(f"tyre_code {code!r} is not an ISO metric tyre code: expected {TYRE_CODE_FORMAT}")
    dims = TyreDimensions(
        width_mm=float(match["width"]),
        aspect_ratio_pct=float(match["aspect"]),
        rim_diameter_in=float(match["rim"]),
        load_index=int(match["load"]) if match["load"] else None,
        speed_rating=match["speed"].upper() if match["speed"] else None,
    )
    _check_range(code, "width", dims.width_mm, WIDTH_RANGE_MM, "mm")
    _check_range(code, "aspect ratio", dims.aspect_ratio_pct, ASPECT_RATIO_RANGE_PCT, "%")
    _check_range(code, "rim diameter", dims.rim_diameter_in, RIM_DIAMETER_RANGE_IN, "in")
    return dims


def wheel_radius_m(dims: TyreDimensions) -> float:
    """Static unloaded wheel radius [m]: rim diameter / 2 + section height (width · aspect ratio)."""
    return dims.rim_diameter_in * INCH_M / 2.0 + dims.width_mm / 1000.0 * dims.aspect_ratio_pct / 100.0


def dynamic_rolling_radius_m(tyre_code: str) -> float:
    """Dynamic rolling radius [m] of a tyre code: ``DYNAMIC_ROLLING_COEFFICIENT`` · static radius."""
    return DYNAMIC_ROLLING_COEFFICIENT * wheel_radius_m(parse_tyre_code(tyre_code))
