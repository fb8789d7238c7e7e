"""SI units and the few non-SI spellings a scenario file may use for convenience.

Every quantity is stored in SI. A scenario may give a bare number, read in the field's SI
unit, or a string such as ``"19 mm"``; the string is converted to SI here and its unit must
have the field's dimension.
"""

import math
import re

from .errors import ScenarioError

__all__ = ["to_si", "UNITS"]

# unit spelling -> (SI unit it converts to, factor)
UNITS: dict[str, tuple[str, float]] = {
    "m": ("m", 1.0), "cm": ("m", 1e-2), "mm": ("m", 1e-3), "um": ("m", 1e-6),
    "s": ("s", 1.0), "ms": ("s", 1e-3), "us": ("s", 1e-6),
    "Hz": ("Hz", 1.0), "kHz": ("Hz", 1e3),
    "N": ("N", 1.0), "mN": ("N", 1e-3), "N/s": ("N/s", 1.0), "mN/s": ("N/s", 1e-3),
    "N m": ("N m", 1.0), "N mm": ("N m", 1e-3), "mN m": ("N m", 1e-3),
    "rad": ("rad", 1.0), "deg": ("rad", math.pi / 180.0),
    "m/s": ("m/s", 1.0), "mm/s": ("m/s", 1e-3),
    "rad/s": ("rad/s", 1.0), "deg/s": ("rad/s", math.pi / 180.0),
    "N/m": ("N/m", 1.0), "N/mm": ("N/m", 1e3),
    "N s/m": ("N s/m", 1.0),
    "N m/rad": ("N m/rad", 1.0), "N m s/rad": ("N m s/rad", 1.0),
    "1/m": ("1/m", 1.0), "1/mm": ("1/m", 1e3),
    "kg": ("kg", 1.0), "g": ("kg", 1e-3),
    "kg m^2": ("kg m^2", 1.0), "g mm^2": ("kg m^2", 1e-9),
    "1": ("1", 1.0),
}

_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")


def to_si(value, unit: str, where: str) -> float:
    """Convert a scenario value to a float in ``unit`` (an SI unit).

    Parameters
    ----------
    value : int, float or str
        A bare number (taken as already in ``unit``) or a quantity string ``"<number> <unit>"``.
    unit : str
        The SI unit the field is stored in, e.g. ``"m"``.
    where : str
        ``file: key`` prefix for error messages.
    """
    if isinstance(value, bool):
        raise ScenarioError(f"{where}: expected a number in {unit}, got a boolean")
    if isinstance(value, (int, float)):
        return float(value)
    if not isinstance(value, str):
        raise ScenarioError(f"{where}: expected a number in {unit}, got {value!r}")
    match = _QUANTITY.match(value)
    if not match:
        raise ScenarioError(f"{where}: expected a number or a quantity like '19 mm', "
                            f"got {value!r}")
    number, spelled = match.groups()
    if not spelled:
        raise ScenarioError(f"{where}: {value!r} is a string without a unit; write a number "
                            f"(read in {unit}) or a quantity with its unit, e.g. '{number} {unit}'")
    if spelled not in UNITS:
        raise ScenarioError(f"{where}: unknown unit {spelled!r} in {value!r}")
    si, factor = UNITS[spelled]
    if si != unit:
        raise ScenarioError(f"{where}: unit {spelled!r} is not a unit of {unit}")
    return float(number) * factor
