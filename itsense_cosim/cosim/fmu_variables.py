"""An FMU's variables as typed ports, parameters and checked start values.

Types are named as in FMI 3 (``Float64``, ``Float32``, ``Int8`` .. ``UInt64``, ``Boolean``,
``String``, ``Enumeration``); FMI 2's ``Real`` is ``Float64`` and ``Integer`` is ``Int32``.
A variable's unit is its own ``unit`` attribute, else that of its declared type (FMI 2
``<TypeDefinitions>``, FMI 3 ``<Float64Type unit=...>``), else ``"1"``; a unit the FMU
defines with a ``<BaseUnit>`` is a :class:`~itsense_cosim.units.DefinedUnit`, compared by
that definition (exponents, factor, offset) rather than by its spelling.

Variables named ``base[1] .. base[n]`` of one type and unit
(:func:`~itsense_cosim.units.same_unit`), or ``base[i,j]`` over a whole matrix, column by
column, as the project's exporter flattens matrices, form one vector port ``base``; any
other name is a scalar port.
"""

import math
import re
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..plant.parameters import Parameter
from ..units import BASE_UNITS, DefinedUnit, same_unit
from .block import Port

__all__ = ["FLOATS", "INTEGER_RANGES", "TypedParameter", "TypedPort", "check_value",
           "group_ports", "items_of", "parameters", "port_dtype", "type_of", "unit_definitions",
           "unit_of"]

FLOATS = ("Float64", "Float32")
# Range of every integer type (FMI 2's Integer is a 32-bit int).
INTEGER_RANGES = {f"{sign}Int{bits}": ((0, 2**bits - 1) if sign else
                                       (-(2**(bits - 1)), 2**(bits - 1) - 1))
                  for sign in ("", "U") for bits in (8, 16, 32, 64)}
_FMI2_NAMES = {"Real": "Float64", "Integer": "Int32"}
_ELEMENT = re.compile(r"^(.+)\[([0-9]+(?:,[0-9]+)?)\]$")


@dataclass(frozen=True)
class TypedPort(Port):
    """A :class:`~itsense_cosim.cosim.block.Port` of an FMU with its FMI variable type.

    Parameters
    ----------
    type : str
        FMI 3 type name (see the module docstring); native ports are ``Float64``.
    items : tuple of (str, int)
        The enumeration's items ``(name, value)``; empty for other types.
    """

    type: str = "Float64"
    items: tuple = ()


@dataclass(frozen=True)
class TypedParameter:
    """A parameter that is not a float: integer, Boolean, String or Enumeration.

    Parameters
    ----------
    name : str
        The FMI variable's name.
    type : str
        FMI 3 type name.
    default : object
        The start value (None if the FMU gives none).
    description : str
        The variable's description in the modelDescription.
    items : tuple of (str, int)
        The enumeration's items; empty for other types.
    """

    name: str
    type: str
    default: object = None
    description: str = ""
    items: tuple = ()


def type_of(variable) -> str:
    """The FMI 3 type name of ``variable``, an fmpy model variable."""
    return _FMI2_NAMES.get(variable.type, variable.type)


def unit_definitions(md) -> dict:
    """``{unit name: DefinedUnit}`` of the units an FMU defines with a ``<BaseUnit>``.

    ``md`` is the FMU's fmpy ModelDescription."""
    out = {}
    for unit in md.unitDefinitions or ():
        base = unit.baseUnit
        if base is not None:
            out[unit.name] = DefinedUnit(unit.name, [int(getattr(base, b)) for b in BASE_UNITS],
                                         float(base.factor), float(base.offset))
    return out


def unit_of(variable, definitions=None) -> str:
    """The unit of ``variable`` (an fmpy model variable), or its declared type's, or ``"1"``.

    It is a :class:`~itsense_cosim.units.DefinedUnit` when ``definitions`` (from
    :func:`unit_definitions`) hold it."""
    declared = getattr(variable, "declaredType", None)
    name = variable.unit or (declared.unit if declared is not None else None) or "1"
    return (definitions or {}).get(name, name)


def items_of(variable) -> tuple:
    """``((name, value), ...)`` of an enumeration ``variable``'s declared type, else ``()``."""
    declared = getattr(variable, "declaredType", None)
    if type_of(variable) != "Enumeration" or declared is None:
        return ()
    return tuple((item.name, int(item.value)) for item in declared.items)


def port_dtype(port) -> np.dtype:
    """The numpy type the values of ``port`` are held in (floats for native ports)."""
    kind = getattr(port, "type", "Float64")
    if kind in FLOATS:
        return np.dtype(float)
    if kind == "UInt64":
        return np.dtype(np.uint64)
    return np.dtype({"Boolean": bool, "String": object}.get(kind, np.int64))


