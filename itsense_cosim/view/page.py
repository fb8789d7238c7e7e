"""A scene drawn with plotly and written as one standalone HTML page.

The page embeds plotly.js and the figure's JSON (in ``<script type="application/json"
id="itsense-view">``, which tests read back): it plays offline, with no server and no
network. The figure is built as plotly.js's plain JSON, not as plotly.py's validated
objects, which took 6 s for 50 frames; its coordinates are in mm as base64 32-bit float
arrays (plotly.js's typed-array form), a micrometre's precision at these sizes.
"""

import base64
import html
import json
from pathlib import Path

import numpy as np

from ..files import atomic_write
from .scene import FORCE_SCALE, Scene

__all__ = ["scene_figure", "write_page", "FIGURE_ID"]

FIGURE_ID = "itsense-view"
"""The id of the page's ``<script>`` element holding the figure's JSON."""

_COLOURS = {"object": "#9e9e9e", "estimate": "#ff7f0e", "contacts": "#1f77b4",
            "links": "#37474f", "tip": "#80cbc4", "force": "#d62728"}


def _mm(values) -> dict:
    """``values`` (m) in mm as a plotly.js typed array."""
    return _typed(np.asarray(values, dtype=float) * 1e3)


def _typed(values) -> dict:
    """``values`` as plotly.js's typed array: 32-bit floats in base64, with their shape."""
    array = np.ascontiguousarray(values, dtype="<f4")
    spec = {"dtype": "f4", "bdata": base64.b64encode(array.tobytes()).decode("ascii")}
    if array.ndim > 1:
        spec["shape"] = ", ".join(str(n) for n in array.shape)
    return spec


def _surface(grid, name: str, colour: str, opacity: float) -> dict:
    """A uniformly coloured surface trace of ``grid`` (m); an all-NaN one while None."""
    grid = np.full((2, 2, 3), np.nan) if grid is None else grid
    return dict(type="surface", name=name, x=_mm(grid[..., 0]), y=_mm(grid[..., 1]),
                z=_mm(grid[..., 2]), opacity=opacity, showscale=False, showlegend=True,
                colorscale=[[0, colour], [1, colour]], hoverinfo="skip",
                surfacecolor=_typed(np.zeros(grid.shape[:2])))


def _line(points, name: str, colour: str, width: float, mode: str = "lines") -> dict:
    """A 3-D polyline or point set through ``points`` (m), shape ``(N, 3)``."""
    p = np.asarray(points)
    return dict(type="scatter3d", name=name, mode=mode, x=_mm(p[:, 0]), y=_mm(p[:, 1]),
                z=_mm(p[:, 2]),
                line=dict(color=colour, width=width), marker=dict(color=colour, size=3))


def _moving(scene: Scene, k: int) -> list:
    """The traces that change, at frame ``k``: links, fingertip, force (when the scene has
    a finger), contacts so far and the estimate."""
    traces = []
    if scene.links is not None:
        traces.append(_line(scene.links[k], "finger links", _COLOURS["links"], 8,
                            "lines+markers"))
        traces.append(_surface(scene.tips[k], "fingertip", _COLOURS["tip"], 0.5))
        traces.append(_line(scene.forces[k], f"IT-sensed force ({FORCE_SCALE * 1e3:g} mm/N)",
                            _COLOURS["force"], 6))
    shown = scene.contacts[:scene.contact_counts[k]]
    contacts = _line(shown if len(shown) else np.full((1, 3), np.nan), "IT contact centroids",
                     _COLOURS["contacts"], 0, "markers")
    contacts["marker"]["size"] = 2
    traces.append(contacts)
    traces.append(_surface(scene.estimates[k], scene.estimate_label, _COLOURS["estimate"],
                           0.6))
    return traces


def _ranges(scene: Scene) -> dict:
    """Fixed axis ranges (mm) around everything drawn, so frames do not rescale."""
    parts = [scene.contacts.reshape(-1, 3)]
    for grid in (scene.links, scene.tips, scene.object_grid, *scene.estimates):
        if grid is not None:
            parts.append(grid.reshape(-1, 3))
    points = np.vstack(parts) * 1e3
    low, high = np.nanmin(points, axis=0), np.nanmax(points, axis=0)
    pad = 0.05 * (high - low).max() + 1.0
    return {f"{a}axis": dict(range=[float(lo - pad), float(hi + pad)], title=f"{a} (mm)")
            for a, lo, hi in zip("xyz", low, high, strict=True)}


