"""Unit strings: the one parser of every unit the project reads or writes, and SI conversion.

A unit is a product of symbols with optional exponents, separated by ``.``, ``*`` or
spaces; every part after a ``/`` is in the denominator, so ``"N m/rad/s"`` is
``N m rad^-1 s^-1``: ``"N.m"``, ``"N m"``, ``"N*m"``, ``"kg.m2"``, ``"kg m^2"``, ``"m/s^2"``,
``"N m/rad"``, ``"1/m^2"``, ``"s/m"``.
An exponent may be written with a caret and may be a decimal fraction (``"N/m^1.5"``, the
Hunt-Crossley stiffness). ``""`` and ``"1"`` are dimensionless. :func:`parse_unit` reduces
a unit to a factor and exponents over :data:`BASE_UNITS`, so two spellings of one unit
compare equal (:func:`same_unit`).

A unit an FMU declares (``<UnitDefinitions>``: base-unit exponents, ``factor`` and
``offset``) is a :class:`DefinedUnit`: its name, as the FMU spells it, carrying that
definition, which :func:`parse_unit` and :func:`same_unit` use instead of the spelling.

Every quantity is stored in SI. A scenario may give a bare number, read in the field's SI
unit, or a string such as ``"19 mm"``; :func:`to_si` converts the string to SI, and its unit
must have the field's dimension.
"""

import math
import re
from fractions import Fraction

from .errors import ParameterError, ScenarioError

__all__ = ["BASE_UNITS", "DefinedUnit", "parse_unit", "same_unit", "to_si"]

# Order and names of the base units (those of the FMI BaseUnit attributes).
BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

# symbol -> (factor to SI, exponents over BASE_UNITS)
_SYMBOLS = {
    "kg": (1.0, (1, 0, 0, 0, 0, 0, 0, 0)),
    "g": (1e-3, (1, 0, 0, 0, 0, 0, 0, 0)),
    "m": (1.0, (0, 1, 0, 0, 0, 0, 0, 0)),
    "cm": (1e-2, (0, 1, 0, 0, 0, 0, 0, 0)),
    "mm": (1e-3, (0, 1, 0, 0, 0, 0, 0, 0)),
    "um": (1e-6, (0, 1, 0, 0, 0, 0, 0, 0)),
    "s": (1.0, (0, 0, 1, 0, 0, 0, 0, 0)),
    "ms": (1e-3, (0, 0, 1, 0, 0, 0, 0, 0)),
    "us": (1e-6, (0, 0, 1, 0, 0, 0, 0, 0)),
    "A": (1.0, (0, 0, 0, 1, 0, 0, 0, 0)),
    "K": (1.0, (0, 0, 0, 0, 1, 0, 0, 0)),
    "mol": (1.0, (0, 0, 0, 0, 0, 1, 0, 0)),
    "cd": (1.0, (0, 0, 0, 0, 0, 0, 1, 0)),
    "rad": (1.0, (0, 0, 0, 0, 0, 0, 0, 1)),
    "deg": (math.pi / 180.0, (0, 0, 0, 0, 0, 0, 0, 1)),
    "N": (1.0, (1, 1, -2, 0, 0, 0, 0, 0)),
    "mN": (1e-3, (1, 1, -2, 0, 0, 0, 0, 0)),
    "J": (1.0, (1, 2, -2, 0, 0, 0, 0, 0)),
    "W": (1.0, (1, 2, -3, 0, 0, 0, 0, 0)),
    "Pa": (1.0, (1, -1, -2, 0, 0, 0, 0, 0)),
    "Hz": (1.0, (0, 0, -1, 0, 0, 0, 0, 0)),
    "kHz": (1e3, (0, 0, -1, 0, 0, 0, 0, 0)),
    "V": (1.0, (1, 2, -3, -1, 0, 0, 0, 0)),
    "1": (1.0, (0, 0, 0, 0, 0, 0, 0, 0)),
}
_TOKEN = re.compile(r"^([A-Za-z]+|1)(?:\^?(-?[0-9]+(?:\.[0-9]+)?))?$")
# A dot separates symbols ("N.m") unless it is the decimal point of an exponent.
_SEPARATOR = re.compile(r"(?:[* ]|\.(?=[A-Za-z]))+")


