"""The plots a sweep file asks for in its ``[plot]`` and ``[map]`` tables."""

from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ScenarioError
from ..files import atomic_write

__all__ = ["sweep_figure", "save_sweep_plot", "map_figure", "save_sweep_map"]


def sweep_figure(frame: pd.DataFrame, plot: dict):
    """One panel per metric in ``plot["y"]`` against ``plot["x"]``, a line per hue value.

    A line per value of ``plot["hue"]``, each point the mean over the swept keys not shown
    (the panel's title names them); failed points are left out.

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
    averaged = _averaged_over(ok, [plot["x"], plot["hue"]])
    for ax, metric in zip(axes, plot["y"], strict=True):
        for value, group in groups:
            mean = pd.to_numeric(group[metric], errors="coerce").groupby(group[plot["x"]]).mean()
            label = None if value is None else f"{plot['hue']} = {_shown(plot['hue'], value)}"
            ax.plot(pd.to_numeric(mean.index), mean.to_numpy(), "o-", label=label)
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
    """Metric ``heat["z"]`` coloured over the grid of ``heat["x"]`` and ``heat["y"]``.

    One panel per value of ``heat["rows"]`` and ``heat["columns"]``, each cell the mean over
    the keys not shown (the figure's title names them); failed points are left out, empty
    cells stay blank.

    Parameters
    ----------
    frame : pandas.DataFrame
        The sweep's table, as for :func:`sweep_figure`.
    heat : dict
        The sweep file's ``[map]`` table: ``x``, ``y``, ``z``, ``rows`` and ``columns``.

    Returns
    -------
    matplotlib.figure.Figure
        Axes labelled with units, booleans as ``true`` and ``false``.
    """
    from matplotlib.figure import Figure

    _check_metrics(frame, [heat["z"]], "map.z")
    ok = frame[frame["status"] == "ok"]
    row_values = _levels(ok, heat["rows"])
    col_values = _levels(ok, heat["columns"])
    xs, ys = _levels(ok, heat["x"]), _levels(ok, heat["y"])
    z = pd.to_numeric(ok[heat["z"]], errors="coerce")
    finite = z[np.isfinite(z)]
    low, high = (finite.min(), finite.max()) if len(finite) else (0.0, 1.0)
    fig = Figure(figsize=(1.2 + 3.6 * len(col_values), 0.6 + 3.0 * len(row_values)),
                 layout="constrained")
    axes = fig.subplots(len(row_values), len(col_values), squeeze=False)
    image = None
    for i, rv in enumerate(row_values):
        for j, cv in enumerate(col_values):
            ax = axes[i][j]
            part = ok
            if heat["rows"]:
                part = part[part[heat["rows"]] == rv]
            if heat["columns"]:
                part = part[part[heat["columns"]] == cv]
            cells = (part.assign(_z=z.loc[part.index]).groupby([heat["y"], heat["x"]])["_z"]
                     .mean().unstack().reindex(index=ys, columns=xs))
            values = cells.to_numpy(dtype=float)
            image = ax.imshow(values, origin="lower", aspect="auto", vmin=low, vmax=high,
                              cmap="viridis")
            for (r, c), value in np.ndenumerate(values):
                if np.isfinite(value):
                    ax.text(c, r, f"{value:.2g}", ha="center", va="center", fontsize=7,
                            color="w" if value < (low + high) / 2 else "k")
            ax.set_xticks(range(len(xs)), [_shown(heat["x"], v) for v in xs], fontsize=8)
            ax.set_yticks(range(len(ys)), [_shown(heat["y"], v) for v in ys], fontsize=8)
            ax.set_xlabel(_label(heat["x"]), fontsize=8)
            ax.set_ylabel(_label(heat["y"]), fontsize=8)
            title = [f"{k} = {_shown(k, v)}" for k, v in ((heat["rows"], rv),
                                                          (heat["columns"], cv)) if k]
            ax.set_title(", ".join(title), fontsize=8)
    fig.colorbar(image, ax=axes, label=_label(heat["z"]))
    fig.suptitle(_averaged_over(ok, [heat[k] for k in ("x", "y", "rows", "columns")]),
                 fontsize=8)
    return fig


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


def _averaged_over(ok: pd.DataFrame, shown) -> str:
    """What a point of the plot averages over: the swept keys that vary and are not shown."""
    import json

    keys = set()
    for text in ok.get("overrides", pd.Series(dtype=object)):
        try:
            keys.update(json.loads(text))
        except (TypeError, ValueError):
            continue
    hidden = sorted(k for k in keys - {k for k in shown if k}
                    if k in ok and ok[k].astype(str).nunique() > 1)
    if not hidden:
        return "each point one run"
    counts = ", ".join(f"{k} ({ok[k].astype(str).nunique()} values)" for k in hidden)
    return f"each point the mean over {counts}"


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
