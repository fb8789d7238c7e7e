"""Loading scenario files and applying ``--set KEY=VALUE`` overrides."""

import copy
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from ..errors import ScenarioError
from .schema import validate
from .spec import scenario_schema

__all__ = ["Scenario", "load_scenario", "parse_override", "SCENARIO_DIR", "builtin_scenario",
           "builtin_names", "read_toml"]

SCENARIO_DIR = Path(str(resources.files("itsense_cosim.scenarios") / "builtin"))
"""The built-in scenarios and sweeps: package data (in the repository a link to the
top-level ``scenarios/``, which users read and edit)."""


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: ``values`` holds every key in SI units, defaults filled in.

    Use :func:`load_scenario` to read one; :meth:`with_overrides` derives a variant.
    """

    name: str
    source: str
    raw: dict
    values: dict

    def get(self, dotted: str):
        """The value of a dotted key such as ``"object.radius"``."""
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
            ``{"object.radius": 0.025}`` or ``["object.radius=0.025", ...]``.
        """
        return _build(self.raw, self.source, overrides)


def parse_override(text: str):
    """Split ``KEY=VALUE``; VALUE is read as TOML (numbers, booleans, lists, quoted strings)
    and taken as a plain string when it is not valid TOML (``--set estimator.method=rls``)."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(f"--set {text!r}: expected KEY=VALUE, e.g. object.radius=0.025")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    return key, parsed


def _set_dotted(tree: dict, dotted: str, value, where: str):
    parts = dotted.split(".")
    node = tree
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ScenarioError(f"{where}: {dotted}: {part!r} is not a table")
        node = child
    node[parts[-1]] = value


def _build(raw: dict, source: str, overrides) -> Scenario:
    raw = copy.deepcopy(raw)
    origins = {}
    items = overrides.items() if isinstance(overrides, dict) else map(parse_override, overrides)
    for key, value in items:
        _set_dotted(raw, key, value, "--set")
        origins[key] = "--set"
    values = validate(raw, scenario_schema(raw), source, origins)
    return Scenario(name=values["name"] or Path(source).stem, source=source, raw=raw,
                    values=values)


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
        Applied before validation, as with ``--set``.

    Raises
    ------
    ScenarioError
        The file is missing or not TOML, or keys are unknown, mistyped or out of range.
    """
    path = Path(path)
    if not path.suffix and not path.exists():
        path = builtin_scenario(str(path))
    return _build(read_toml(path, "scenario"), str(path), overrides)


def read_toml(path: Path, what: str) -> dict:
    """The parsed TOML of ``path``; ScenarioError naming the file when it cannot be read or
    parsed (``what`` names the kind of file in the message)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read {what} file ({exc.strerror})") from exc
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from exc
