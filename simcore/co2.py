"""CO2 emissions: the extended Willans model (Fontaras et al. 2018, eq. 22–26).

With n the mean piston speed [m/s], bmep the brake mean effective pressure [bar], fmep the fuel
mean effective pressure [bar] (the fuel energy per cycle and displacement) and acr the share of
active cylinders, the engine map is

    bmep = (a + b·n + c·n²)·fmep + (a2 + b2·n)·fmep² + (l + l1·n + l2·n²)·θ^(−t)        (eq. 22–24)

solved for fmep. ``a`` is the indicated efficiency, ``a2`` its fall at high load, ``l``, ``l1`` and ``l2`` the
friction mean effective pressure (negative) as a polynomial of the piston speed and θ = (T + 273)/(T_trg + 273) ≤ 1 the coolant temperature
ratio, whose exponent ``t`` raises friction while the engine is cold (eq. 25). Fuel flow [g/s] is
fmep · n_rpm · V / (1200 · LHV) (eq. 26), CO2 [g/s] = fuel · carbon factor.

No fuel is injected where the map's fmep is ≤ 0, i.e. where the power demanded is at or below the engine's
own motoring drag (−friction), and when the engine is off. Between that drag and zero power a gentle
deceleration takes less braking than the motored engine gives, and a driver following the trace on the dyno
keeps a little throttle: the map's small positive fuel there is what the engine burns. A cut-off at every
negative power would burn nothing on those seconds; on both development sets it over-predicts the NEDC,
whose decelerations are gentler than the WLTP's (mean NEDC error +1.5 % against +0.3 % on one set, +1.8 %
against +0.7 % on the other).

While the engine idles (running, disengaged from the wheels) and the hot idle consumption is known (the
declared ``engine_idle_fuel_consumption``: hot, start-stop off, battery balanced), the fuel is that measured
value rather than the map: idling is a single operating point, measured directly, where the map would
extrapolate its fitted friction polynomial to zero load. It is raised like the friction while the engine is
cold (θ^(−t)) and in proportion to the speed while a cold engine idles faster (friction power ∝ speed).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from simcore.engine import brake_mean_effective_pressure_bar, mean_piston_speed_ms
from simcore.types import Technologies

# Technology multipliers and activation regions (share of the maximum bmep, share of maximum piston speed).
_VVA = {"a": 0.98, "l": 0.92}
_LEAN_BURN = {"a": 1.1, "b": 0.72, "c": 0.76, "a2": 1.25, "l2": 2.85}
_EGR = {
    "positive": {"a": 1.02, "b": 1.1, "c": 1.5, "a2": 1.1},
    "compression": {"b": 1.08, "c": 1.15, "a2": 1.1},
}
_REGION_CYLINDER_DEACTIVATION = (0.45, 0.60)
_REGION_LEAN_BURN = (0.40, 0.60)
_REGION_EGR = (0.50, 0.50)


@dataclass(frozen=True)
class CO2Parameters:
    """Extended Willans parameters; ``trg_c`` is the warm coolant temperature [°C] where θ reaches 1."""

    a: float
    b: float
    c: float
    a2: float
    l: float  # noqa: E741 - the paper's name
    l2: float
    t: float
    trg_c: float
    b2: float = 0.0
    l1: float = 0.0

    def scaled(self, multipliers: dict[str, float]) -> CO2Parameters:
        return replace(self, **{k: getattr(self, k) * m for k, m in multipliers.items()})


# The official tool's engine-type maps (notes §2.3): efficiency rising with piston speed (b, c) and a small
# friction rise (l2).
_OFFICIAL_SHAPE = {
    "compression": {"b": 0.028604, "c": -0.00196, "l2": -0.0076},
    "positive turbo": {"b": 0.011859, "c": -0.00069, "l2": -0.0025},
    "positive": {"b": 0.01193, "c": -0.00065, "l2": -0.00286},
}
# The weight of the official shape in the prior, against an indicated-efficiency map's.
OFFICIAL_SHAPE_WEIGHT = 0.2
# The map shapes a calibration without an engine load weighs (``simcore.calibrate.co2.choose_shape_family``):
# the blend of the two map families (``OFFICIAL_SHAPE_WEIGHT``), and the official tool's maps themselves.
SHAPE_FAMILIES = ("blended", "official")


def initial_co2_parameters(
    ignition_type: str, is_turbo: bool, stroke_mm: float, trg_c: float = 90.0, shape_family: str = "blended"
) -> CO2Parameters:
    """The prior of the fuel map per engine type: the levels a, a2, l are the official tool's defaults
    (notes §2.3); the speed shape blends the two map families of the development sets (``shape_family``
    "blended"), or is the official tool's ("official"; ``SHAPE_FAMILIES``).

    An indicated-efficiency map holds the efficiency flat in piston speed (b = c = 0) and lets friction rise
    with it after the classic correlation fmep [bar] = 0.97 + 0.15·N + 0.05·N² (N in 1000 rpm; Heywood 1988,
    §13.6), rewritten for the piston speed n = stroke·rpm/30000: N = 30·n/stroke, so l1 = −4.5/stroke
    [bar/(m/s)] and l2 = −45/stroke² [bar/(m/s)²]. The official tool's maps let the efficiency rise with
    speed and friction barely. Bags alone cannot tell them apart (``simcore.calibrate.co2``), and the
    development sets hold both: the prior takes ``OFFICIAL_SHAPE_WEIGHT`` of the official shape and the rest
    of the indicated-efficiency map, the weight chosen by the NEDC error on both sets without engine loads
    (mean and σ on the 8 synthetic vehicles H and L; mean on the official tool's 3 vehicles with a truth, their
    load signals withheld): weight 0: +0.41 %, 1.42 %; +1.61 %. 0.1: +0.14 %, 1.23 %; +1.48 %. 0.2: −0.13 %,
    1.08 %; +1.35 %. 0.3: −0.41 %, 0.98 %; +1.22 %. 0.5: −0.95 %, 1.05 %; +0.95 %. With the engine load the
    data fit the shape themselves (those 3 vehicles: +0.69 % whatever the weight). Without it the bags of the
    family's tests may still tell the official tool's maps from the blend (``simcore.calibrate.co2``).
    """
    key = "compression" if ignition_type == "compression" else ("positive turbo" if is_turbo else "positive")
    official = _OFFICIAL_SHAPE[key]
    if shape_family not in SHAPE_FAMILIES:
        raise ValueError(f"shape_family {shape_family!r}: one of {', '.join(SHAPE_FAMILIES)}")
    w = OFFICIAL_SHAPE_WEIGHT if shape_family == "blended" else 1.0
    l1 = (1.0 - w) * -4.5 / stroke_mm
    l2 = (1.0 - w) * -45.0 / stroke_mm**2 + w * official["l2"]
    b, c = w * official["b"], w * official["c"]
    if ignition_type == "compression":
        return CO2Parameters(0.391197, b, c, -0.0012, -1.55291, l2, 2.5, trg_c, l1=l1)
    if is_turbo:
        return CO2Parameters(0.468678, b, c, -0.00266, -2.14063, l2, 2.5, trg_c, l1=l1)
    return CO2Parameters(0.4851, b, c, -0.00385, -2.39882, l2, 2.5, trg_c, l1=l1)


def temperature_ratio(coolant_temperature_c: np.ndarray, trg_c: float) -> np.ndarray:
    """θ = (T + 273)/(T_trg + 273), capped at 1 (the warm engine)."""
    return np.minimum((np.asarray(coolant_temperature_c, dtype=float) + 273.0) / (trg_c + 273.0), 1.0)


def temperature_factor(coolant_temperature_c: np.ndarray, params: CO2Parameters) -> np.ndarray:
    """θ^(−t) (``temperature_ratio``): > 1 while the engine is cold."""
    return temperature_ratio(coolant_temperature_c, params.trg_c) ** (-params.t)


def fuel_mean_effective_pressure_bar(
    bmep_bar: np.ndarray,
    piston_speed_ms: np.ndarray,
    friction_factor: np.ndarray,
    params: CO2Parameters,
    active_cylinder_ratio: float = 1.0,
) -> np.ndarray:
    """fmep [bar] solving eq. 22–24, in the form stable for a2 → 0: fmep = −2C / (B + √(B² − 4AC))."""
    n = np.asarray(piston_speed_ms, dtype=float)
    bmep = np.asarray(bmep_bar, dtype=float)
    acr = active_cylinder_ratio
    # All cylinders active and no speed term in the curvature (the usual case, on the hot path of every fit and
    # simulation): the same arithmetic without the array operations that would multiply or divide by one.
    quad = params.a2 if params.b2 == 0.0 else params.a2 + params.b2 * n
    lin = params.a + (params.b + params.c * n) * n
    if acr != 1.0:
        quad, lin, bmep = quad / acr**2, lin / acr, bmep / acr
    const = (params.l + (params.l1 + params.l2 * n) * n) * friction_factor - bmep
    root = np.sqrt(np.abs(lin * lin - 4.0 * quad * const))
    denominator = lin + root
    # A zero denominator only occurs with the engine stopped (n = 0 and a = 0 cannot both hold otherwise).
    return np.divide(-2.0 * const, denominator, out=np.zeros_like(const), where=denominator != 0.0)


@dataclass(frozen=True)
class EngineMapContext:
    """What the fuel map needs to know about the engine besides the Willans parameters."""

    capacity_cc: float
    stroke_mm: float
    lower_heating_value_kj_kg: float
    co2_per_fuel_g_per_g: float
    max_bmep_bar: float
    max_piston_speed_ms: float
    ignition_type: str
    technologies: Technologies = Technologies()
    idle_speed_rpm: float = 0.0  # hot idle speed
    idle_fuel_g_s: float | None = None  # hot idle consumption; None: idling follows the map
    idle_load_power_kw: float = 0.0  # what it drives while idling (``simcore.calibrate.vehicle.idle_load_power_kw``)


def _in_region(bmep, piston_speed, ctx: EngineMapContext, region: tuple[float, float]) -> np.ndarray:
    return (bmep <= region[0] * ctx.max_bmep_bar) & (piston_speed <= region[1] * ctx.max_piston_speed_ms)


def _alternatives(ctx: EngineMapContext) -> list[tuple[dict[str, float], float, tuple[float, float]]]:
    """The declared technologies' alternative modes: (multipliers of the base map, active cylinder ratio, region)."""
    tech = ctx.technologies
    alternatives: list[tuple[dict[str, float], float, tuple[float, float]]] = []
    if tech.has_exhaust_gas_recirculation:
        alternatives.append((_EGR["compression" if ctx.ignition_type == "compression" else "positive"], 1.0, _REGION_EGR))
    if tech.has_lean_burn and ctx.ignition_type == "positive":
        alternatives.append((_LEAN_BURN, 1.0, _REGION_LEAN_BURN))
    if tech.has_cylinder_deactivation:
        for ratio in tech.active_cylinder_ratios:
            if 0.0 < ratio < 1.0:
                alternatives.append(({}, ratio, _REGION_CYLINDER_DEACTIVATION))
    return alternatives


