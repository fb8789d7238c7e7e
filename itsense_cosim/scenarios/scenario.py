"""Loading scenario files and applying overrides (``--set KEY=VALUE`` or a dict).

An override of ``object.radius`` keeps the surface under the fingertip: an object placed at
``object.position`` moves along ``control.approach_direction`` by the change of radius,
unless the same overrides set ``object.position`` or ``object.placement`` (a
:class:`ScenarioNote` says where it moved).
"""

import copy
import tomllib
import warnings
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import ParameterError, ScenarioError
from ..plant.urdf import FINGERS
from .schema import validate
from .spec import scenario_schema

__all__ = ["Scenario", "ScenarioNote", "load_scenario", "parse_override", "SCENARIO_DIR",
           "builtin_scenario", "builtin_names", "read_toml"]

SCENARIO_DIR = Path(str(resources.files("itsense_cosim.scenarios") / "builtin"))
"""The built-in scenarios and sweeps: package data (in the repository a link to the
top-level ``scenarios/``, which users read and edit)."""


class ScenarioNote(UserWarning):
    """A key the overrides did not set was changed: an object moved with its new radius.

    The message names the key and its new value.
    """


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: ``values`` holds every key in SI units, defaults filled in.

    Use :func:`load_scenario` to read one; :meth:`with_overrides` derives a variant.
    """

    name: str
    source: str
    raw: dict
    values: dict

    def __repr__(self) -> str:
        """The name and file, not every value (:attr:`values` holds them)."""
        return f"Scenario({self.name!r}, source={self.source!r})"

    def get(self, dotted: str):
        """The validated value (SI) of the ``dotted`` key, such as ``"object.radius"``.

        Raises ScenarioError naming the key when the scenario has no such key.
        """
        node = self.values
        for part in dotted.split("."):
            if not isinstance(node, dict) or part not in node:
                raise ScenarioError(f"{self.source}: {dotted}: no such key")
            node = node[part]
        return node

    def with_overrides(self, overrides) -> "Scenario":
        """A new scenario with ``overrides`` applied.

        Parameters
        ----------
        overrides : dict or iterable of str
            ``{"object.radius": 0.025}`` or ``["object.radius=0.025", ...]``; a changed
            radius moves an object at ``object.position`` as :func:`load_scenario` says.
        """
        return _build(self.raw, self.source, overrides)


def parse_override(text: str):
    """The ``(key, value)`` of an override ``text`` of the form ``KEY=VALUE``.

    VALUE is read as TOML (numbers, booleans, lists, quoted strings) and taken as a plain
    string when it is not valid TOML (``--set estimator.method=rls``). Raises ScenarioError
    when ``text`` has no ``=`` or no key.
    """
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(f"--set {text!r}: expected KEY=VALUE, e.g. object.radius=0.025")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    return key, parsed


def _set_dotted(tree: dict, dotted: str, value, origin: str):
    parts = dotted.split(".")
    node = tree
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            where = f"{origin}: {dotted}" if origin else dotted
            raise ScenarioError(f"{where}: {part!r} is not a table")
        node = child
    node[parts[-1]] = value


def _build(raw: dict, source: str, overrides) -> Scenario:
    """The scenario of ``raw`` with ``overrides``, validated once.

    Problems with an override name it as ``--set`` when it was written ``KEY=VALUE``, else
    by its key alone (the Python API).
    """
    if isinstance(overrides, dict):
        items, origin = list(overrides.items()), ""
    else:
        items, origin = [parse_override(text) for text in overrides], "--set"
    changed = _applied(raw, items, origin)
    try:
        schema = _schema(changed, source)
    except ParameterError as exc:  # only a URDF finger can fail to build here
        raise ScenarioError(f"{source}: finger.urdf: {exc}") from None
    values = validate(changed, schema, source, _origins(items, origin))
    moved = _kept_under_fingertip(raw, schema, items, origin, values)
    if moved is not None:
        # A moved position is a vector of finite floats, which the position field (no
        # bounds) takes as they are: validating again could not change or refuse it.
        _set_dotted(changed, "object.position", moved, origin)
        values["object"]["position"] = tuple(moved)
    return Scenario(name=values["name"] or Path(source).stem, source=source, raw=changed,
                    values=values)


_SCHEMAS = {}
"""The schemas of built-in fingers by what decides them (see :func:`_schema`)."""


def _schema(raw: dict, source: str):
    """:func:`~.spec.scenario_schema` of ``raw``, kept per chain, tip, object and scheme.

    Building its sections from the finger model's parameters is most of a warm load;
    a schema is never changed, and its defaults are immutable. A URDF finger's
    depends on its file, and is built each time.
    """
    tables = [raw.get(t) if isinstance(raw.get(t), dict) else {}
              for t in ("object", "finger", "simulation")]
    key = (tables[0].get("kind"), tables[1].get("chain"), tables[1].get("tip"),
           tables[2].get("scheme"))
    if "urdf" in tables[1] or not all(k is None or isinstance(k, str) for k in key):
        return scenario_schema(raw, scenario_folder(source))
    # A chain registered anew in FINGERS (a user's own finger) is a new schema.
    key += (FINGERS.get(key[1] or "planar_two_link"),)
    if key not in _SCHEMAS:
        _SCHEMAS[key] = scenario_schema(raw, scenario_folder(source))
    return _SCHEMAS[key]


def _applied(raw: dict, items, origin: str) -> dict:
    """A copy of ``raw`` with the overrides ``items`` ((dotted key, value) pairs) set."""
    raw = copy.deepcopy(raw)
    for key, value in items:
        _set_dotted(raw, key, value, origin)
    return raw


def _origins(items, origin: str) -> dict:
    """Where each overridden key came from, for the messages of :func:`validate`."""
    origins = {key: origin for key, _ in items}
    for key, _ in items:
        # An unknown table of an override (``objct.radius``) is the override's too.
        parts = key.split(".")
        for end in range(1, len(parts)):
            origins.setdefault(".".join(parts[:end]), origin)
    return origins


def scenario_folder(source: str) -> Path | None:
    """The folder a scenario's relative paths (``finger.urdf``) start from: its file's."""
    path = Path(source)
    return path.parent if path.is_file() else None


def _kept_under_fingertip(raw: dict, schema, items, origin: str, values: dict):
    """Where an override of ``object.radius`` moves an object at ``object.position`` (m).

    It moves so that the surface point the fingertip approaches stays put, and warns with a
    :class:`ScenarioNote` when it does; None when nothing moves.

    Nothing moves when the overrides also set ``object.position`` or ``object.placement``,
    the object is placed ``below_fingertip`` (placed at run time) or has no radius.
    """
    keys = {key for key, _ in items}
    obj = values["object"]
    if ("object.radius" not in keys or keys & {"object.position", "object.placement"}
            or obj["placement"] != "position" or "radius" not in obj):
        return None
    before = _radius_before(raw, schema, items, origin)
    approach = np.asarray(values["control"]["approach_direction"], dtype=float)
    if before is None or before == obj["radius"] or not np.linalg.norm(approach) > 0:
        return None
    approach /= np.linalg.norm(approach)
    position = [float(x) for x in np.asarray(obj["position"]) + (obj["radius"] - before)
                * approach]
    warnings.warn(f"object.position moved to [{', '.join(f'{x:.6g}' for x in position)}] m "
                  "to keep the surface under the fingertip (set object.position, or "
                  "object.placement = \"below_fingertip\" to place it object.gap from the "
                  "tip)", ScenarioNote, stacklevel=4)
    return position


def _radius_before(raw: dict, schema, items, origin: str):
    """``object.radius`` (m) with every override but its own, or None if that one is invalid.

    The overrides of ``object.radius`` decide nothing in ``schema`` (the object's kind, the
    finger, the tip and the scheme do), so only that key of the scenario without them needs
    checking; an invalid one (the radius override alone makes the scenario valid) leaves no
    surface to keep.
    """
    field = schema.fields["object"].fields["radius"]
    others = [(key, value) for key, value in items if key != "object.radius"]
    obj = _applied(raw, others, origin).get("object", {})
    if "radius" not in obj:
        return field.default
    try:
        return field.convert(obj["radius"], "object.radius")
    except ScenarioError:
        return None


def builtin_names() -> list[str]:
    """Names of the scenarios shipped in ``scenarios/``."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def builtin_scenario(name: str) -> Path:
    """Path of a scenario shipped in ``scenarios/`` (``name`` without ``.toml``)."""
    path = SCENARIO_DIR / f"{name}.toml"
    if not path.is_file():
        raise ScenarioError(f"no built-in scenario {name!r} (built-in: "
                            f"{', '.join(builtin_names())})")
    return path


