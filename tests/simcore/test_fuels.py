"""Fuel properties: defaults are physical, overrides win, bad input names the field."""

import pytest

from simcore import fuels

# Molar masses [g/mol] for the stoichiometric CO2 per gram of a pure compound.
CARBON, HYDROGEN, OXYGEN = 12.011, 1.008, 15.999
CO2 = CARBON + 2 * OXYGEN


def co2_per_gram(n_carbon: int, n_hydrogen: int, n_oxygen: int = 0) -> float:
    return n_carbon * CO2 / (n_carbon * CARBON + n_hydrogen * HYDROGEN + n_oxygen * OXYGEN)


def test_fuel_types_cover_the_regulation_list():
    assert set(fuels.FUEL_TYPES) == {
        "gasoline",
        "diesel",
        "LPG",
        "NG",
        "ethanol",
        "biodiesel",
        "methanol",
        "propane",
    }


@pytest.mark.parametrize(
    ("fuel_type", "formula"),
    [("NG", (1, 4)), ("ethanol", (2, 6, 1)), ("methanol", (1, 4, 1)), ("propane", (3, 8))],
)
def test_default_co2_per_gram_of_pure_compounds_is_stoichiometric(fuel_type, formula):
    assert fuels.fuel_properties(fuel_type).co2_per_fuel_g_per_g == pytest.approx(
        co2_per_gram(*formula), abs=0.01
    )


def test_lpg_default_lies_between_propane_and_butane():
    fuel = fuels.fuel_properties("LPG")
    assert co2_per_gram(3, 8) - 0.01 <= fuel.co2_per_fuel_g_per_g <= co2_per_gram(4, 10) + 0.01
    # Liquid density between propane (about 507 g/l) and butane (about 580 g/l).
    assert 500 < fuel.density_g_l < 590


def test_gaseous_natural_gas_has_no_default_liquid_density():
    assert fuels.fuel_properties("NG").density_g_l is None


@pytest.mark.parametrize("fuel_type", ["gasoline", "diesel", "biodiesel"])
def test_liquid_hydrocarbon_defaults_are_plausible(fuel_type):
    fuel = fuels.fuel_properties(fuel_type)
    # Liquid fuels from FAME (about 77 %, methyl oleate) to gasoline (about 87 %) carbon by mass, LHV 37-44 MJ/kg, 0.72-0.90 kg/l.
    assert 0.76 * 44 / 12 <= fuel.co2_per_fuel_g_per_g <= 0.87 * 44 / 12
    assert 37_000 <= fuel.lower_heating_value_kj_kg <= 44_000
    assert 720 <= fuel.density_g_l <= 900


def test_gasoline_and_diesel_table_values():
    gasoline, diesel = fuels.fuel_properties("gasoline"), fuels.fuel_properties("diesel")
    assert (gasoline.lower_heating_value_kj_kg, gasoline.co2_per_fuel_g_per_g, gasoline.density_g_l) == (
        43200,
        3.17,
        745,
    )
    assert (diesel.lower_heating_value_kj_kg, diesel.co2_per_fuel_g_per_g, diesel.density_g_l) == (
        43100,
        3.16,
        832,
    )


@pytest.mark.parametrize("spelling", ["gasoline", "GASOLINE", " Petrol ", "petrol"])
def test_names_are_case_insensitive_with_petrol_alias(spelling):
    assert fuels.fuel_properties(spelling).fuel_type == "gasoline"


def test_lpg_spelling_is_canonical():
    assert fuels.fuel_properties("lpg").fuel_type == "LPG"
    assert fuels.fuel_properties("ng").fuel_type == "NG"


def test_overrides_win_and_carbon_percentage_converts_with_44_over_12():
    fuel = fuels.fuel_properties(
        "diesel", lower_heating_value_kj_kg=42_700, carbon_content_pct=86.0, density_g_l=835
    )
    assert fuel.lower_heating_value_kj_kg == 42_700
    assert fuel.co2_per_fuel_g_per_g == pytest.approx(0.86 * 44 / 12)
    assert fuel.density_g_l == 835
    assert fuels.fuel_properties("NG", density_g_l=0.75).density_g_l == 0.75


def test_unknown_fuel_names_the_value_and_the_accepted_list():
    with pytest.raises(ValueError, match=r"'kerosene'.*gasoline.*diesel.*LPG.*petrol"):
        fuels.fuel_properties("kerosene")
    with pytest.raises(ValueError, match="None"):
        fuels.fuel_properties(None)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"lower_heating_value_kj_kg": 0}, "lower_heating_value_kj_kg"),
        ({"lower_heating_value_kj_kg": float("nan")}, "lower_heating_value_kj_kg"),
        ({"carbon_content_pct": 120}, "carbon_content_pct"),
        ({"carbon_content_pct": -5}, "carbon_content_pct"),
        ({"density_g_l": "745"}, "density_g_l"),
        ({"density_g_l": True}, "density_g_l"),
    ],
)
def test_bad_overrides_name_the_field(overrides, field):
    with pytest.raises(ValueError, match=field):
        fuels.fuel_properties("gasoline", **overrides)