def fuel_rate_g_s(
    engine_power_kw: np.ndarray,
    engine_speed_rpm: np.ndarray,
    coolant_temperature_c: np.ndarray,
    params: CO2Parameters,
    ctx: EngineMapContext,
    idling: np.ndarray | None = None,
) -> np.ndarray:
    """Fuel flow [g/s]; 0 where the engine is off (speed 0) or motored (module docstring). ``idling`` marks the
    seconds the running engine is disengaged from the wheels (the idle branch, module docstring)."""
    return fuel_rate_at_friction_g_s(
        engine_power_kw, engine_speed_rpm, temperature_factor(coolant_temperature_c, params), params, ctx, idling
    )


def fuel_rate_at_friction_g_s(
    engine_power_kw: np.ndarray,
    engine_speed_rpm: np.ndarray,
    friction_factor: np.ndarray | float,
    params: CO2Parameters,
    ctx: EngineMapContext,
    idling: np.ndarray | None = None,
) -> np.ndarray:
    """Fuel flow [g/s] for a given friction factor θ^(−t) (1 = warm engine)."""
    return fuel_rate_at_points_g_s(operating_points(engine_power_kw, engine_speed_rpm, ctx, idling), friction_factor,
                                   params, ctx)


@dataclass(frozen=True)
class OperatingPoints:
    """Where the map is evaluated, second by second: what does not depend on its parameters (a calibration
    evaluates the map on the same points hundreds of times)."""

    engine_speed_rpm: np.ndarray
    bmep_bar: np.ndarray
    piston_speed_ms: np.ndarray
    idling: np.ndarray | None = None  # running and disengaged from the wheels (the idle branch)


