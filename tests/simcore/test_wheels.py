"""Tyre codes → radii by hand; wheel speed and torque from first principles."""


import pytest

from simcore import wheels


@pytest.mark.parametrize(
    ("code", "width", "aspect", "rim", "load", "speed", "radius_m"),
    [
        # radius = rim · 25.4 mm / 2 + width · aspect
        ("205/55R16", 205, 55, 16, None, None, 0.2032 + 0.11275),
        ("205/55 R16 91V", 205, 55, 16, 91, "V", 0.2032 + 0.11275),
        ("P215/60R17 96T", 215, 60, 17, 96, "T", 0.2159 + 0.129),
        ("225/50R17 89H", 225, 50, 17, 89, "H", 0.2159 + 0.1125),
        ("195/65R15", 195, 65, 15, None, None, 0.1905 + 0.12675),
        ("LT265/75R15", 265, 75, 15, None, None, 0.38925),
        ("215/45 ZR17 91W", 215, 45, 17, 91, "W", 0.2159 + 0.09675),
        ("205/55R16C", 205, 55, 16, None, None, 0.2032 + 0.11275),
        ("205/65R16C 107/105T", 205, 65, 16, 107, "T", 0.2032 + 0.13325),
        ("225/45r17 94w XL", 225, 45, 17, 94, "W", 0.2159 + 0.10125),
        ("195/55R10 84A8", 195, 55, 10, 84, "A8", 0.127 + 0.10725),
    ],
)
def test_parse_and_static_radius(code, width, aspect, rim, load, speed, radius_m):
    dims = wheels.parse_tyre_code(code)
    assert (dims.width_mm, dims.aspect_ratio_pct, dims.rim_diameter_in) == (width, aspect, rim)
    assert (dims.load_index, dims.speed_rating) == (load, speed)
    assert wheels.wheel_radius_m(dims) == pytest.approx(radius_m, abs=1e-9)


def test_dynamic_radius_uses_the_co2mpas_coefficient():
    assert wheels.DYNAMIC_ROLLING_COEFFICIENT == pytest.approx(0.97134, abs=1e-5)
    assert wheels.dynamic_rolling_radius_m("205/55R16 91V") == pytest.approx(0.31595 * 3.05 / 3.14)


@pytest.mark.parametrize(
    "code",
    [
        "",
        "205/55",
        "205-55R16",
        "20555R16",
        "205/55R",
        "205/55X16",
        "205/55R16 91",
        "205/55R16 91I",
        "31x10.50R15",
        "205/55R16 V",
        "2055/55R16",
        "050/55R16",
        "450/55R16",
        "205/15R16",
        "205/110R16",
        "205/55R08",
        "205/55R30",
        "hello",
        "205/55R16 91V extra",
    ],
)
def test_malformed_codes_raise_tyre_code_error_naming_the_code(code):
    with pytest.raises(wheels.TyreCodeError) as raised:
        wheels.parse_tyre_code(code)
    assert repr(code) in str(raised.value)
    assert isinstance(raised.value, ValueError)


def test_format_error_message_tells_the_expected_format():
    with pytest.raises(wheels.TyreCodeError, match=r"expected .*205/55R16 91V"):
        wheels.parse_tyre_code("205 55 16")


def test_out_of_range_message_names_the_dimension():
    with pytest.raises(wheels.TyreCodeError, match=r"width 450 mm is outside 100-400 mm"):
        wheels.parse_tyre_code("450/55R16")


def test_non_string_code_is_rejected():
    with pytest.raises(wheels.TyreCodeError, match="must be a string"):
        wheels.parse_tyre_code(20555)