def check_value(kind: str, value, what: str, items: tuple = ()):
    """``value`` as the Python value of an FMI type, checked.

    Floats must be finite reals; integers exact integers within their type's range;
    Booleans ``bool``; Strings ``str``; an enumeration one of its item values or names.

    Parameters
    ----------
    kind : str
        The FMI 3 type name (``"Float64"``, ``"Int32"``, ``"Boolean"``, ``"Enumeration"``...).
    value : object
        The value given.
    what : str
        What the value is for, named in the error message.
    items : tuple
        ``((name, value), ...)`` of an enumeration (:func:`items_of`); ``()`` otherwise.

    Raises
    ------
    ParameterError
        When ``value`` is not a value of ``kind``.
    """
    if kind in FLOATS:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float,
                                                                          np.number)):
            raise ParameterError(f"{what}: expects a finite real value ({kind}), got "
                                 f"{value!r}")
        if not math.isfinite(float(value)):
            raise ParameterError(f"{what}: expects a finite real value ({kind}), got "
                                 f"{value!r}")
        return float(value)
    if kind == "Boolean":
        if not isinstance(value, (bool, np.bool_)):
            raise ParameterError(f"{what}: expects a Boolean (True or False), got {value!r}")
        return bool(value)
    if kind == "String":
        if not isinstance(value, str):
            raise ParameterError(f"{what}: expects a string, got {value!r}")
        return value
    if kind == "Enumeration":
        names = dict(items)
        if isinstance(value, str) and value in names:
            return names[value]
        if _is_integer(value) and (not items or int(value) in names.values()):
            return int(value)
        listed = ", ".join(f"{n}={v}" for n, v in items)
        raise ParameterError(f"{what}: expects an item of the enumeration ({listed}), got "
                             f"{value!r}")
    lo, hi = INTEGER_RANGES[kind]
    if not _is_integer(value) or not lo <= int(value) <= hi:
        raise ParameterError(f"{what}: expects an integer in [{lo}, {hi}] ({kind}), got "
                             f"{value!r}")
    return int(value)


def _is_integer(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _scalar_port(v, definitions) -> TypedPort:
    return TypedPort(v.name, 1, unit_of(v, definitions), v.description or "", (), type_of(v),
                     items_of(v))


def _ordered(members):
    """The members sorted as one vector or column-major matrix, or None if not whole."""
    indices = [i for i, _ in members]
    if any(not i for i in indices):
        return None
    if all(len(i) == 1 for i in indices):
        if sorted(indices) == [(k,) for k in range(1, len(indices) + 1)]:
            return sorted(members, key=lambda m: m[0])
        return None
    if all(len(i) == 2 for i in indices):
        rows, cols = max(i[0] for i in indices), max(i[1] for i in indices)
        if sorted(indices) == [(r, c) for r in range(1, rows + 1) for c in range(1, cols + 1)]:
            return sorted(members, key=lambda m: (m[0][1], m[0][0]))
    return None


def group_ports(variables, causality: str, definitions=None) -> tuple:
    """``(ports, {port name: [variables]})`` of ``causality``, vectors grouped by base name.

    Parameters
    ----------
    variables : sequence
        The fmpy model variables.
    causality : {"input", "output"}
        Which variables become ports.
    definitions : dict, optional
        The FMU's units (:func:`unit_definitions`).
    """
    groups: dict[str, list] = {}
    for v in variables:
        if v.causality != causality:
            continue
        match = _ELEMENT.match(v.name)
        base = match.group(1) if match else v.name
        index = tuple(int(i) for i in match.group(2).split(",")) if match else ()
        groups.setdefault(base, []).append((index, v))
    ports, variables_of = [], {}
    for base, members in groups.items():
        key = _ordered(members)
        first = key[0][1] if key else None
        uniform = key is not None and all(
            type_of(v) == type_of(first) and items_of(v) == items_of(first)
            and same_unit(unit_of(first, definitions), unit_of(v, definitions))
            for _, v in key)
        if not uniform:
            # Not a whole vector or matrix of one type and unit: scalar ports.
            for _, v in members:
                ports.append(_scalar_port(v, definitions))
                variables_of[v.name] = [v]
            continue
        labels = tuple("_".join(map(str, i)) for i, _ in key)
        ports.append(TypedPort(base, len(key), unit_of(first, definitions),
                               first.description or "",
                               labels, type_of(first), items_of(first)))
        variables_of[base] = [v for _, v in key]
    return tuple(ports), variables_of


def parameters(variables, label: str, definitions=None) -> tuple:
    """Float parameters as :class:`Parameter`, the others as :class:`TypedParameter`.

    Parameters
    ----------
    variables : sequence
        The fmpy model variables, of which those of causality parameter are taken.
    label : str
        Names the FMU in error messages.
    definitions : dict, optional
        The FMU's units (:func:`unit_definitions`).
    """
    out = []
    for v in variables:
        if v.causality != "parameter":
            continue
        kind = type_of(v)
        if kind in FLOATS:
            default = float(v.start) if v.start is not None else 0.0
            lo = float(v.min) if v.min is not None else -math.inf
            hi = float(v.max) if v.max is not None else math.inf
            out.append(Parameter(v.name, unit_of(v, definitions), default, min(lo, default),
                                 max(hi, default), v.description or ""))
        elif kind in ("Binary", "Clock"):
            continue  # refused as start values; listed nowhere
        else:
            start = None if v.start is None else _parse_start(v, kind, label)
            out.append(TypedParameter(v.name, kind, start, v.description or "",
                                      items_of(v)))
    return tuple(out)


def _parse_start(v, kind: str, label: str):
    """The modelDescription's start text of ``v`` as a value of its type."""
    text = v.start
    try:
        if kind == "Boolean":
            return text in ("true", "1", True)
        if kind == "String":
            return str(text)
        return int(text)
    except ValueError as exc:
        raise ParameterError(f"{label}: variable {v.name!r} has start {text!r}, not a "
                             f"{kind} value") from exc