def operating_points(
    engine_power_kw: np.ndarray, engine_speed_rpm: np.ndarray, ctx: EngineMapContext, idling: np.ndarray | None = None
) -> OperatingPoints:
    """The engine's operating points for power [kW] and speed [rpm] series."""
    speed = np.asarray(engine_speed_rpm, dtype=float)
    power = np.asarray(engine_power_kw, dtype=float)
    return OperatingPoints(speed, brake_mean_effective_pressure_bar(power, speed, ctx.capacity_cc),
                           mean_piston_speed_ms(speed, ctx.stroke_mm), idling)


def fuel_rate_at_points_g_s(
    points: OperatingPoints, friction_factor: np.ndarray | float, params: CO2Parameters, ctx: EngineMapContext
) -> np.ndarray:
    """Fuel flow [g/s] at ``points`` for a given friction factor θ^(−t) (1 = warm engine)."""
    return _fuel_on_branches_g_s(points, friction_factor, params, ctx)[0]


def _fuel_on_branches_g_s(points: OperatingPoints, friction_factor: np.ndarray | float, params: CO2Parameters,
                          ctx: EngineMapContext, log_theta: np.ndarray | None = None,
                          names: tuple[str, ...] = ()) -> tuple[np.ndarray, np.ndarray | None]:
    """Fuel flow [g/s] at ``points`` and, for ``names``, its derivative by each (rows; ``log_theta`` = ln θ for t).

    VVA acts everywhere; EGR, lean burn and cylinder deactivation only in their regions, where the lowest fuel of
    the alternatives is taken (the engine control chooses the cheaper mode), and its derivative with it. While the
    engine idles the declared idle consumption is burnt (module docstring); no fuel where it is off or motored.
    """
    speed = points.engine_speed_rpm
    factor = np.broadcast_to(np.asarray(friction_factor, dtype=float), speed.shape)
    bmep, n = points.bmep_bar, points.piston_speed_ms
    vva = _VVA if ctx.technologies.has_variable_valve_actuation else {}
    base = params.scaled(vva) if vva else params
    fmep = fuel_mean_effective_pressure_bar(bmep, n, factor, base)
    gradient = _fmep_gradient_bar(bmep, n, factor, log_theta, base, 1.0, vva, names) if names else None
    for multipliers, acr, region in _alternatives(ctx):
        inside = _in_region(bmep, n, ctx, region)
        alt_params = base.scaled(multipliers)
        alt = fuel_mean_effective_pressure_bar(bmep, n, factor, alt_params, acr)
        if names:
            combined = {k: vva.get(k, 1.0) * multipliers.get(k, 1.0) for k in {*vva, *multipliers}}
            gradient = np.where(inside & (alt < fmep),
                                _fmep_gradient_bar(bmep, n, factor, log_theta, alt_params, acr, combined, names), gradient)
        fmep = np.where(inside, np.minimum(fmep, alt), fmep)
    fuel = fmep * speed * ctx.capacity_cc / (1200.0 * ctx.lower_heating_value_kj_kg)
    if names:
        gradient = gradient * (speed * ctx.capacity_cc / (1200.0 * ctx.lower_heating_value_kj_kg))
    if points.idling is not None and ctx.idle_fuel_g_s is not None:
        idle_fuel = ctx.idle_fuel_g_s * factor * speed / ctx.idle_speed_rpm
        fuel = np.where(points.idling, idle_fuel, fuel)
        if names:
            idle_gradient = np.array([idle_fuel * -log_theta if name == "t" else np.zeros_like(idle_fuel)
                                      for name in names])
            gradient = np.where(points.idling, idle_gradient, gradient)
    if names:
        gradient = np.where((speed > 0.0) & (fuel > 0.0), gradient, 0.0)
    return np.where(speed > 0.0, np.maximum(fuel, 0.0), 0.0), gradient


