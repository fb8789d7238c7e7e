"""The plots a sweep file asks for in its ``[plot]`` and ``[map]`` tables."""

from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ScenarioError
from ..scenarios.results import atomic_write

__all__ = ["sweep_figure", "save_sweep_plot", "map_figure", "save_sweep_map"]


def sweep_figure(frame: pd.DataFrame, plot: dict):
    """One panel per metric in ``plot["y"]`` against ``plot["x"]``, a line per value of
    ``plot["hue"]``, each point the mean over the keys not shown; failed points are left
    out."""
    from matplotlib.figure import Figure

    _check_metrics(frame, plot["y"], "plot.y")
    ok = frame[frame["status"] == "ok"]
    fig = Figure(figsize=(5.0 * len(plot["y"]), 3.8), layout="constrained")
    axes = fig.subplots(1, len(plot["y"]), squeeze=False)[0]
    groups = ok.groupby(plot["hue"]) if plot["hue"] else [(None, ok)]
    for ax, metric in zip(axes, plot["y"], strict=True):
        for value, group in groups:
            mean = pd.to_numeric(group[metric], errors="coerce").groupby(group[plot["x"]]).mean()
            label = None if value is None else f"{plot['hue']} = {value}"
            ax.plot(mean.index, mean.to_numpy(), "o-", label=label)
        ax.set_xlabel(plot["x"])
        ax.set_ylabel(metric)
        if plot["logx"]:
            ax.set_xscale("log")
        if plot["hue"]:
            ax.legend(fontsize=8)
    return fig


def map_figure(frame: pd.DataFrame, heat: dict):
    """Metric ``heat["z"]`` coloured over the grid of ``heat["x"]`` and ``heat["y"]``, one
    panel per value of ``heat["rows"]`` and ``heat["columns"]`` (each cell the mean over
    the keys not shown; failed points are left out, empty cells stay blank)."""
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
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], fontsize=8)
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys], fontsize=8)
            ax.set_xlabel(heat["x"], fontsize=8)
            ax.set_ylabel(heat["y"], fontsize=8)
            title = [f"{k} = {v:g}" for k, v in ((heat["rows"], rv), (heat["columns"], cv))
                     if k]
            ax.set_title(", ".join(title), fontsize=8)
    fig.colorbar(image, ax=axes, label=heat["z"])
    return fig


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
    """Write :func:`sweep_figure` as a PNG (atomically)."""
    return _save(sweep_figure(frame, plot), path)


def save_sweep_map(frame: pd.DataFrame, heat: dict, path: Path) -> Path:
    """Write :func:`map_figure` as a PNG (atomically)."""
    return _save(map_figure(frame, heat), path)


def _save(fig, path):
    atomic_write(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    return path
