"""The plots a sweep file asks for in its ``[plot]`` and ``[map]`` tables.

A grid design's keys take a few values each, shown as they are. A random design's take a
value per point: a key of more than :data:`MAX_LEVELS` values is shown in that many bins,
log-spaced where its values span a decade or more, each labelled by its range.
"""

import json
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ScenarioError
from ..files import atomic_write

__all__ = ["sweep_figure", "save_sweep_plot", "map_figure", "save_sweep_map", "MAX_LEVELS"]

MAX_LEVELS = 8
"""The most values a key is shown with; a key of more is shown in this many bins."""


def sweep_figure(frame: pd.DataFrame, plot: dict):
    """One panel per metric in ``plot["y"]`` against ``plot["x"]``, a line per hue value.

    A line per value of ``plot["hue"]``, each point the mean over the swept keys not shown
    (the panel's title names them) and, for an ``x`` of more than :data:`MAX_LEVELS`
    values, over its bin, drawn at the bin's centre; failed points are left out.

    Parameters
    ----------
    frame : pandas.DataFrame
        The sweep's table, a row per point (``status``, the keys, ``overrides``, metrics).
    plot : dict
        The sweep file's ``[plot]`` table: ``x``, ``y``, ``hue`` and ``logx``.

    Returns
    -------
    matplotlib.figure.Figure
        Axes labelled with units; each panel's title says what a point averages over.
    """
    from matplotlib.figure import Figure

    _check_metrics(frame, plot["y"], "plot.y")
    ok = frame[frame["status"] == "ok"]
    fig = Figure(figsize=(5.0 * len(plot["y"]), 3.8), layout="constrained")
    axes = fig.subplots(1, len(plot["y"]), squeeze=False)[0]
    groups = ok.groupby(plot["hue"]) if plot["hue"] else [(None, ok)]
    x = _axis(ok, plot["x"])
    averaged = _wrapped(_averaged_over(ok, [plot["x"], plot["hue"]], [x]), 5.0)
    for ax, metric in zip(axes, plot["y"], strict=True):
        for value, group in groups:
            mean = (pd.to_numeric(group[metric], errors="coerce")
                    .groupby(x.level.loc[group.index]).mean())
            label = None if value is None else f"{plot['hue']} = {_shown(plot['hue'], value)}"
            ax.plot(x.positions[mean.index.to_numpy()], mean.to_numpy(), "o-", label=label)
        ax.set_xlabel(_label(plot["x"]))
        ax.set_ylabel(_label(metric))
        ax.set_title(averaged, fontsize=8)
        if _is_bool(ok, plot["x"]):
            ax.set_xticks([0, 1], ["false", "true"])
        if plot["logx"]:
            ax.set_xscale("log")
        if plot["hue"]:
            ax.legend(fontsize=8)
    return fig


def map_figure(frame: pd.DataFrame, heat: dict):
    """Each metric of ``heat["z"]`` coloured over the grid of ``heat["x"]`` and ``heat["y"]``.

    A row of panels per metric and value of ``heat["rows"]``, a column per value of
    ``heat["columns"]``; each cell is the ``heat["statistic"]`` (``"mean"``, the default, or
    ``"max"``) over the points in it, the keys not shown and, for a key of more than
    :data:`MAX_LEVELS` values, its bin (the figure's title names them). Failed points are
    left out, empty cells stay blank; each metric has its own colour bar.

    Parameters
    ----------
    frame : pandas.DataFrame
        The sweep's table, as for :func:`sweep_figure`.
    heat : dict
        The sweep file's ``[map]`` table: ``x``, ``y``, ``z`` (a metric or a list of
        them), ``rows``, ``columns`` and, optionally, ``statistic``.

    Returns
    -------
    matplotlib.figure.Figure
        Axes labelled with units, booleans as ``true`` and ``false``.
    """
    from matplotlib.figure import Figure

    metrics = [heat["z"]] if isinstance(heat["z"], str) else list(heat["z"])
    heat = {**heat, "statistic": heat.get("statistic", "mean")}
    _check_metrics(frame, metrics, "map.z")
    ok = frame[frame["status"] == "ok"]
    x, y = _axis(ok, heat["x"]), _axis(ok, heat["y"])
    row_values, col_values = _levels(ok, heat["rows"]), _levels(ok, heat["columns"])
    width = 1.2 + 3.6 * len(col_values)
    fig = Figure(figsize=(width, 0.9 + 3.0 * len(row_values) * len(metrics)),
                 layout="constrained")
    axes = fig.subplots(len(row_values) * len(metrics), len(col_values), squeeze=False)
    for m, metric in enumerate(metrics):
        z = pd.to_numeric(ok[metric], errors="coerce")
        finite = z[np.isfinite(z)]
        low, high = (finite.min(), finite.max()) if len(finite) else (0.0, 1.0)
        mine = axes[m * len(row_values):(m + 1) * len(row_values)]
        for i, rv in enumerate(row_values):
            for j, cv in enumerate(col_values):
                part = ok
                for key, value in ((heat["rows"], rv), (heat["columns"], cv)):
                    part = part[part[key] == value] if key else part
                image = _heat_panel(mine[i][j], z.loc[part.index], x, y, heat, (low, high))
                title = [f"{k} = {_shown(k, v)}" for k, v in ((heat["rows"], rv),
                                                              (heat["columns"], cv)) if k]
                mine[i][j].set_title(", ".join(title), fontsize=8)
        fig.colorbar(image, ax=mine, label=_label(metric))
    shown = [heat[k] for k in ("x", "y", "rows", "columns")]
    fig.suptitle(_wrapped(_averaged_over(ok, shown, [x, y], heat["statistic"]), width),
                 fontsize=8)
    return fig


