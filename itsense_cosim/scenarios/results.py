"""The result of a scenario run: time series, summary, plots, and how they are saved.

Files are written to a temporary name in the output folder and renamed, so an interrupted
run never leaves a half-written file behind. The time series is written straight from its
numpy columns, as Parquet by :mod:`.parquet` (pyarrow only reads it back) or as CSV by
pyarrow, and pandas and matplotlib are imported only when a DataFrame or a plot is asked
for: a run that saves its time series and summary needs none of them.
"""

import json
import math
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..files import atomic_write

__all__ = ["SimulationResult", "read_timeseries", "scenario_overrides",
           "write_summary", "PLOTS", "TIMESERIES_FILES"]

PLOTS = ("contacts", "normal_force", "slip_speed", "estimates")
"""The plots a run's folder holds, each as ``<name>.png`` drawn by ``plot_<name>``."""

TIMESERIES_FILES = {"parquet": "timeseries.parquet", "csv": "timeseries.csv"}
"""The time series' file name in a run's folder by format: Parquet by default, CSV with
``run --csv``."""


# The summary metrics a result's repr shows: force tracking, stick-slip and reconstruction.
_REPR_METRICS = ("normal_force_rms_error_N", "stick_fraction", "slip_speed_cv",
                 "radius_error_m")


