"""What a 3-D view of a run shows, frame by frame.

The finger, the accumulating IT contacts, the online estimate as it converges and the
sensed force, with the object. A scene holds numbers only (m, s);
:mod:`~itsense_cosim.view.page` draws it. The run's time series is sampled at ``fps``
frames per second of simulated time, at most ``max_frames`` frames, and at most
``max_contacts`` contacts are drawn, evenly spread over the run: enough for a browser to
play smoothly.
"""

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..estimation import fit_quadric
from ..plant.contact import contact_parameters
from ..plant.parameters import ParameterSet
from ..scenarios.loop_parameters import plant_overrides
from ..scenarios.reconstruction import Reconstruction
from .meshes import ellipsoid_grid, form_grid, patch_grid
from .poses import finger_poses

__all__ = ["Scene", "FPS", "MAX_FRAMES", "MAX_CONTACTS", "frame_rows", "run_scene",
           "replay_scene"]

FPS = 25.0
"""Frames per second of simulated time."""

MAX_FRAMES = 300
"""Most frames a view holds (a longer run gets fewer per second)."""

MAX_CONTACTS = 400
"""Most contacts a view draws."""

FORCE_SCALE = 0.01
"""Length (m) of the drawn force vector per newton."""


@dataclass
class Scene:
    """A run's view, frame by frame (lengths in m, base frame).

    Attributes
    ----------
    title : str
        What the view shows.
    times : numpy.ndarray
        Each frame's simulated time (s), shape ``(F,)``.
    contacts : numpy.ndarray
        The drawn IT contact centroids, shape ``(M, 3)``, in the order they were sensed.
    contact_counts : numpy.ndarray
        How many of ``contacts`` each frame shows, shape ``(F,)``.
    estimates : list
        Each frame's estimated surface as a grid (:mod:`~itsense_cosim.view.meshes`), None
        while undetermined.
    estimate_label : str
        The estimator that made ``estimates``.
    object_grid : numpy.ndarray or None
        The true object's surface grid, None when unknown or not drawable.
    links : numpy.ndarray or None
        The finger's joints and sensor origin per frame, shape ``(F, joints + 1, 3)``.
    tips : numpy.ndarray or None
        The fingertip's grid per frame, shape ``(F, rows, columns, 3)``.
    forces : numpy.ndarray or None
        The sensed force on the fingertip drawn from the contact centroid,
        :data:`FORCE_SCALE` m per N, shape ``(F, 2, 3)``; NaN without a valid contact.
    """

    title: str
    times: np.ndarray
    contacts: np.ndarray
    contact_counts: np.ndarray
    estimates: list
    estimate_label: str
    object_grid: np.ndarray | None = None
    links: np.ndarray | None = None
    tips: np.ndarray | None = None
    forces: np.ndarray | None = None


