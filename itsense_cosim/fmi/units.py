"""FMI unit declarations: ``<BaseUnit>`` attributes and derivative units of unit strings.

Units are parsed by :func:`itsense_cosim.units.parse_unit`. FMI ``<BaseUnit>`` exponents
are integers, so a unit with a fractional exponent (``"N/m^1.5"``) is declared by name only
(:func:`base_unit_attributes` returns None): the FMI standard makes BaseUnit optional, and
importers then compare such units by name.
"""

import re

from ..units import BASE_UNITS, parse_unit

__all__ = ["base_unit_attributes", "derivative_unit"]


def base_unit_attributes(unit: str) -> dict[str, str] | None:
    """The FMI ``<BaseUnit>`` attributes of ``unit``, or None if an exponent is fractional."""
    factor, exponents = parse_unit(unit)
    if any(e.denominator != 1 for e in exponents):
        return None
    base = {name: str(e) for name, e in zip(BASE_UNITS, exponents, strict=True) if e}
    if factor != 1.0:
        base["factor"] = repr(float(factor))
    return base


def derivative_unit(unit: str) -> str:
    """Unit of the time derivative of a quantity in ``unit`` (``"m"`` -> ``"m/s"``)."""
    text = unit.strip()
    if text in ("", "1"):
        return "1/s"
    match = re.match(r"^(.*)/s([0-9]*)$", text)
    if match:
        return f"{match.group(1)}/s{int(match.group(2) or 1) + 1}"
    return f"{text}/s" if "/" not in text else f"{text}.s"