class SimulationResult:
    """What a run computed.

    Parameters
    ----------
    timeseries : mapping or pandas.DataFrame
        One row per control period: column ``time`` (s) and every recorded signal, as a
        DataFrame or as its columns by name (1-D numpy arrays of one length).
    units : dict
        Column name -> SI unit.
    summary : dict
        Scalar metrics (see :func:`itsense_cosim.scenarios.metrics.summarise`).
    scenario : Scenario
        The scenario that was run, overrides applied.
    estimates : mapping, pandas.DataFrame or callable, optional
        Estimated radius against exploration step per estimator method, as a DataFrame or
        its columns by name (numpy arrays), or a function returning those columns, called
        when they are first needed (a run's summary does not need them); None for none.
    failure : str
        Empty for a completed run, else why and when it stopped.
    estimated_form : tuple or None
        The scenario's online estimate at the end, ``(A, b, c)`` with
        ``r^T A r + 2 b^T r + c = 0`` (r in m, base frame); None while undetermined.

    Attributes
    ----------
    columns : dict
        The time series' columns by name, numpy arrays (SI units): what the metrics, the
        plots and the saved files read, without pandas.
    units, summary, scenario, failure, estimated_form
        As given.
    """

    def __init__(self, timeseries, units: dict, summary: dict, scenario, estimates=None,
                 failure: str = "", estimated_form: tuple | None = None):
        if hasattr(timeseries, "columns") and hasattr(timeseries, "to_numpy"):
            self._frame = timeseries
            self.columns = {name: timeseries[name].to_numpy() for name in timeseries.columns}
        else:
            self._frame = None
            self.columns = {name: np.asarray(values) for name, values in timeseries.items()}
        self.units, self.summary, self.scenario = units, summary, scenario
        self._estimate_frame = estimates if hasattr(estimates, "to_numpy") else None
        self._estimate_source = estimates if callable(estimates) else None
        if self._estimate_source is not None:
            self._estimate_by_name = None  # made on first use
        elif self._estimate_frame is not None:
            self._estimate_by_name = {name: estimates[name].to_numpy()
                                      for name in estimates.columns}
        else:
            self._estimate_by_name = {} if estimates is None else dict(estimates)
        self.failure, self.estimated_form = failure, estimated_form

    @property
    def _estimate_columns(self) -> dict:
        """The estimates' columns by name, made by their function on first use."""
        if self._estimate_by_name is None:
            self._estimate_by_name = dict(self._estimate_source())
            self._estimate_source = None
        return self._estimate_by_name

    def __getstate__(self) -> dict:
        """The result's state to pickle (a sweep's worker, the plot process): the estimates
        made, so that the estimators they come from are not pickled along."""
        return {**self.__dict__, "_estimate_by_name": self._estimate_columns,
                "_estimate_source": None}

    @property
    def timeseries(self):
        """The time series as a pandas DataFrame (built on first use from :attr:`columns`).

        Returns
        -------
        pandas.DataFrame
        """
        if self._frame is None:
            import pandas as pd

            self._frame = pd.DataFrame(self.columns)
        return self._frame

    @property
    def estimates(self):
        """Estimated radius (m) against exploration step per estimator method.

        Returns
        -------
        pandas.DataFrame
            Columns ``step``, ``time`` (s), ``method`` and ``radius`` (m); empty without
            estimates.
        """
        if self._estimate_frame is None:
            import pandas as pd

            self._estimate_frame = pd.DataFrame(self._estimate_columns)
        return self._estimate_frame

    def __repr__(self) -> str:
        """The scenario, simulated time, outcome and a few metrics, on one line."""
        s = self.summary
        metrics = [f"{key}={s[key]:.3g}" for key in _REPR_METRICS
                   if isinstance(s.get(key), (int, float)) and math.isfinite(s[key])]
        outcome = f"failed: {self.failure}" if self.failure else "completed"
        name = getattr(self.scenario, "name", s.get("scenario"))
        return (f"<SimulationResult {name}: {s.get('sim_time_s', float('nan')):.4g} s, "
                f"{outcome}{''.join(', ' + m for m in metrics)}>")

    def to_pandas(self):
        """The time series (:attr:`timeseries`), a pandas DataFrame."""
        return self.timeseries

    def save(self, out_dir, plots: bool = True, csv: bool = False) -> dict:
        """Write the run's files to ``out_dir``, each atomically.

        They are the time series, ``summary.json``, ``estimates.csv`` (when there are
        estimates) and, with ``plots``, the PNG plots.

        Parameters
        ----------
        out_dir : path-like
            The run's folder, made when missing.
        plots : bool
            Whether to draw the plots.
        csv : bool
            The time series as ``timeseries.csv`` (a ``name [unit]`` header) instead of
            ``timeseries.parquet`` (each column's unit in its field's ``unit`` metadata);
            :func:`read_timeseries` reads either.

        Returns
        -------
        dict
            File kind -> path written.
        """
        out = Path(out_dir)
        path = out / TIMESERIES_FILES["csv" if csv else "parquet"]
        atomic_write(path, lambda p: _write_timeseries(p, self.columns, self.units, csv))
        written = {"timeseries": path,
                   "summary": write_summary(out / "summary.json", self.summary)}
        if any(len(values) for values in self._estimate_columns.values()):
            path = out / "estimates.csv"
            atomic_write(path, lambda p: _write_table(p, self._estimate_columns))
            written["estimates"] = path
        if plots:
            written.update(self.save_plots(out))
        return written

    def save_plots(self, out_dir, names=PLOTS) -> dict:
        """Draw the plots ``names`` (of :data:`PLOTS`) as ``<name>.png`` in ``out_dir``.

        Parameters
        ----------
        out_dir : path-like
            The run's folder, made when missing.
        names : sequence of str
            The plots to draw, in order: ``contacts`` (:meth:`plot_contacts`),
            ``normal_force``, ``slip_speed`` and ``estimates``.

        Returns
        -------
        dict
            Plot name -> PNG path written; a plot with nothing to show is left out.

        Raises
        ------
        ParameterError
            For a name not in :data:`PLOTS`.
        """
        unknown = [name for name in names if name not in PLOTS]
        if unknown:
            raise ParameterError(f"unknown plot {unknown[0]!r}; expected one of "
                                 f"{', '.join(PLOTS)}")
        written = {}
        for name in names:
            fig = getattr(self, f"plot_{name}")()
            if fig is None:
                continue
            path = Path(out_dir) / f"{name}.png"
            atomic_write(path, lambda p, fig=fig: fig.savefig(p, dpi=110, format="png"))
            _close(fig)
            written[name] = path
        return written

    def view(self, path="view.html"):
        """Write a standalone HTML page that plays this run in 3-D in a browser, offline.

        The finger's links and fingertip, the object, the IT contact points as they
        accumulate, the online estimate as it converges and the sensed force
        (:func:`itsense_cosim.view.write_view`).

        Parameters
        ----------
        path : path-like
            The HTML file to write (replaced atomically).

        Returns
        -------
        pathlib.Path
            The file written.
        """
        from ..view import write_view

        return write_view(self, path)

    # -- plots -------------------------------------------------------------------------
    def plot_contacts(self, ax=None):
        """Plot the contact centroids (mm, base frame) over the true and estimated surfaces.

        For a planar finger the plot is zoomed on the explored arc, over the true
        cross-section, the online estimate and a batch fit of the circle or conic (paper
        Fig. 5); for a spatial finger it is a 3-D view with the object's and the fitted
        quadric's surfaces.

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
            The axes to draw on (3-D axes for a spatial finger); by default a new figure's.

        Returns
        -------
        matplotlib.figure.Figure
            The figure drawn on.
        """
        valid = self.columns["contact_valid"] > 0.5
        if self.summary.get("finger_joints", 2) > 2:
            return self._plot_contacts_3d(valid, ax)
        fig, ax = _axes(ax)
        sensed = self._stacked("sensed_contact_point_", "xy", valid)
        true = self._stacked("true_contact_point_", "xy", valid)
        ax.plot(*(sensed.T * 1e3), ".", ms=2, zorder=3, label="IT contact centroids")
        ax.plot(*(true.T * 1e3), "-", color="0.3", lw=0.8, zorder=2,
                label="true contact points")
        limits = _zoom(np.vstack([sensed, true]) * 1e3)
        surface = _true_form(self.scenario, self.summary, dim=2)
        if surface is not None:
            _draw_conic(ax, surface, limits, "k", "-", "true cross-section")
        if self.estimated_form is not None:
            radius = self.summary.get("estimated_radius_m", float("nan")) * 1e3
            _draw_conic(ax, self.estimated_form, limits, "C1", "-",
                        f"{self.summary.get('estimator_method')} online estimate "
                        f"(R = {radius:.2f} mm)")
        fit = _batch_fit(sensed, -self._stacked("sensed_normal_", "xy", valid), self.summary)
        if fit is not None:
            _draw_conic(ax, fit.homogeneous(), limits, "C3", "--",
                        f"batch lsq fit of the centroids (R = {_fit_radius_mm(fit)})")
        if limits is not None:
            ax.set_xlim(*limits[0])
            ax.set_ylim(*limits[1])
        ax.set_aspect("equal", adjustable="box")
        _finish(ax, "x (mm)", "y (mm)", self._title("contact centroids (base frame)\n"
                                                    + self._radius_note()))
        return fig

    def _title(self, what: str) -> str:
        """The scenario's name, what the plot shows and, on a second line, the overrides."""
        changed = scenario_overrides(self.scenario)
        head = f"{getattr(self.scenario, 'name', self.summary.get('scenario'))}: {what}"
        return head + ("\n" + ", ".join(changed) if changed else "")

    def _radius_note(self) -> str:
        """The scenario's estimator method and its final radius against the true one."""
        est, true = self.summary.get("estimated_radius_m"), self.summary.get("true_radius_m")
        radii = self.summary.get("principal_radii_m") or []
        if (not isinstance(est, (int, float)) or not math.isfinite(est)) and radii:
            shown = ", ".join(f"{r * 1e3:.1f}" for r in radii)
            return f"{self.summary.get('estimator_method')} principal radii {shown} mm"
        if not isinstance(est, (int, float)) or not math.isfinite(est):
            return "no radius estimate"
        note = f"{self.summary.get('estimator_method')} R = {est * 1e3:.2f} mm"
        return note + (f" (true {true * 1e3:.2f} mm)" if true else "")

    def _stacked(self, prefix: str, axes: str, rows) -> np.ndarray:
        """The columns ``prefix + a`` for each of ``axes`` side by side, at ``rows``."""
        return np.column_stack([self.columns[prefix + a][rows] for a in axes])

    def _plot_contacts_3d(self, valid, ax):
        from matplotlib.figure import Figure

        if ax is None:
            fig = Figure(figsize=(6.4, 5.2), layout="constrained")
            ax = fig.add_subplot(projection="3d")
        fig = ax.figure
        sensed = self._stacked("sensed_contact_point_", "xyz", valid)
        true = self._stacked("true_contact_point_", "xyz", valid)
        ax.plot(*(sensed.T * 1e3), ".", ms=1.5, zorder=3, label="IT contact centroids")
        ax.plot(*(true.T * 1e3), "-", color="0.3", lw=0.6, alpha=0.7,
                label="true contact points")
        normal = -self._stacked("sensed_normal_", "xyz", valid)
        surface = _true_form(self.scenario, self.summary, dim=3)
        if surface is not None and len(true):
            _draw_patch(ax, surface, true, normal, "0.4", "true surface")
        if self.estimated_form is not None and len(sensed):
            _draw_patch(ax, self.estimated_form, sensed, normal, "C1",
                        f"{self.summary.get('estimator_method')} online estimate")
        fit = _batch_fit(sensed, normal, self.summary)
        if fit is not None:
            _draw_patch(ax, fit.homogeneous(), sensed, normal, "C3",
                        "batch lsq fit of the centroids")
        if len(sensed):
            _equal_box(ax, np.vstack([sensed, true]) * 1e3)
        ax.view_init(vertical_axis="y")  # the scenarios put "up" along the base frame's y
        for a, label in zip("xyz", ("set_xlabel", "set_ylabel", "set_zlabel"), strict=True):
            getattr(ax, label)(f"{a} (mm)")
        ax.set_title(self._title("contact centroids (base frame)\n" + self._radius_note()),
                     fontsize=9)
        ax.legend(loc="best", fontsize=8)
        return fig

    def plot_normal_force(self, ax=None):
        """Plot the normal force (N) against time (s): IT-sensed, true and desired (paper Fig. 6).

        The IT-sensed value is drawn over the true one, the desired value dashed.

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
            The axes to draw on; by default a new figure's.

        Returns
        -------
        matplotlib.figure.Figure
            The figure drawn on.
        """
        fig, ax = _axes(ax)
        cols = self.columns
        # The true force in a wide grey band under the thin sensed line, so both stay visible
        # where they agree to within the sensor's noise.
        ax.plot(cols["time"], cols["true_normal_force"], color="0.6", lw=2.2, zorder=2,
                label="true")
        ax.plot(cols["time"], cols["sensed_normal_force"], color="C0", lw=0.7, zorder=3,
                label="IT sensed")
        ax.axhline(self.scenario.get("control.normal_force"), ls="--", color="k", zorder=4,
                   label="desired")
        _finish(ax, "time (s)", "normal force (N)", self._title("normal force"))
        return fig

    def plot_slip_speed(self, ax=None):
        """Plot the true material slip speed (mm/s) against time (s), with the commanded speed.

        The slip speed is the tip's material point's against the object's surface; the
        commanded speed is the contact point's along the surface. Stick-slip shows as
        intervals at zero.

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
            The axes to draw on; by default a new figure's.

        Returns
        -------
        matplotlib.figure.Figure
            The figure drawn on.
        """
        fig, ax = _axes(ax)
        time, speed = self.columns["time"], self.columns["true_slip_speed"] * 1e3
        exploring = self.columns["phase"] == 2
        ax.plot(time, speed, lw=0.7, label="material slip speed (true)")
        if self.scenario.get("control.motion") != "roll":
            ax.axhline(self.scenario.get("control.tangential_speed") * 1e3, ls="--",
                       color="k", label="commanded contact-point speed along the surface\n"
                       "(control.tangential_speed)")
        mean = self.summary.get("slip_speed_mean_m_per_s")
        if isinstance(mean, float) and math.isfinite(mean):
            ax.axhline(mean * 1e3, ls=":", color="C1",
                       label=f"mean while exploring ({mean * 1e3:.2g} mm/s)")
        if exploring.any():
            # Approach and press are shaded: their impact transients are not the sliding.
            start, stop = time[exploring][[0, -1]]
            ax.axvspan(time[0], start, color="0.9", zorder=0, label="approach and press")
            ax.axvspan(stop, time[-1], color="0.9", zorder=0)
        _finish(ax, "time (s)", "slip speed (mm/s)", self._title("slip speed"))
        return fig

    def plot_estimates(self, ax=None):
        """Plot each online method's estimated radius (mm) against the exploration step.

        The radius axis is on a symlog scale; the batch fits of all the contacts are
        horizontal lines.

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
            The axes to draw on; by default a new figure's.

        Returns
        -------
        matplotlib.figure.Figure
            The figure drawn on, or None when the run recorded no estimates.
        """
        est = {name: np.asarray(values) for name, values in self._estimate_columns.items()}
        if not len(est.get("radius", ())):
            return None
        fig, ax = _axes(ax)
        true = self.summary.get("true_radius_m")
        for method in sorted(set(est["method"].tolist())):
            rows = est["method"] == method
            ax.plot(est["step"][rows], est["radius"][rows] * 1e3, lw=0.9, label=method)
        batch = {m: r for m, r in (self.summary.get("radius_by_method_m") or {}).items()
                 if m.startswith("batch_") and isinstance(r, float) and math.isfinite(r)}
        for k, (method, radius) in enumerate(sorted(batch.items())):
            ax.axhline(radius * 1e3, ls=(0, (1, 2 + k)), color=f"C{5 + k}", lw=1.2,
                       label=f"{method} (one fit of all contacts)")
        if true:
            ax.axhline(true * 1e3, ls="--", color="k", label="true")
        # Radii span millimetres to metres (the paper's constant gain starts metres off), so
        # a symlog scale keeps every method on the plot, linear within 1 mm of zero.
        ax.set_yscale("symlog", linthresh=1.0)
        # Plain numbers (1, 10, 100) rather than powers of ten: mathtext's parser took a
        # third of this plot's drawing time.
        ax.yaxis.set_major_formatter("{x:g}")
        radii = est["radius"].astype(float)
        if (radii[~np.isnan(radii)] >= 0).all():
            ax.set_ylim(bottom=0.0)
        _finish(ax, "exploration step (valid contacts)", "estimated radius (mm, symlog)",
                self._title("surface reconstruction"))
        return fig