# The map's parameters a fit may vary: the rows ``fuel_rate_and_gradient_at_points_g_s`` can give.
MAP_PARAMETERS = ("a", "b", "c", "a2", "b2", "l", "l1", "l2", "t")


def _fmep_gradient_bar(bmep_bar, piston_speed_ms, friction_factor, log_theta, params: CO2Parameters, acr: float,
                       multipliers: dict[str, float], names: tuple[str, ...]) -> np.ndarray:
    """d fmep / d parameter [bar per unit] of one branch of the map (``fuel_mean_effective_pressure_bar`` with the
    parameters ``params`` scaled by ``multipliers``, at ``acr``), for each of ``names`` (rows): the derivative of
    fmep = −2C / (B + √|B² − 4AC|) through A (a2, b2), B (a, b, c) and C (l, l1, l2, and t through θ^(−t))."""
    n = np.asarray(piston_speed_ms, dtype=float)
    quad = (params.a2 + params.b2 * n) / acr**2
    lin = (params.a + (params.b + params.c * n) * n) / acr
    friction = params.l + (params.l1 + params.l2 * n) * n
    const = friction * friction_factor - np.asarray(bmep_bar, dtype=float) / acr
    discriminant = lin * lin - 4.0 * quad * const
    root = np.sqrt(np.abs(discriminant))
    denominator = lin + root
    valid = (denominator != 0.0) & (root != 0.0)
    inverse_root = np.divide(np.sign(discriminant), root, out=np.zeros_like(root), where=valid)
    inverse_denominator = np.divide(1.0, denominator, out=np.zeros_like(root), where=valid)
    # d fmep = by_quad · dA + by_lin · dB + by_const · dC, with d root = (B dB − 2 (C dA + A dC)) / root
    twice_const_over_d2 = 2.0 * const * inverse_denominator * inverse_denominator
    by_quad = -2.0 * const * twice_const_over_d2 * inverse_root
    by_lin = twice_const_over_d2 * (1.0 + lin * inverse_root)
    by_const = -2.0 * inverse_denominator - 2.0 * quad * twice_const_over_d2 * inverse_root
    rows = {  # per unit of each effective parameter
        "a": lambda: by_lin / acr, "b": lambda: by_lin * n / acr, "c": lambda: by_lin * n * n / acr,
        "a2": lambda: by_quad / acr**2, "b2": lambda: by_quad * n / acr**2,
        "l": lambda: by_const * friction_factor, "l1": lambda: by_const * n * friction_factor,
        "l2": lambda: by_const * n * n * friction_factor, "t": lambda: by_const * friction * friction_factor * -log_theta,
    }
    return np.array([rows[name]() * multipliers.get(name, 1.0) for name in names])