def _heat_panel(ax, z, x, y, heat, limits):
    """One panel of :func:`map_figure`: the cells of ``z`` (indexed like the frame) over the
    axes ``x`` and ``y``, annotated; returns the image for the colour bar."""
    cells = (z.groupby([y.level.loc[z.index], x.level.loc[z.index]])
             .agg(heat["statistic"]).unstack()
             .reindex(index=range(len(y.labels)), columns=range(len(x.labels))))
    values = cells.to_numpy(dtype=float)
    low, high = limits
    image = ax.imshow(values, origin="lower", aspect="auto", vmin=low, vmax=high,
                      cmap="viridis")
    # Beyond 6 x 6 cells the numbers no longer fit: the colour bar reads them.
    for (r, c), value in np.ndenumerate(values if values.size <= 36 else []):
        if np.isfinite(value):
            ax.text(c, r, f"{value:.2g}", ha="center", va="center", fontsize=7,
                    color="w" if value < (low + high) / 2 else "k")
    turn = 30 if x.binned else 0
    ax.set_xticks(range(len(x.labels)), x.labels, fontsize=7, rotation=turn)
    ax.set_yticks(range(len(y.labels)), y.labels, fontsize=7)
    ax.set_xlabel(_label(heat["x"]), fontsize=8)
    ax.set_ylabel(_label(heat["y"]), fontsize=8)
    return image


@dataclass(frozen=True)
class _Axis:
    """A key as a figure shows it: ``level``, each point's level (0, 1, ...) by the frame's
    index; ``positions`` (numpy array), where each level is drawn on a numeric axis (the
    value, or the bin's centre); ``labels``, its tick labels; ``binned``, whether binned."""

    key: str
    level: pd.Series
    positions: np.ndarray
    labels: list
    binned: bool


def _axis(frame, key) -> _Axis:
    """``key``'s values in ``frame`` as levels: its values, or :data:`MAX_LEVELS` bins of
    them where there are more (log-spaced over a decade or more, labelled by range)."""
    values = pd.to_numeric(frame[key])
    levels = np.sort(values.unique())
    if len(levels) <= MAX_LEVELS or _is_bool(frame, key):
        level = pd.Series(np.searchsorted(levels, values), index=frame.index)
        return _Axis(key, level, levels.astype(float), [_shown(key, v) for v in levels], False)
    low, high = float(levels[0]), float(levels[-1])
    log = low > 0 and high >= 10 * low
    edges = (np.geomspace if log else np.linspace)(low, high, MAX_LEVELS + 1)
    level = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, MAX_LEVELS - 1)
    centres = np.sqrt(edges[:-1] * edges[1:]) if log else (edges[:-1] + edges[1:]) / 2
    labels = [f"{a:.2g}-{b:.2g}" for a, b in zip(edges[:-1], edges[1:], strict=True)]
    return _Axis(key, pd.Series(level, index=frame.index), centres, labels, True)


def _wrapped(text: str, width_inches: float) -> str:
    """``text`` in lines that fit a figure ``width_inches`` wide at 8 points."""
    return textwrap.fill(text, width=max(40, int(width_inches * 15)))


# Metric names end in their unit (``radius_error_m``); the longest suffix is tried first.
_METRIC_UNITS = (("_m_per_s", "m/s"), ("_N", "N"), ("_Nm", "N m"), ("_rad", "rad"),
                 ("_Hz", "Hz"), ("_s", "s"), ("_m", "m"))