def scenario_overrides(scenario) -> list[str]:
    """The ``KEY=VALUE`` overrides that made ``scenario`` from its file.

    Parameters
    ----------
    scenario : Scenario
        A scenario; its ``raw`` table is compared with its source file's.

    Returns
    -------
    list of str
        The changed keys in order, ``[]`` when the file cannot be read.
    """
    from .scenario import read_toml

    source, raw = getattr(scenario, "source", None), getattr(scenario, "raw", None)
    if not source or raw is None or not Path(source).is_file():
        return []
    try:
        original = _flat(read_toml(Path(source), "scenario"))
    except Exception:  # noqa: BLE001 (a title must never fail a run's save)
        return []
    return [f"{key}={_short(value)}" for key, value in _flat(raw).items()
            if original.get(key, _MISSING) != value]


_MISSING = object()


def _flat(table: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in table.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def _short(value) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_short(v) for v in value) + "]"
    return str(value)


def _zoom(points_mm: np.ndarray, margin: float = 0.25, least: float = 4.0):
    """Axis limits (mm) bracketing ``points_mm`` with ``margin`` of their span each side,
    at least ``least`` mm wide; None without points."""
    if not len(points_mm):
        return None
    low, high = points_mm.min(axis=0), points_mm.max(axis=0)
    pad = np.maximum(margin * (high - low), (least - (high - low)) / 2)
    return [(lo - p, hi + p) for lo, hi, p in zip(low, high, pad, strict=True)]