def _controls(scene: Scene, fps: float) -> dict:
    """A play/pause menu and a time slider; playing shows one frame per 1/``fps`` s."""
    still = dict(mode="immediate", frame=dict(duration=0, redraw=True),
                 transition=dict(duration=0))
    play = dict(fromcurrent=True, mode="immediate",
                frame=dict(duration=1000.0 / fps, redraw=True), transition=dict(duration=0))
    return dict(
        updatemenus=[dict(type="buttons", direction="left", x=0.0, y=0.0, xanchor="left",
                          yanchor="top", pad=dict(t=40), buttons=[
                              dict(label="Play", method="animate", args=[None, play]),
                              dict(label="Pause", method="animate", args=[[None], still])])],
        # Hundreds of tick labels would overlap: only the current time is written.
        sliders=[dict(x=0.16, len=0.84, y=0.0, yanchor="top", pad=dict(t=30), ticklen=2,
                      font=dict(color="rgba(0,0,0,0)"),
                      currentvalue=dict(prefix="t = ", suffix=" s", font=dict(color="#444")),
                      steps=[dict(method="animate", label=f"{t:.2f}", args=[[str(k)], still])
                             for k, t in enumerate(scene.times)])])


def scene_figure(scene: Scene, fps: float) -> dict:
    """The plotly figure that plays ``scene`` at ``fps`` frames per second.

    Parameters
    ----------
    scene : Scene
        What to draw.
    fps : float
        Frames shown per second of playing (the scene's frames per simulated second play
        it at the simulated speed).

    Returns
    -------
    dict
        plotly.js's ``{"data", "layout", "frames"}``: the object (when known) first, then
        the moving traces, one frame per scene frame.
    """
    import plotly.io as pio

    fixed = [] if scene.object_grid is None else [
        _surface(scene.object_grid, "object (true)", _COLOURS["object"], 0.35)]
    first = _moving(scene, 0)
    moving = list(range(len(fixed), len(fixed) + len(first)))
    frames = [dict(name=str(k), data=_moving(scene, k), traces=moving)
              for k in range(len(scene.times))]
    layout = dict(title=dict(text=html.escape(scene.title)),
                  template=pio.templates["plotly_white"].to_plotly_json(),
                  scene=dict(aspectmode="data", camera=dict(up=dict(x=0, y=1, z=0)),
                             **_ranges(scene)),
                  legend=dict(x=0.0, y=1.0), margin=dict(l=0, r=0, t=40, b=90),
                  **_controls(scene, fps))
    return dict(data=fixed + first, layout=layout, frames=frames)


_PAGE = """<!DOCTYPE html>
<html lang="en">
<head><meta charset="utf-8"><title>{title}</title>
<style>html, body {{ margin: 0; height: 100%; }} #plot {{ width: 100%; height: 100%; }}</style>
<script>{plotly}</script>
</head>
<body>
<div id="plot"></div>
<script type="application/json" id="{figure_id}">{figure}</script>
<script>
const figure = JSON.parse(document.getElementById("{figure_id}").textContent);
// data-view="ready" on the body once drawn and animatable: what a test waits for.
Plotly.newPlot("plot", figure.data, figure.layout, {{responsive: true}})
  .then(gd => Plotly.addFrames(gd, figure.frames))
  .then(() => {{ document.body.dataset.view = "ready"; }});
</script>
</body>
</html>
"""


def write_page(figure, path, title: str) -> Path:
    """Write ``figure`` as a standalone HTML page to ``path``.

    Through a temporary file in the same folder, renamed once complete.

    Parameters
    ----------
    figure : dict
        plotly.js's figure, with its frames (:func:`scene_figure`).
    path : str or Path
        The ``.html`` file to write.
    title : str
        The page's title.

    Returns
    -------
    Path
        ``path``.
    """
    from plotly.offline import get_plotlyjs

    path = Path(path)
    # "</" would end the script element early; JSON reads "<\\/" as the same "</".
    data = json.dumps(figure, separators=(",", ":")).replace("</", "<\\/")
    text = _PAGE.format(title=html.escape(title), plotly=get_plotlyjs(), figure=data,
                        figure_id=FIGURE_ID)
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
