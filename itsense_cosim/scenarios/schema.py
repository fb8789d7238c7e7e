"""A small typed schema for scenario files: fields with type, SI unit, range and default.

Validation collects every problem before raising, so a user fixes a file in one pass; each
problem names the file (or ``--set``, or nothing for a key set from Python), the dotted key
and what was expected.
"""

import math
from dataclasses import dataclass, field
from typing import Any

from ..errors import ScenarioError
from ..units import to_si

__all__ = ["Field", "Section", "validate"]


@dataclass(frozen=True)
class Field:
    """One scenario key.

    Parameters
    ----------
    kind : {"float", "int", "bool", "str", "vector"}
        Value type; ``float`` and ``vector`` values are converted to ``unit``.
    default : object
        Value when the key is absent; ``None`` makes the key required.
    unit : str
        SI unit of ``float``/``vector`` values (``"1"`` for dimensionless).
    lower, upper : float
        Inclusive bounds (``None`` for none); ``lower_open`` makes the lower bound strict.
    choices : tuple of str
        Allowed values of a ``str`` field.
    size : int
        Length of a ``vector`` field.
    description : str
        What the key means, shown in errors and documentation.
    """

    kind: str
    default: Any = None
    unit: str = "1"
    lower: float | None = None
    upper: float | None = None
    lower_open: bool = False
    choices: tuple = ()
    size: int = 3
    description: str = ""

    def expectation(self) -> str:
        """What a valid value is, in words, e.g. ``"a number in m >= 0"``: for error messages."""
        if self.kind == "bool":
            return "true or false"
        if self.kind == "str":
            return "one of " + ", ".join(repr(c) for c in self.choices) if self.choices \
                else "a string"
        if self.kind == "int":
            what = "an integer"
        elif self.kind == "vector":
            what = f"a list of {self.size} numbers in {self.unit}"
        else:
            what = f"a number in {self.unit}"
        bounds = []
        if self.lower is not None:
            bounds.append(f"{'>' if self.lower_open else '>='} {self.lower:g}")
        if self.upper is not None:
            bounds.append(f"<= {self.upper:g}")
        return what + (" " + " and ".join(bounds) if bounds else "")

    def convert(self, value, where: str):
        """The scenario ``value`` checked and converted to SI (``unit``).

        A number is taken as already in ``unit``, a quantity string ``"<number> <unit>"``
        converted (:func:`~itsense_cosim.units.to_si`). Raises ScenarioError naming
        ``where`` (``file: key``) and :meth:`expectation` when the value does not fit.
        """
        def fail(got):
            return ScenarioError(f"{where}: expected {self.expectation()}, got {got!r}")

        if self.kind == "bool":
            if not isinstance(value, bool):
                raise fail(value)
            return value
        if self.kind == "str":
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise fail(value)
            return value
        if self.kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise fail(value)
            self._check_range(value, where)
            return value
        if self.kind == "vector":
            if not isinstance(value, (list, tuple)) or len(value) != self.size:
                raise fail(value)
            numbers = tuple(self._number(v, f"{where}[{i}]") for i, v in enumerate(value))
            for i, number in enumerate(numbers):
                self._check_range(number, f"{where}[{i}]")
            return numbers
        number = self._number(value, where)
        self._check_range(number, where)
        return number

    def _number(self, value, where):
        number = to_si(value, self.unit, where)
        if not math.isfinite(number):
            raise ScenarioError(f"{where}: expected a finite number in {self.unit}, got {value!r}")
        return number

    def _check_range(self, number, where):
        low_bad = self.lower is not None and (
            number <= self.lower if self.lower_open else number < self.lower)
        high_bad = self.upper is not None and number > self.upper
        if low_bad or high_bad:
            raise ScenarioError(f"{where}: expected {self.expectation()}, got {number:g}")


@dataclass(frozen=True)
class Section:
    """A table of fields (and nested sections)."""

    fields: dict = field(default_factory=dict)
    description: str = ""


def validate(raw: dict, schema: Section, source: str, origins: dict | None = None) -> dict:
    """Check ``raw`` against ``schema`` and return the values in SI with defaults filled in.

    Parameters
    ----------
    raw : dict
        The parsed TOML (with any overrides already applied).
    schema : Section
        The expected structure.
    source : str
        Name of the scenario file, used in messages.
    origins : dict, optional
        Dotted key -> where that value came from (e.g. ``"--set"``), overriding ``source``;
        ``""`` names the key alone (a value given in Python).

    Raises
    ------
    ScenarioError
        Listing every problem found, one per line.
    """
    problems: list[str] = []
    result = _validate_section(raw, schema, source, origins or {}, "", problems)
    if problems:
        raise ScenarioError("\n".join(problems))
    return result


def _validate_section(raw, schema, source, origins, prefix, problems):
    out = {}
    if not isinstance(raw, dict):
        problems.append(f"{source}: {prefix.rstrip('.')}: expected a table")
        return out
    for key in raw:
        if key not in schema.fields:
            known = ", ".join(sorted(schema.fields))
            problems.append(f"{_where(origins, source, prefix + key)}: unknown key "
                            f"(known keys here: {known})")
    for key, spec in schema.fields.items():
        dotted = prefix + key
        where = _where(origins, source, dotted)
        if isinstance(spec, Section):
            out[key] = _validate_section(raw.get(key, {}), spec, source, origins,
                                         dotted + ".", problems)
            continue
        if key not in raw:
            if spec.default is None:
                problems.append(f"{where}: missing required key ({spec.expectation()})")
            else:
                out[key] = spec.default
            continue
        try:
            out[key] = spec.convert(raw[key], where)
        except ScenarioError as exc:
            problems.append(str(exc))
    return out


def _where(origins: dict, source: str, dotted: str) -> str:
    """``origin: key`` for a problem with ``dotted``, or the key alone for an origin ``""``."""
    origin = origins.get(dotted, source)
    return f"{origin}: {dotted}" if origin else dotted