def _rotation(angles) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)``, the object's orientation as the plant builds it."""
    yaw, pitch, roll = angles
    cz, sz, cy, sy, cx, sx = (np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch),
                              np.cos(roll), np.sin(roll))
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return rz @ ry @ rx


def _true_form(scenario, summary: dict, dim: int):
    """The true object as ``(A, b, c)``, ``r^T A r + 2 b^T r + c = 0`` in m, restricted to
    the first ``dim`` axes; None for an object that is not a sphere, cylinder or ellipsoid."""
    try:
        obj = scenario.get("object")
    except Exception:  # noqa: BLE001 (a plot draws what it can)
        return None
    centre = summary.get("object_position_m") or obj.get("position")
    if centre is None or None in centre:
        return None
    kind, rot = obj.get("kind"), _rotation(obj.get("orientation") or (0.0, 0.0, 0.0))
    if kind == "sphere":
        local = np.eye(3) / obj["radius"] ** 2
    elif kind == "cylinder":
        local = np.diag([1.0, 1.0, 0.0]) / obj["radius"] ** 2
    elif kind == "ellipsoid":
        local = np.diag(1.0 / np.asarray(obj["semi_axes"], dtype=float) ** 2)
    else:
        return None
    a = rot @ local @ rot.T
    centre = np.asarray(centre, dtype=float)
    a, b, c = a, -a @ centre, float(centre @ a @ centre - 1.0)
    if dim == 2:
        # The section z = centre z, where the planar finger explores.
        z = centre[2]
        b2 = b[:2] + a[:2, 2] * z
        return a[:2, :2], b2, float(c + 2 * b[2] * z + a[2, 2] * z * z)
    return a, b, c