def _field(key: str):
    """The scenario schema's field of a dotted key, None when it is not a scenario key."""
    node = _schema()
    for part in key.split("."):
        fields = getattr(node, "fields", None)
        if not isinstance(fields, dict) or part not in fields:
            return None
        node = fields[part]
    return node if hasattr(node, "kind") else None


def _schema():
    """The default scenario's schema, built once (it builds a finger model)."""
    from ..scenarios.spec import scenario_schema

    if _SCHEMA_CACHE:
        return _SCHEMA_CACHE[0]
    try:
        _SCHEMA_CACHE.append(scenario_schema())
    except Exception:  # noqa: BLE001 (labels without units rather than no plot)
        _SCHEMA_CACHE.append(None)
    return _SCHEMA_CACHE[0]


_SCHEMA_CACHE: list = []


def _label(key: str) -> str:
    """``key (unit)``: a scenario key's SI unit from the schema, a metric's from its name's
    suffix (``1`` for a dimensionless one); a boolean key has no unit."""
    field = _field(key)
    if field is not None:
        if field.kind in ("bool", "str"):
            return key
        return f"{key} ({field.unit})"
    base = key.split(".")[0]  # a method's entry of a per-method metric, "radius_error_m.lsq"
    for suffix, unit in _METRIC_UNITS:
        if base.endswith(suffix):
            return f"{key} ({unit})"
    return f"{key} (1)"


def _is_bool(frame, key) -> bool:
    """Whether ``key`` is a boolean scenario key or a column of booleans."""
    field = _field(key) if key else None
    if field is not None:
        return field.kind == "bool"
    return bool(key) and key in frame and frame[key].dtype.kind == "b"


def _shown(key, value) -> str:
    """``value`` of ``key`` as the sweep file writes it: booleans ``true``/``false`` (also
    when read back as 0 and 1), numbers ``%g``."""
    if isinstance(value, (bool, np.bool_)) or (_field(key) is not None
                                               and _field(key).kind == "bool"):
        return "true" if value else "false"
    if isinstance(value, (int, float, np.integer, np.floating)):
        return f"{value:g}"
    return str(value)


def _averaged_over(ok: pd.DataFrame, shown, axes=(), statistic: str = "mean") -> str:
    """What a point of the plot stands for: the swept keys that vary and are not shown, and
    the binned ``axes``, summarised by ``statistic`` (``"mean"`` or ``"max"``)."""
    keys = set()
    for text in ok.get("overrides", pd.Series(dtype=object)):
        try:
            keys.update(json.loads(text))
        except (TypeError, ValueError):
            continue
    shown = [k for k in shown if k]
    # A key linked to a shown one (both joints' stiffness) varies with it, not apart.
    hidden = sorted(k for k in keys - set(shown)
                    if k in ok and ok[k].astype(str).nunique() > 1
                    and not any(ok[k].equals(ok[s]) for s in shown if s in ok))
    over = [f"{k} ({ok[k].astype(str).nunique()} values)" for k in hidden]
    over += [f"{a.key} in {len(a.labels)} bins" for a in axes if a.binned]
    if not over:
        return "each point one run"
    return f"each point the {statistic} over {', '.join(over)}"


def _levels(frame, key):
    """The sorted values of ``key`` in ``frame`` (one placeholder level for no key)."""
    if not key:
        return [None]
    return sorted(pd.to_numeric(frame[key]).unique())


def _check_metrics(frame, metrics, where):
    missing = [m for m in metrics if m not in frame.columns]
    if missing:
        known = ", ".join(c for c in frame.columns if frame[c].dtype.kind == "f")
        raise ScenarioError(f"{where}: no metric {', '.join(missing)} in the results "
                            f"(numeric columns: {known})")


def save_sweep_plot(frame: pd.DataFrame, plot: dict, path: Path) -> Path:
    """Write :func:`sweep_figure` as a PNG (atomically).

    Parameters
    ----------
    frame : pandas.DataFrame
        The sweep's table.
    plot : dict
        The sweep file's ``[plot]`` table.
    path : Path
        The PNG to write.

    Returns
    -------
    Path
        ``path``.
    """
    return _save(sweep_figure(frame, plot), path)


def save_sweep_map(frame: pd.DataFrame, heat: dict, path: Path) -> Path:
    """Write :func:`map_figure` as a PNG (atomically).

    Parameters
    ----------
    frame, path
        As for :func:`save_sweep_plot`, which this mirrors for the ``[map]`` table.
    heat : dict
        The sweep file's ``[map]`` table.

    Returns
    -------
    Path
        ``path``.
    """
    return _save(map_figure(frame, heat), path)


def _save(fig, path):
    atomic_write(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    return path