def load_scenario(path, overrides=()) -> Scenario:
    """Read and validate a scenario file.

    Parameters
    ----------
    path : str or Path
        A TOML file, or the name of a built-in scenario (e.g. ``"cylinder_38mm"``).
    overrides : dict or iterable of str
        Applied before validation, as with ``--set``. A changed ``object.radius`` moves an
        object at ``object.position`` along ``control.approach_direction`` by the change of
        radius, so that the fingertip meets the surface where the file put it, unless
        ``object.position`` or ``object.placement`` is among the overrides; a
        :class:`ScenarioNote` warning says where it moved.

    Raises
    ------
    ScenarioError
        The file is missing or not TOML, or keys are unknown, mistyped or out of range.
    """
    path = Path(path)
    if not path.suffix and not path.exists():
        path = builtin_scenario(str(path))
    return _build(_read_scenario(path), str(path), overrides)


_READ = {}
"""Parsed scenario files by path, with the modification time and size they had."""
_KEPT_FILES = 64
"""Scenario files kept parsed, the first read forgotten first."""


def _read_scenario(path: Path) -> dict:
    """:func:`read_toml` of a scenario file, parsed again only when the file changed.

    The tree is not changed by its users (:func:`_build` applies the overrides to a copy).
    """
    try:
        stat = path.stat()
    except OSError:
        return read_toml(path, "scenario")  # which names the file and the error
    key, seen = str(path.resolve()), (stat.st_mtime_ns, stat.st_size)
    if key not in _READ or _READ[key][0] != seen:
        if len(_READ) >= _KEPT_FILES:
            del _READ[next(iter(_READ))]
        _READ[key] = (seen, read_toml(path, "scenario"))
    return _READ[key][1]


def read_toml(path: Path, what: str) -> dict:
    """The parsed TOML of the file ``path``, as a dict.

    Raises ScenarioError naming the file when it cannot be read or parsed; ``what`` names
    the kind of file in the message (``"scenario"``, ``"sweep"``).
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read {what} file ({exc.strerror})") from exc
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from exc