def _batch_fit(points: np.ndarray, normals: np.ndarray, summary: dict):
    """One lsq fit of the contacts ``points`` (m) with outward ``normals``, shape
    ``(n, dim)``, with the scenario's estimator shape (None with too few contacts or when
    the fit fails)."""
    from ..estimation import fit_quadric

    if len(points) < 3 * points.shape[1]:
        return None
    try:
        fit = fit_quadric(points, normals, "lsq", shape=summary.get("estimator_shape")
                          or "general")
    except Exception:  # noqa: BLE001 (a plot draws what it can)
        return None
    return fit if fit.determined else None


def _fit_radius_mm(fit) -> str:
    try:
        return f"{float(fit.principal_radii()[0]) * 1e3:.2f} mm"
    except Exception:  # noqa: BLE001
        return "n/a"


def _draw_conic(ax, form, limits, color, style, label) -> None:
    """The zero set of a 2-D ``(A, b, c)`` over ``limits`` (mm) as a contour line."""
    if limits is None:
        return
    a, b, c = form
    x, y = np.meshgrid(np.linspace(*limits[0], 240), np.linspace(*limits[1], 240))
    r = np.stack([x, y], axis=-1) * 1e-3
    f = np.einsum("...i,ij,...j->...", r, a, r) + 2 * r @ b + c
    ax.contour(x, y, f, levels=[0.0], colors=color, linestyles=style, linewidths=1.0)
    ax.plot([], [], color=color, ls=style, lw=1.0, label=label)


