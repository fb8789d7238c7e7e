"""Fingertip surfaces written on one line.

``sphere:radius=0.01,center=0.005,0,0`` or ``ellipsoid:semi_axes=0.01,0.01,0.012``,
lengths in m or with a unit (``radius=10 mm``)."""

import numpy as np

from ..errors import ParameterError, ScenarioError
from ..geometry import Ellipsoid, Sphere
from ..units import to_si

__all__ = ["parse_tip", "describe_tip", "TIP_KEYS"]

TIP_KEYS = {"sphere": {"radius": 1, "center": 3}, "ellipsoid": {"semi_axes": 3, "center": 3}}
"""Each fingertip kind's keys and how many numbers each takes."""


def parse_tip(spec: str, where: str = "--tip") -> Sphere | Ellipsoid:
    """The fingertip surface (sensor frame, m) of a spec ``kind:key=value[,value...],...``.

    Parameters
    ----------
    spec : str
        ``sphere:radius=R[,center=x,y,z]`` or ``ellipsoid:semi_axes=a,b,c[,center=x,y,z]``;
        ``center`` defaults to the sensor origin.
    where : str
        What the spec is, for messages.

    Raises
    ------
    ParameterError
        Naming the kind, key or value that is wrong and what was expected.
    """
    kind, colon, rest = str(spec).partition(":")
    kind = kind.strip().lower()
    if kind not in TIP_KEYS:
        raise ParameterError(f"{where}: unknown fingertip {kind!r} in {spec!r}; expected "
                             f"{' or '.join(TIP_KEYS)}, e.g. 'sphere:radius=0.01'")
    keys = TIP_KEYS[kind]
    values = _key_values(rest if colon else "", f"{where} {kind}", keys)
    for key, numbers in values.items():
        if len(numbers) != keys[key]:
            raise ParameterError(f"{where} {kind}: {key}: expected {keys[key]} number"
                                 f"{'s' if keys[key] > 1 else ''}, got {len(numbers)}")
    size = "radius" if kind == "sphere" else "semi_axes"
    if size not in values:
        raise ParameterError(f"{where} {kind}: missing {size}, e.g. "
                             f"'{kind}:{size}={'0.01' if kind == 'sphere' else '0.01,0.01,0.012'}'")
    center = values.get("center", (0.0, 0.0, 0.0))
    try:
        if kind == "sphere":
            return Sphere(values["radius"][0], center)
        return Ellipsoid(values["semi_axes"], center)
    except ParameterError as exc:
        raise ParameterError(f"{where} {kind}: {exc}") from None


def describe_tip(tip) -> str:
    """The spec of fingertip surface ``tip`` that :func:`parse_tip` reads back.

    Spheres and ellipsoids without a rotation have a spec, to the last bit; other surfaces
    are described by their class name.
    """
    def numbers(values):
        """The numbers ``values``, comma-separated, to the last bit."""
        return ",".join(repr(float(v)) for v in np.ravel(values))

    if isinstance(tip, Sphere):
        return f"sphere:radius={numbers([tip.radius])},center={numbers(tip.center)}"
    if isinstance(tip, Ellipsoid) and (tip.rotation is None
                                       or np.array_equal(tip.rotation, np.eye(3))):
        return f"ellipsoid:semi_axes={numbers(tip.semi_axes)},center={numbers(tip.center)}"
    return type(tip).__name__


def _key_values(text: str, where: str, keys) -> dict:
    """``key=v1,v2,...,key2=...`` -> key -> tuple of lengths (m), for keys among ``keys``.

    A comma-separated item with ``=`` starts a new key, one without continues the last."""
    out, key = {}, None
    for item in (part.strip() for part in text.split(",")) if text.strip() else ():
        name, eq, value = item.partition("=")
        if eq:
            key = name.strip().lower()
            if key not in keys:
                raise ParameterError(f"{where}: unknown key {key!r}; expected "
                                     f"{', '.join(keys)}")
            if key in out:
                raise ParameterError(f"{where}: {key} given twice")
            out[key] = []
        elif key is None:
            raise ParameterError(f"{where}: expected key=value, got {item!r}")
        else:
            value = item
        out[key].append(_length(value.strip(), f"{where}: {key}"))
    return {k: tuple(v) for k, v in out.items()}


def _length(text: str, where: str) -> float:
    """A length (m) written as a number in m or a quantity such as ``10 mm``."""
    try:
        return float(text)
    except ValueError:
        pass
    try:
        return to_si(text, "m", where)
    except ScenarioError as exc:
        raise ParameterError(str(exc)) from None
