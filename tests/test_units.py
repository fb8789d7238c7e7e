"""The unit parser: every spelling the project uses, and equal units written differently."""

from fractions import Fraction

import pytest

from itsense_cosim.errors import ParameterError
from itsense_cosim.units import BASE_UNITS, parse_unit, same_unit

# unit -> its nonzero exponents over the base units (SI definitions of N = kg m / s^2)
EXPONENTS = {
    "N m": {"kg": 1, "m": 2, "s": -2},
    "N m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "1/m^2": {"m": -2},
    "m/s^2": {"m": 1, "s": -2},
    "N/m^1.5": {"kg": 1, "m": Fraction(-1, 2), "s": -2},
    "N/s": {"kg": 1, "m": 1, "s": -3},
    "s/m": {"s": 1, "m": -1},
    "kg m^2": {"kg": 1, "m": 2},
    "rad/s": {"rad": 1, "s": -1},
}


@pytest.mark.parametrize("unit", EXPONENTS)
def test_units_parse_to_their_si_exponents(unit):
    factor, exponents = parse_unit(unit)
    assert factor == 1.0
    assert dict(zip(BASE_UNITS, exponents, strict=True)) == {
        b: Fraction(EXPONENTS[unit].get(b, 0)) for b in BASE_UNITS}


def test_equal_units_written_differently_compare_equal():
    assert same_unit("N*m", "N m") and same_unit("N.m", "kg m^2/s^2") and same_unit("", "1")
    assert same_unit("kg.m2", "kg m^2")
    assert not same_unit("m", "mm") and not same_unit("rad/s", "1/s")
    assert parse_unit("mm/s")[0] == pytest.approx(1e-3)
    with pytest.raises(ParameterError, match="unknown unit 'furlong'"):
        parse_unit("N/furlong")