def frame_rows(time: np.ndarray, fps: float = FPS, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """The rows of a time series (``time`` in s, increasing) that make a view's frames.

    One every ``1/fps`` s of simulated time from the first row, and the last row; when that
    makes more than ``max_frames``, ``max_frames`` evenly spread from the first row to the
    last. Each frame is the last row at or before its time.

    Parameters
    ----------
    time : numpy.ndarray
        The rows' times (s).
    fps : float
        Frames per second of simulated time.
    max_frames : int
        The most frames.

    Returns
    -------
    numpy.ndarray
        Row indices, increasing, shape ``(F,)`` with
        ``F = min(max_frames, ceil(span fps) + 1)`` for a span of ``span`` s.
    """
    span = float(time[-1] - time[0])
    steps = max(0, math.ceil(span * fps - 1e-9))
    if steps + 1 <= max_frames:
        at = np.append(time[0] + np.arange(steps) / fps, time[-1])
    else:
        at = np.linspace(time[0], time[-1], int(max_frames))
    return np.searchsorted(time, at + 1e-12, side="right") - 1


def _drawn_contacts(valid: np.ndarray, max_contacts: int) -> np.ndarray:
    """The rows of the drawn contacts among the ``valid`` ones, evenly spread."""
    rows = np.flatnonzero(valid)
    return rows[::max(1, math.ceil(len(rows) / max_contacts))]


def run_scene(result, fps: float = FPS, max_frames: int = MAX_FRAMES,
              max_contacts: int = MAX_CONTACTS) -> Scene:
    """The :class:`Scene` of a scenario run.

    Parameters
    ----------
    result : SimulationResult
        The run (its time series, summary and scenario).
    fps : float
        Frames per second of simulated time.
    max_frames : int
        The most frames.
    max_contacts : int
        The most contacts drawn.

    Returns
    -------
    Scene
    """
    ts, sc = result.timeseries, result.scenario
    rows = frame_rows(ts["time"].to_numpy(), fps, max_frames)
    poses = finger_poses(sc, result.summary)
    # The joint angles in recorded order (a three-joint port labels them x, y, z).
    q = ts[[c for c in ts.columns if c.startswith("q_")]].to_numpy()
    links, rotations = poses.place(q[rows])
    centres = ts[[f"tip_center_{a}" for a in "xyz"]].to_numpy()[rows]
    tips = np.stack([ellipsoid_grid(c, r * poses.tip_semi_axes)
                     for c, r in zip(centres, rotations, strict=True)])
    valid = (ts["contact_valid"].to_numpy() > 0.5) & (ts["phase"].to_numpy() >= 1)
    sensed = ts[[f"sensed_contact_point_{a}" for a in "xyz"]].to_numpy()
    drawn = _drawn_contacts(valid, max_contacts)
    force = np.einsum("fij,fj->fi", rotations,
                      ts[[f"measured_force_{a}" for a in "xyz"]].to_numpy()[rows])
    start = np.where(valid[rows, None], sensed[rows], np.nan)
    reach = _reach(links, sensed[valid])
    estimates = _estimates(result, rows, 2 if poses.planar else 3, reach)
    near = sensed[valid].mean(axis=0) if valid.any() else links[0, -1]
    name = getattr(sc, "name", result.summary.get("scenario"))
    return Scene(
        title=f"{name}: {ts['time'].iloc[-1]:.3g} s simulated",
        times=ts["time"].to_numpy()[rows], contacts=sensed[drawn],
        contact_counts=np.searchsorted(drawn, rows, side="right"),
        estimates=estimates, estimate_label=f"{result.summary.get('estimator_method')} "
        "online estimate", object_grid=form_grid(poses.object_form, near, reach),
        links=links, tips=tips,
        forces=np.stack([start, start + FORCE_SCALE * force], axis=1))


def _reach(links: np.ndarray, contacts: np.ndarray) -> float:
    """Half the length (m) an object's cylinder or a planar estimate is drawn: half the
    finger's length, or the contacts' spread if larger."""
    finger = np.linalg.norm(np.diff(links[0], axis=0), axis=1).sum()
    spread = np.ptp(contacts, axis=0).max() if len(contacts) else 0.0
    return 0.5 * max(finger, spread)


def _estimates(result, rows: np.ndarray, dim: int, half_length: float) -> list:
    """The online estimate at each of ``rows``, fed the run's contacts again in order as
    the run fed them (:class:`~itsense_cosim.scenarios.reconstruction.Reconstruction`,
    the scenario's method only), drawn over the patch of all the contacts."""
    sc = result.scenario.with_overrides({"estimator.compare": False})
    tracker = Reconstruction(sc, dim=dim, contact_stiffness=_contact_stiffness(sc))
    ts = result.timeseries
    columns = [(name, None, None) for name in ts.columns]
    data, time = ts.to_numpy(), ts["time"].to_numpy()
    out, fed = [], 0
    for row in rows:
        tracker.update(data[fed:row + 1], columns, time[fed:row + 1])
        fed = row + 1
        out.append(tracker.estimated_form())
    if not tracker.fed:
        return [None] * len(rows)
    points, normals = tracker.contacts()
    return [None if form is None else patch_grid(form, points, normals, half_length)
            for form in out]


def _contact_stiffness(scenario) -> float | None:
    """The contact stiffness (N/m^1.5) the run's estimators knew, for
    ``estimator.penetration_correction`` (None without it)."""
    if not scenario.values["estimator"]["penetration_correction"]:
        return None
    params = ParameterSet(contact_parameters())
    given = {k: v for k, v in plant_overrides(scenario).items() if k in params}
    stiffness = params.as_dict(params.vector(given))["contact_stiffness"]
    return stiffness * (1.0 + scenario.values["model_error"]["contact_stiffness"])


def replay_scene(result, fps: float = FPS, max_frames: int = MAX_FRAMES,
                 max_contacts: int = MAX_CONTACTS) -> Scene:
    """The :class:`Scene` of a replayed log.

    Its IT contacts and, at each frame, a batch least-squares fit of the contacts so far.
    The contacts are in the world frame when the log has a pose, else in the sensor frame;
    the log gives no finger and no object to draw.

    Parameters
    ----------
    result : ReplayResult
        The replay (its contacts table and summary).
    fps : float
        Frames per second of the log's time.
    max_frames : int
        The most frames.
    max_contacts : int
        The most contacts drawn.

    Returns
    -------
    Scene
    """
    c, s = result.contacts, result.summary
    prefix = "sensed" if "sensed_contact_point_x" in c else "sensor"
    valid = c["contact_valid"].to_numpy() > 0.5
    if not valid.any():
        raise ParameterError(f"{s.get('source')}: no valid contact to view")
    points = c[[f"{prefix}_contact_point_{a}" for a in "xyz"]].to_numpy()
    # The table holds the fingertip's normals; the fits take the object's.
    normals = -c[[f"{prefix}_normal_{a}" for a in "xyz"]].to_numpy()
    rows = frame_rows(c["time"].to_numpy(), fps, max_frames)
    drawn = _drawn_contacts(valid, max_contacts)
    dim = s.get("fit_dimension", 3)
    shape = s.get("estimator_shape") or "general"
    used = np.flatnonzero(valid)
    half = 0.5 * np.ptp(points[used], axis=0).max()
    z = float(points[used, 2].mean())
    estimates = []
    for row in rows:
        now = used[used <= row]
        fit = (fit_quadric(points[now, :dim], normals[now, :dim], "lsq", shape=shape)
               if len(now) >= 3 * dim else None)
        estimates.append(patch_grid(fit.homogeneous(), points[used, :dim],
                                    normals[used, :dim], half, z=z)
                         if fit is not None and fit.determined else None)
    return Scene(title=f"{s.get('source')}: replay, {prefix.replace('sensed', 'world')} "
                 "frame", times=c["time"].to_numpy()[rows], contacts=points[drawn],
                 contact_counts=np.searchsorted(drawn, rows, side="right"),
                 estimates=estimates, estimate_label="batch lsq fit of the contacts so far")