def fuel_rate_and_gradient_at_points_g_s(
    points: OperatingPoints, theta: np.ndarray | float, params: CO2Parameters, ctx: EngineMapContext,
    names: tuple[str, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Fuel flow [g/s] at ``points`` with the coolant ratio θ (``temperature_ratio``), as ``fuel_rate_at_points_g_s``
    burns it at θ^(−t), and its derivative with respect to each parameter of ``names`` (rows, ``MAP_PARAMETERS``):
    of the branch of the map each second burns on, 0 where no fuel is burnt."""
    theta = np.broadcast_to(np.asarray(theta, dtype=float), points.engine_speed_rpm.shape)
    return _fuel_on_branches_g_s(points, theta ** -params.t, params, ctx, np.log(theta), names)


def co2_rate_g_s(fuel_g_s: np.ndarray, ctx: EngineMapContext) -> np.ndarray:
    """CO2 flow [g/s] from fuel flow [g/s]."""
    return np.asarray(fuel_g_s, dtype=float) * ctx.co2_per_fuel_g_per_g


def fuel_consumption_l_100km(co2_g_km: float, co2_per_fuel_g_per_g: float, density_g_l: float | None) -> float | None:
    """Fuel consumption [l/100 km] from CO2 [g/km], where the fuel density is known."""
    if not density_g_l:
        return None
    return co2_g_km / co2_per_fuel_g_per_g / density_g_l * 100.0