def _draw_patch(ax, form, points, normals, color, label, n: int = 15) -> None:
    """The surface ``(A, b, c)`` over the patch the contacts ``points`` cover (m), as a
    wireframe: each node of a grid in the mean tangent plane moved along the mean normal
    to the nearest root."""
    a, b, c = form
    normal = normals.mean(axis=0)
    normal /= np.linalg.norm(normal)
    basis = np.linalg.svd(normal[None, :])[2][1:]
    centre = points.mean(axis=0)
    uv = (points - centre) @ basis.T
    span = np.maximum(np.ptp(uv, axis=0), 2e-3)
    u, v = np.meshgrid(*(np.linspace(-0.75 * s, 0.75 * s, n) + m
                         for s, m in zip(span, uv.min(axis=0) + span / 2, strict=True)))
    g = centre + u[..., None] * basis[0] + v[..., None] * basis[1]
    qa = normal @ a @ normal
    qb = np.einsum("...i,ij,j->...", g, a, normal) + b @ normal
    qc = np.einsum("...i,ij,...j->...", g, a, g) + 2 * g @ b + c
    disc = qb**2 - qa * qc
    with np.errstate(invalid="ignore", divide="ignore"):
        roots = np.stack([(-qb + np.sqrt(disc)) / qa, (-qb - np.sqrt(disc)) / qa])
        if abs(qa) < 1e-12:
            roots = np.stack([-qc / (2 * qb)] * 2)
    t = np.where(np.abs(roots[0]) < np.abs(roots[1]), roots[0], roots[1])
    # Nodes whose nearest root is far off the patch belong to another sheet: leave them out.
    t[~(np.abs(t) < span.max())] = np.nan
    surf = (g + t[..., None] * normal) * 1e3
    ax.plot_wireframe(*(surf[..., k] for k in range(3)), color=color, lw=0.5, alpha=0.6,
                      label=label)


def _equal_box(ax, points_mm: np.ndarray) -> None:
    """A cube of axis limits around ``points_mm`` and an equal box aspect."""
    centre = (points_mm.min(axis=0) + points_mm.max(axis=0)) / 2
    half = max(np.ptp(points_mm, axis=0).max() * 0.6, 2.0)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))