class DefinedUnit(str):
    """A unit name with its definition: factor, offset and base-unit exponents.

    One unit is ``factor`` times the product of the base units to ``exponents``, plus
    ``offset`` (SI value = factor * value + offset).

    Parameters
    ----------
    name : str
        The unit's name, as its source spells it (``"degC"``, ``"Newton"``).
    exponents : sequence of int or Fraction
        Powers of :data:`BASE_UNITS`, in their order.
    factor : float
        SI value of one unit, offset aside.
    offset : float
        SI value of the unit's zero (273.15 for ``degC`` over K).
    """

    exponents: tuple
    factor: float
    offset: float

    def __new__(cls, name: str, exponents, factor: float = 1.0, offset: float = 0.0):
        self = super().__new__(cls, name)
        exponents = tuple(Fraction(e) for e in exponents)
        if len(exponents) != len(BASE_UNITS) or not (math.isfinite(factor) and factor > 0
                                                      and math.isfinite(offset)):
            raise ParameterError(f"unit {name!r}: expected {len(BASE_UNITS)} exponents, a "
                                 f"factor > 0 and a finite offset, got {exponents}, "
                                 f"{factor!r}, {offset!r}")
        self.exponents, self.factor, self.offset = exponents, float(factor), float(offset)
        return self

    def __getnewargs__(self):
        # Copies and pickles (a DataFrame's attrs are deep-copied) rebuild the definition.
        return str(self), self.exponents, self.factor, self.offset


def parse_unit(unit: str, argument: str = "unit") -> tuple[float, tuple[Fraction, ...]]:
    """Return ``(factor, exponents)`` of ``unit`` over :data:`BASE_UNITS`.

    The exponents are exact fractions (integers for every unit without a fractional power),
    so two spellings of one unit compare equal.

    Parameters
    ----------
    unit : str
        A unit string (see the module docstring).
    argument : str
        What ``unit`` is, for the error message.

    Returns
    -------
    factor : float
        The SI value of one ``unit`` (``1e-3`` for ``"mm"``).
    exponents : tuple of fractions.Fraction
        The powers of the base units, in the order of :data:`BASE_UNITS`.

    Raises
    ------
    ParameterError
        If ``unit`` is not a string built from the known symbols; the message names
        ``argument``.

    Notes
    -----
    A :class:`DefinedUnit` gives its own factor and exponents, whatever its spelling; its
    offset is not part of the result.
    """
    if isinstance(unit, DefinedUnit):
        return unit.factor, unit.exponents
    if not isinstance(unit, str):
        raise ParameterError(f"{argument}: expected a unit string, got {unit!r}")
    text = unit.strip()
    if text in ("", "1"):
        return 1.0, (Fraction(0),) * len(BASE_UNITS)
    parts = text.split("/")
    if not all(p.strip() for p in parts):
        raise ParameterError(f"{argument}: expected units on both sides of each '/', got "
                             f"{unit!r}")
    factor, exponents = 1.0, [Fraction(0)] * len(BASE_UNITS)
    for sign, part in zip((1, *[-1] * (len(parts) - 1)), parts, strict=True):
        for token in _SEPARATOR.split(part.strip()):
            match = _TOKEN.match(token)
            if not match or match.group(1) not in _SYMBOLS:
                raise ParameterError(
                    f"{argument}: unknown unit {token!r} in {unit!r}; known: "
                    f"{', '.join(sorted(_SYMBOLS))}"
                )
            power = sign * Fraction(match.group(2) or 1)
            f, exps = _SYMBOLS[match.group(1)]
            factor *= f ** float(power)
            exponents = [e + power * x for e, x in zip(exponents, exps, strict=True)]
    return factor, tuple(exponents)


def same_unit(a: str, b: str) -> bool:
    """Whether unit strings ``a`` and ``b`` denote the same unit.

    ``"N m"``, ``"N.m"`` and ``"N*m"`` are one unit, as are ``""`` and ``"1"``; a
    :class:`DefinedUnit` is compared by its definition (offset included), so an FMU's
    ``"metre"`` declared as m is ``"m"``; strings neither defined nor known to the parser
    are the same only if they are spelled the same.
    """
    offsets = [getattr(u, "offset", 0.0) for u in (a, b)]
    try:
        fa, ea = parse_unit(a or "1")
        fb, eb = parse_unit(b or "1")
    except ParameterError:
        return (a or "1").strip() == (b or "1").strip()
    return (ea == eb and math.isclose(fa, fb, rel_tol=1e-12)
            and math.isclose(*offsets, rel_tol=1e-12, abs_tol=1e-12))


_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")


def to_si(value, unit: str, where: str) -> float:
    """Convert a scenario value to a float in ``unit`` (an SI unit).

    Parameters
    ----------
    value : int, float or str
        A bare number (taken as already in ``unit``) or a quantity string ``"<number> <unit>"``
        whose unit has the dimension of ``unit``.
    unit : str
        The SI unit the field is stored in, e.g. ``"m"``.
    where : str
        ``file: key`` prefix for error messages.

    Raises
    ------
    ScenarioError
        If ``value`` is not a number or a quantity in a known unit of ``unit``'s dimension.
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
    try:
        factor, exponents = parse_unit(spelled, where)
    except ParameterError:
        raise ScenarioError(f"{where}: unknown unit {spelled!r} in {value!r}") from None
    si_factor, si_exponents = parse_unit(unit, f"{where}: field unit")
    if exponents != si_exponents:
        raise ScenarioError(f"{where}: unit {spelled!r} is not a unit of {unit}")
    return float(number) * factor / si_factor
