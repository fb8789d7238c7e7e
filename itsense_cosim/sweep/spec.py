"""Sweep files: which scenario, which keys vary and how (grid or random), and the points.

A sweep file is TOML::

    scenario = "cylinder_38mm"          # a built-in name, or a path relative to this file
    description = "stick-slip map"

    [fixed]                             # overrides applied to every point
    duration = 4.0

    [grid]                              # Cartesian product, the last key varying fastest
    "plant.joint2_stiffness" = [0.5, 2.0, 8.0]
    "control.friction_compensation" = [false, true]

or, instead of ``[grid]``::

    [random]
    samples = 50
    seed = 1
    "control.tangential_speed" = { low = 0.002, high = 0.02, log = true }
    "estimator.method" = { choices = ["gradient", "rls"] }

Keys are the scenario keys of ``--set``; quoted dotted keys and nested tables
(``[grid.plant]``) are the same thing. ``itsense-cosim sweep --set KEY=VALUE`` adds to
``[fixed]`` (:meth:`SweepSpec.with_fixed`), e.g. the envelope under a model error. Every
point is validated against the scenario before anything runs, and gets an id hashed from
the base scenario, its overrides and itsense-cosim's own code, so a resumed sweep recognises
the points it has already run, and never takes rows another version of the code computed.
"""

import hashlib
import itertools
import json
import math
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..compiled.structures import source_digest
from ..errors import ScenarioError
from ..scenarios.scenario import Scenario, ScenarioNote, load_scenario, read_toml

__all__ = ["SweepSpec", "SweepPlan", "Point", "load_sweep", "sweep_from_dict", "point_id"]

_TOP_KEYS = ("scenario", "description", "fixed", "grid", "random", "plot", "map")
LINK = "+"
"""Joins scenario keys that a design varies together: ``"plant.joint1_stiffness+
plant.joint2_stiffness" = [3, 10, 30]`` sets both to each value; a value that is a list with
one entry per joined key sets each its own (``"plant.friction_mu_s+plant.friction_mu_c" =
{ choices = [[0.9, 0.7], [1.0, 0.5]] }``)."""
_PLOT_KEYS = ("x", "y", "hue", "logx")
_MAP_KEYS = ("x", "y", "z", "rows", "columns", "statistic")
_DIST_KEYS = {"low", "high", "log", "choices"}