def _finish(ax, xlabel: str, ylabel: str, title: str) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10 if "\n" not in title else 9)
    ax.legend(loc="best", fontsize=7 if len(ax.get_legend_handles_labels()[1]) > 5 else 8)


def _axes(ax):
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure

    # Fixed margins, room for a three-line title: the constrained layout measured every
    # tick label twice per save, half of the four plots' time.
    fig = Figure(figsize=(6.4, 4.4))
    fig.subplots_adjust(left=0.11, right=0.975, bottom=0.105, top=0.845)
    return fig, fig.add_subplot()


def _close(fig):
    fig.clear()


def _write_timeseries(path: Path, columns: dict, units: dict, csv: bool) -> None:
    """The columns as Parquet, or as CSV with ``name [unit]`` headers, at ``path``."""
    if not csv:
        # Our own writer: pyarrow's import alone would add 67 MB to the run's peak memory.
        from .parquet import write_parquet

        write_parquet(path, columns, units)
        return
    import pyarrow as pa
    from pyarrow import csv as pa_csv

    arrays, fields = [], []
    for name, values in columns.items():
        data = np.ascontiguousarray(values, dtype=float)
        # From the numpy buffer itself: pa.array() would import pandas to inspect it.
        arrays.append(pa.Array.from_buffers(pa.float64(), len(data),
                                            [None, pa.py_buffer(data)]))
        fields.append(pa.field(f"{name} [{units.get(name, '1')}]", pa.float64()))
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    # Arrow writes each double's shortest representation that reads back exactly.
    pa_csv.write_csv(table, path, pa_csv.WriteOptions(quoting_style="needed"))


def _write_table(path: Path, columns: dict) -> None:
    """``columns`` as CSV at ``path``: numbers to 9 significant digits, NaN as an empty
    field (as pandas writes them), text as it is."""
    import csv

    def text(value):
        if isinstance(value, (float, np.floating)):
            return "" if math.isnan(value) else f"{value:.9g}"
        return str(value)

    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        writer.writerows(zip(*([text(v) for v in values.tolist()]
                               for values in map(np.asarray, columns.values())), strict=True))


def read_timeseries(path):
    """A run's time series and units, from its folder or its Parquet or CSV file.

    Parameters
    ----------
    path : path-like
        A run's output folder (holding one of :data:`TIMESERIES_FILES`), or the file.

    Returns
    -------
    frame : pandas.DataFrame
        One row per control period, columns by signal name (SI units).
    units : dict
        Column name -> unit.

    Raises
    ------
    ParameterError
        When the folder holds no time series or the file is neither Parquet nor CSV.
    """
    path = Path(path)
    if path.is_dir():
        found = [path / name for name in TIMESERIES_FILES.values() if (path / name).is_file()]
        if not found:
            raise ParameterError(f"{path}: no time series in this folder; expected "
                                 f"{' or '.join(TIMESERIES_FILES.values())}")
        path = found[0]
    if path.suffix == ".parquet":
        from pyarrow import parquet

        table = parquet.read_table(path)
        units = {f.name: (f.metadata or {}).get(b"unit", b"1").decode() for f in table.schema}
        return table.to_pandas(), units
    if path.suffix == ".csv":
        import pandas as pd

        frame = pd.read_csv(path)
        names = [str(c).rsplit(" [", 1) for c in frame.columns]
        units = {n[0]: n[1].rstrip("]") if len(n) == 2 else "1" for n in names}
        return frame.set_axis([n[0] for n in names], axis=1), units
    raise ParameterError(f"{path}: expected a time series as .parquet or .csv")


def write_summary(path: Path, summary: dict) -> Path:
    """Write ``summary`` as indented JSON (atomically), NaN and infinities as ``null``.

    Parameters
    ----------
    path : Path
        The ``summary.json`` to write.
    summary : dict
        Metrics by name; numpy scalars and arrays are written as numbers and lists.

    Returns
    -------
    Path
        ``path``.
    """
    atomic_write(path, lambda p: p.write_text(json.dumps(_jsonable(summary), indent=2) + "\n"))
    return path


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value