@dataclass(frozen=True)
class Point:
    """One run of a sweep.

    Attributes
    ----------
    index : int
        Position in the design.
    id : str
        Stable identifier: a hash of the base scenario and ``overrides``.
    overrides : dict
        Dotted scenario key -> value as written, ``[fixed]`` included.
    values : dict
        Varied key -> its value in SI once validated (tuples for vectors).
    """

    index: int
    id: str
    overrides: dict
    values: dict


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, structurally checked sweep file (the scenario is not loaded yet).

    Attributes
    ----------
    source : str
        The sweep file, for error messages.
    scenario : str
        Path of the base scenario (resolved against the sweep file) or a built-in name.
    fixed : dict
        Dotted key -> value applied to every point.
    grid : dict
        Dotted key -> tuple of values (empty for a random design).
    random : dict
        Dotted key -> ``{"low", "high", "log"}`` or ``{"choices"}`` (empty for a grid).
    samples : int
        Number of random points.
    seed : int
        Seed of the random design.
    description : str
        What the sweep is for.
    plot : dict
        ``[plot]``: ``x`` (a varied key), ``y`` (summary metrics), optional ``hue`` (another
        varied key, one line per value) and ``logx``; empty for no plot.
    map : dict
        ``[map]``: each metric of ``z`` (a list) coloured over two varied keys ``x`` and
        ``y``, one panel per value of the optional varied keys ``rows`` and ``columns``,
        each cell the ``statistic`` (``"mean"`` or ``"max"``) of its points; empty for no
        map.
    """

    source: str
    scenario: str
    fixed: dict = field(default_factory=dict)
    grid: dict = field(default_factory=dict)
    random: dict = field(default_factory=dict)
    samples: int = 0
    seed: int = 0
    description: str = ""
    plot: dict = field(default_factory=dict)
    map: dict = field(default_factory=dict)

    @property
    def kind(self) -> str:
        """``"grid"`` or ``"random"``."""
        return "grid" if self.grid else "random"

    @property
    def varied_keys(self) -> tuple:
        """The scenario keys the design varies, in design order.

        A linked design key ``"a+b"`` counts as both ``a`` and ``b``.
        """
        return tuple(k for design_key in (self.grid or self.random)
                     for k in design_key.split(LINK))

    def with_fixed(self, overrides: dict) -> "SweepSpec":
        """This sweep with ``overrides`` added to its ``[fixed]`` table (``--set``).

        Parameters
        ----------
        overrides : dict
            Dotted scenario key -> value (SI units), applied to every point; a key set in
            ``[fixed]`` takes the new value.

        Raises
        ------
        ScenarioError
            A key is varied by the design: the message names it and the sweep file.
        """
        varied = sorted(overrides.keys() & set(self.varied_keys))
        if varied:
            raise ScenarioError("\n".join(f"--set {key}: varied by the [{self.kind}] of "
                                          f"{self.source}; only keys it does not vary can "
                                          "be set" for key in varied))
        return replace(self, fixed={**self.fixed, **overrides})

    def variations(self) -> list[dict]:
        """The varied overrides of each point, in design order."""
        if self.grid:
            keys = list(self.grid)
            combos = [dict(zip(keys, combo, strict=True))
                      for combo in itertools.product(*self.grid.values())]
        else:
            rng = np.random.default_rng(self.seed)
            columns = {key: _sample(rng, dist, self.samples)
                       for key, dist in self.random.items()}
            combos = [{key: column[i] for key, column in columns.items()}
                      for i in range(self.samples)]
        return [{k: v for design_key, value in combo.items()
                 for k, v in _linked(design_key, value)} for combo in combos]

    def plan(self) -> "SweepPlan":
        """Load the base scenario and validate every point's overrides against it.

        A varied ``object.radius`` moves an object at ``object.position`` with each point
        (:func:`~itsense_cosim.scenarios.scenario.load_scenario`): one
        :class:`~itsense_cosim.scenarios.scenario.ScenarioNote` says how many points moved.

        Raises
        ------
        ScenarioError
            Naming the sweep file, the table and key, and the first point where each
            distinct problem occurs; nothing has run yet.
        """
        base = load_scenario(self.scenario)
        table_of = {key: "fixed" for key in self.fixed}
        table_of.update({key: self.kind for key in self.varied_keys})
        try:
            fixed = base.with_overrides(self.fixed)
        except ScenarioError as exc:
            raise ScenarioError(_relabel(exc, self.source, base.source, table_of)) from None
        problems, points, moved = {}, [], 0
        with warnings.catch_warnings():
            # One note for the sweep below, not one per point.
            warnings.simplefilter("ignore", ScenarioNote)
            for index, varied in enumerate(self.variations()):
                overrides = {**self.fixed, **varied}
                try:
                    scenario = base.with_overrides(overrides)
                except ScenarioError as exc:
                    where = f" (point {index}: {_describe(varied)})"
                    for line in _relabel(exc, self.source, base.source,
                                         table_of).splitlines():
                        problems.setdefault(line, line + where)
                    continue
                moved += ("object.position" not in overrides and scenario.values["object"].get(
                    "position") != fixed.values["object"].get("position"))
                values = {key: scenario.get(key) for key in varied}
                points.append(Point(index, point_id(base, overrides), overrides, values))
        if problems:
            raise ScenarioError("\n".join(problems.values()))
        if moved:
            warnings.warn(f"{self.source}: {moved} of {len(points)} points move the object "
                          "along control.approach_direction by their change of object.radius "
                          "to keep the surface under the fingertip (set object.placement = "
                          "\"below_fingertip\" in [fixed] to place each object.gap from the "
                          "tip)", ScenarioNote, stacklevel=2)
        return SweepPlan(self, base, tuple(points))


@dataclass(frozen=True)
class SweepPlan:
    """A validated sweep: the base scenario and every point."""

    spec: SweepSpec
    scenario: Scenario
    points: tuple


def point_id(base: Scenario, overrides: dict) -> str:
    """16 hex digits of SHA-256 over the ``base`` scenario, ``overrides`` and the code.

    The code is :func:`~itsense_cosim.compiled.structures.source_digest`'s. The base
    scenario's content and the code are part of the hash, so editing the scenario file, or
    running another version of itsense-cosim, makes every point new instead of silently
    reusing results computed with the old file or code.
    """
    text = json.dumps({"scenario": base.raw, "overrides": overrides, "code": source_digest()},
                      sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def load_sweep(path) -> SweepSpec:
    """Read and check the sweep file ``path`` (the module docstring gives its format).

    Raises
    ------
    ScenarioError
        The file is missing, not TOML, or a key is unknown or malformed; the message names
        the file and the key.
    """
    path = Path(path)
    return sweep_from_dict(read_toml(path, "sweep"), source=str(path), base_dir=path.parent)


def sweep_from_dict(raw: dict, source: str = "<sweep>", base_dir=".") -> SweepSpec:
    """A sweep from its tables as a dict (the parsed TOML).

    Parameters
    ----------
    raw : dict
        ``{"scenario": ..., "fixed": {...}, "grid": {...}}`` or with ``"random"``.
    source : str
        Named in error messages.
    base_dir : str or Path
        Directory relative scenario paths are resolved against.
    """
    problems = []
    for key in raw:
        if key not in _TOP_KEYS:
            problems.append(f"{source}: {key}: unknown key (known keys: {', '.join(_TOP_KEYS)})")
    scenario = raw.get("scenario")
    if not isinstance(scenario, str) or not scenario:
        problems.append(f"{source}: scenario: expected a scenario path or built-in name, "
                        f"got {scenario!r}")
    description = raw.get("description", "")
    if not isinstance(description, str):
        problems.append(f"{source}: description: expected a string, got {description!r}")
    fixed = _flatten(raw.get("fixed", {}), "fixed", source, problems)
    grid, random, samples, seed = {}, {}, 0, 0
    if ("grid" in raw) == ("random" in raw):
        problems.append(f"{source}: expected exactly one of [grid] or [random]")
    elif "grid" in raw:
        grid = _grid(raw["grid"], source, problems)
    else:
        random, samples, seed = _random(raw["random"], source, problems)
    varied = tuple(k for design_key in (grid or random) for k in design_key.split(LINK))
    for key in sorted(fixed.keys() & set(varied)):
        problems.append(f"{source}: {key}: set in [fixed] and varied in the design")
    plot = _plot(raw.get("plot", {}), varied, source, problems)
    heat = _map(raw.get("map", {}), varied, source, problems)
    if problems:
        raise ScenarioError("\n".join(problems))
    return SweepSpec(source=source, scenario=_resolve(scenario, Path(base_dir)), fixed=fixed,
                     grid=grid, random=random, samples=samples, seed=seed,
                     description=description, plot=plot, map=heat)


def _plot(table, varied, source, problems) -> dict:
    table = _figure_table(table, "plot", _PLOT_KEYS, ("x",), ("hue",), varied, source,
                          problems)
    if not table:
        return {}
    y = table.get("y")
    y = [y] if isinstance(y, str) else y
    if not isinstance(y, list) or not y or not all(isinstance(m, str) for m in y):
        problems.append(f"{source}: plot.y: expected a summary metric name or a list of them, "
                        f"got {table.get('y')!r}")
    if not isinstance(table.get("logx", False), bool):
        problems.append(f"{source}: plot.logx: expected true or false")
    return {"x": table.get("x"), "y": y, "hue": table.get("hue"),
            "logx": table.get("logx", False)}


def _map(table, varied, source, problems) -> dict:
    table = _figure_table(table, "map", _MAP_KEYS, ("x", "y"), ("rows", "columns"), varied,
                          source, problems)
    if not table:
        return {}
    z = table.get("z")
    z = [z] if isinstance(z, str) else z
    if not isinstance(z, list) or not z or not all(isinstance(m, str) for m in z):
        problems.append(f"{source}: map.z: expected a summary metric name or a list of them, "
                        f"got {table.get('z')!r}")
    statistic = table.get("statistic", "mean")
    if statistic not in ("mean", "max"):
        problems.append(f"{source}: map.statistic: expected \"mean\" or \"max\", got "
                        f"{statistic!r}")
    return {**{key: table.get(key) for key in _MAP_KEYS}, "z": z, "statistic": statistic}


def _figure_table(table, name, known, required, optional, varied, source, problems) -> dict:
    """The ``[name]`` table of a figure with its keys checked; empty when absent.

    Only ``known`` keys are allowed; the ``required`` ones, and any ``optional`` ones
    given, must name varied keys.
    """
    if not isinstance(table, dict):
        problems.append(f"{source}: {name}: expected a table")
        return {}
    for key in table:
        if key not in known:
            problems.append(f"{source}: {name}.{key}: unknown key (known keys: "
                            f"{', '.join(known)})")
    for key in required + optional:
        value = table.get(key)
        if table and (key in required or value is not None) and value not in varied:
            problems.append(f"{source}: {name}.{key}: expected one of the varied keys "
                            f"({', '.join(varied)}), got {value!r}")
    return table


def _resolve(scenario: str, base_dir: Path) -> str:
    path = Path(scenario)
    if path.is_absolute():
        return str(path)
    candidate = base_dir / path
    # A bare name that is not a file next to the sweep is a built-in scenario name.
    if candidate.exists() or path.suffix:
        return str(candidate)
    return scenario


def _flatten(table, name, source, problems, is_leaf=lambda value: False, prefix=""):
    """Nested tables -> dotted keys, stopping at values ``is_leaf`` accepts."""
    if not isinstance(table, dict):
        problems.append(f"{source}: {name}: expected a table, got {table!r}")
        return {}
    out = {}
    for key, value in table.items():
        dotted = prefix + key
        if isinstance(value, dict) and not is_leaf(value):
            out.update(_flatten(value, name, source, problems, is_leaf, dotted + "."))
        else:
            out[dotted] = value
    return out


def _grid(table, source, problems) -> dict:
    grid = {}
    for key, values in _flatten(table, "grid", source, problems).items():
        if not isinstance(values, list) or not values:
            problems.append(f"{source}: grid.{key}: expected a non-empty list of values, "
                            f"got {values!r}")
        else:
            grid[key] = tuple(values)
    if not grid and not problems:
        problems.append(f"{source}: grid: expected at least one key with a list of values")
    return grid


def _linked(design_key: str, value):
    """The scenario keys a design key sets, and their values.

    Each key gets the same value or, for a list with one entry per linked key
    (``"a+b" = [x, y]``), its own.
    """
    keys = design_key.split(LINK)
    if len(keys) > 1 and isinstance(value, list) and len(value) == len(keys):
        return zip(keys, value, strict=True)
    return ((k, value) for k in keys)


def _random(table, source, problems):
    if not isinstance(table, dict):
        problems.append(f"{source}: random: expected a table, got {table!r}")
        return {}, 0, 0
    table = dict(table)
    samples, seed = table.pop("samples", None), table.pop("seed", 0)
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        problems.append(f"{source}: random.samples: expected an integer >= 1, got {samples!r}")
        samples = 0
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        problems.append(f"{source}: random.seed: expected an integer >= 0, got {seed!r}")
        seed = 0
    dists = {}
    leaves = _flatten(table, "random", source, problems,
                      is_leaf=lambda value: bool(value.keys() & _DIST_KEYS))
    for key, dist in leaves.items():
        problem = _dist_problem(dist)
        if problem:
            problems.append(f"{source}: random.{key}: {problem}, got {dist!r}")
        else:
            dists[key] = dist
    if not leaves and not problems:
        problems.append(f"{source}: random: expected at least one key with "
                        "{low=, high=} or {choices=[...]}")
    return dists, samples, seed


def _dist_problem(dist) -> str:
    """Why ``dist`` is not a valid distribution ('' when it is)."""
    expected = "expected {low = , high = , log = false} or {choices = [...]}"
    if not isinstance(dist, dict) or not dist.keys() <= _DIST_KEYS:
        return expected
    if "choices" in dist:
        if dist.keys() != {"choices"} or not isinstance(dist["choices"], list) \
                or not dist["choices"]:
            return expected + " with a non-empty list of choices"
        return ""
    low, high, log = dist.get("low"), dist.get("high"), dist.get("log", False)
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                  for v in (low, high))
    if not numbers or not isinstance(log, bool):
        return expected + " with finite numbers low and high"
    if not low < high:
        return "expected low < high"
    if log and low <= 0:
        return "expected low > 0 with log = true"
    return ""


def _sample(rng, dist, n) -> list:
    if "choices" in dist:
        return [dist["choices"][i] for i in rng.integers(len(dist["choices"]), size=n)]
    low, high = float(dist["low"]), float(dist["high"])
    if dist.get("log", False):
        return [float(v) for v in np.exp(rng.uniform(math.log(low), math.log(high), n))]
    return [float(v) for v in rng.uniform(low, high, n)]


def _relabel(exc: ScenarioError, source: str, scenario_source: str, table_of: dict) -> str:
    """Scenario problems with an override, renamed to point at the sweep file and table.

    An override's problem is named by its key alone; those of the scenario file (named
    after ``scenario_source``) stay as they are.
    """
    lines = []
    for line in str(exc).splitlines():
        if not line.startswith(f"{scenario_source}: "):
            key = line.split(":", 1)[0].split("[", 1)[0]
            line = f"{source}: {table_of.get(key, 'fixed')}.{line}"
        lines.append(line)
    return "\n".join(lines)


def _describe(varied: dict) -> str:
    return ", ".join(f"{key}={value!r}" for key, value in varied.items())
