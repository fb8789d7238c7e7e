"""Exploration strategies of the spatial finger and the 3-D reconstruction summary.

The hybrid controller slides the tip along ``axis x n`` (its parameters ``explore_axis_x/y/z``,
``n`` the fingertip normal). Held fixed, that axis traces one curve on the object, and the
points and normals of one curve cannot determine the ten parameters of a general quadric:
the regressors must span the parameter space (the persistent-excitation remark of the
paper's section 3). Between chunks of the loop an :class:`ExplorationStrategy` reads the
chunk's contacts and sets the axis for the next chunk (``control.strategy``):

``"fixed"``
    The scenario's axis throughout (the planar finger's only strategy).
``"raster"``
    A boustrophedon over a square patch of side ``control.explore_span`` in the tangent plane
    of the first explored contact: legs along the scenario's direction of travel, shifted by
    ``control.raster_spacing`` across it at each end.
``"active"``
    The raster's moves until its estimate is well conditioned (excitation, the smallest over
    largest eigenvalue of the estimator's equilibrated information matrix, at least
    :data:`WELL_CONDITIONED`); from then on, among :data:`CANDIDATES` tangent directions it
    predicts the contacts of the next :data:`LOOK_AHEAD` along each one on the estimate and
    takes the direction whose predicted contacts most raise the excitation, within a disc
    of diameter ``control.explore_span`` about the first explored contact, and keeps it for
    :data:`COMMIT_LENGTH`.

Both steer from the position loop's target, which the tip follows a few millimetres behind.

``control.motion`` chooses how the tip travels (see :mod:`~itsense_cosim.control.hybrid`):
``"slide"`` translates the contact point along ``axis x n``; ``"roll"`` turns the fingertip
about the tangent axis through the contact at ``control.roll_rate`` (rad/s), so that the
contact travels over the fingertip as well as over the object. The three-joint finger turns
its tip only about its abduction and flexion axes, so it rolls along the flexion plane (a
roll about the finger's own axis is out of its reach), and with little slip only near the
posture where the contact lies on the line through its two flexion joints
(``scenarios/sphere_3d_rolling.toml``); in the flexion plane the held contact leaves it one
path, which a roll and a slide both follow.

The strategy also follows the estimate against the true object at the end of every chunk,
which gives the contacts each strategy needs to reach a radius error (:meth:`summary`).
"""

import copy
import math

import casadi as ca
import numpy as np

from ..errors import ITSenseError, ScenarioError
from ..estimation import QuadricEstimator
from ..geometry import Cylinder
from ..geometry.quadric import classify_radii, principal_frame, project_on
from ..plant.contact import DEFAULT_QUADRIC_SIGN, object_surface
from .reconstruction import ContactMeans
from .stepping import CHUNK_PERIODS

__all__ = ["STRATEGIES", "STEER_PERIODS", "CANDIDATES", "LOOK_AHEAD", "COMMIT_LENGTH",
           "WELL_CONDITIONED", "ExplorationStrategy", "RasterStrategy", "ActiveStrategy",
           "exploration_strategy", "check_motion", "true_surface"]

STRATEGIES = ("fixed", "raster", "active")

STEER_PERIODS = 50
"""Control periods per chunk of a spatial run (50 ms at 1 kHz): how often the axis can change
(0.25 mm of travel at 5 mm/s) and the resolution of the contact counts in the summary."""

CANDIDATES = 12
"""Tangent directions the active strategy compares, 30 degrees apart."""

LOOK_AHEAD = 3e-3
"""Length (m) of the predicted path along each candidate direction."""

_PREDICTED = 6  # predicted contacts along the look-ahead

COMMIT_LENGTH = 2e-3
"""Travel (m) of the target along a chosen direction before the active strategy chooses
again."""

WELL_CONDITIONED = 2e-6
"""Excitation (dimensionless, :attr:`~itsense_cosim.estimation.QuadricEstimator.excitation`)
of the active strategy's own estimate from which it steers by predictions on it.

Below it the data do not determine the quadric, and predictions on the estimate score its
artefacts: steered from the first contacts on, the estimate on the sphere's seed 4 kept an
excitation near 5e-9 and principal radii from tens of millimetres to metres, of either
sign; the best scores went to directions whose look-ahead left it for the tangent plane,
and the tip shuttled along one line. On the raster's path the excitation passes 1e-6 on the
second row, about 4 s into the 3-D scenarios, with the radii within 2.5 mm of the true
ones. 2e-6 reaches the goal on every run of sensor seeds 1-8 with RK4 and DOPRI5 on the
three 3-D scenarios, as do 1e-6 and (seeds 1-4) 4e-6; 5e-7 misses two runs of seeds 1-4."""

_CORRECTION_LENGTH = 2e-3  # m: the raster steers back to its row over about this distance
_CONTACT_MEAN = 10  # latest valid contacts averaged into the point and normal that steer


def _unit(v):
    return v / np.linalg.norm(v)


def _candidate_plane(normal):
    """The tangent axes (3 x 2 columns) the active strategy's candidates are measured from.

    They are fixed by ``normal`` alone, so that a run repeats.
    """
    return np.linalg.svd(normal[None, :])[2][1:].T


def true_surface(loop):
    """The true object of ``loop``'s scenario as a quadric form, and a cylinder's axis.

    The form ``(A, b, c)`` of ``r^T A r + 2 b^T r + c`` (``r`` in m), positive outside, comes
    from the plant model's own object surface at the loop's plant parameters: its implicit
    function, a polynomial of degree two in every object kind, expanded about the origin.
    The axis is a cylinder's axis direction, None for other kinds.
    """
    values = loop.model.parameter_set.as_dict(loop.p_plant)
    syms = {name: ca.SX.sym(name) for name in values}
    surface = object_surface(loop.scenario.values["object"]["kind"], syms.__getitem__,
                             DEFAULT_QUADRIC_SIGN)
    r = ca.SX.sym("r", 3)
    hess, grad = ca.hessian(surface.implicit(r), r)
    expand = ca.Function("expand", [r, *syms.values()],
                         [0.5 * hess, 0.5 * grad, surface.implicit(r)])
    a, b, c = (np.asarray(v, dtype=float) for v in expand(np.zeros(3), *values.values()))
    axis = None
    if isinstance(surface, Cylinder):
        axis = np.asarray(ca.Function("axis", [*syms.values()], [surface.axis])(
            *values.values()), dtype=float).ravel()
    return (a, b.ravel(), float(c.item())), axis


def _angle_deg(u, v) -> float:
    """Angle (degrees) between the lines along ``u`` and ``v``."""
    cos = abs(float(_unit(u) @ _unit(v)))
    return math.degrees(math.acos(min(cos, 1.0)))


class ExplorationStrategy:
    """The ``"fixed"`` strategy, and what every strategy does between chunks.

    Parameters
    ----------
    loop : Loop
        The built loop; reads ``control.strategy``, ``explore_span``, ``raster_spacing``.
    tracker : Reconstruction
        The run's estimators; the strategies read its primary one.

    Attributes
    ----------
    chunk_periods : int
        Control periods per chunk: :data:`~itsense_cosim.scenarios.stepping.CHUNK_PERIODS`
        for a planar finger, whose run is unchanged, :data:`STEER_PERIODS` for a spatial
        one (every strategy, so that each object needs one compiled chunk and the contact
        counts of the strategies compare).
    history : list of tuple
        ``(contacts, largest radius error (m), cylinder axis error (deg))`` at the end of each
        chunk of a spatial run; NaN while undetermined.
    """

    name = "fixed"

    def __init__(self, loop, tracker):
        v = loop.scenario.values["control"]
        self.span = v["explore_span"]
        self.spatial = not loop.model.chain.is_planar
        self.chunk_periods = STEER_PERIODS if self.spatial else CHUNK_PERIODS
        self.tracker = tracker
        ctrl = loop.blocks[2]
        names = [par.name for par in ctrl.parameters]
        offset = len(loop.p) - len(names)
        self._axis_rows = [offset + names.index(f"explore_axis_{a}") for a in "xyz"]
        self._axis0 = _unit(np.asarray(v["explore_axis"], dtype=float))
        where = {name: i for i, (name, _, _) in enumerate(loop.columns)}
        self._phase, self._valid = where["phase"], where["contact_valid"]
        self._target = [where[f"target_{a}"] for a in "xyz"]
        self._normal = [where[f"sensed_normal_{a}"] for a in "xyz"]
        self.truth, self.true_axis = true_surface(loop) if self.spatial else (None, None)
        self.origin = None
        self.contacts = 0
        self.history = []

    @property
    def estimator(self):
        """The tracker's estimator whose estimate the summary reports."""
        return self.tracker.estimators[self.tracker.primary]

    def steer(self, p: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The loop's parameter vector for the next chunk.

        Parameters
        ----------
        p : numpy.ndarray
            The parameter vector of the chunk just run.
        rows : numpy.ndarray
            Its recorded outputs, one row per control period, columns as ``loop.columns``;
            the tracker must already have been fed with them.

        Returns
        -------
        numpy.ndarray
            ``p`` itself when the axis stays, else a copy with the new axis.
        """
        if not self.spatial:
            return p
        valid = rows[:, self._valid] > 0.5
        self.contacts += int(np.count_nonzero(valid & (rows[:, self._phase] >= 1)))
        self.history.append((self.contacts, *self._errors()))
        exploring = rows[valid & (rows[:, self._phase] >= 2)]
        if not len(exploring):
            return p
        # Steer from the position loop's target: the tip trails it by the friction it
        # overcomes (millimetres), so a leg ends when the target, not the tip, reaches its end.
        point = exploring[-1, self._target]
        normal = -_unit(exploring[-_CONTACT_MEAN:, self._normal].mean(axis=0))  # object's
        if self.origin is None:
            self.origin = point
            self._start(point, normal)
        tangent = self.direction(point, normal)
        if tangent is None:
            return p
        tangent = _unit(tangent - (tangent @ normal) * normal)
        out = p.copy()
        # The controller moves along axis x n_tip with n_tip = -normal: axis = t x normal.
        out[self._axis_rows] = np.cross(tangent, normal)
        return out

    def _start(self, point, normal):
        """Called once, at the first explored contact."""

    def direction(self, point: np.ndarray, normal: np.ndarray):
        """The tangent direction to move along next, or None to keep the axis.

        Parameters
        ----------
        point : numpy.ndarray
            Latest contact point (m).
        normal : numpy.ndarray
            Outward normal of the object there.
        """
        return None

    def _estimate_at(self, point):
        """(radii, directions, normal, foot) of the current estimate near ``point``, or None."""
        if self.estimator.n_samples == 0:
            return None
        form = self.estimator.estimate().homogeneous()
        foot = project_on(form, point)
        if foot is None:
            return None
        return (*principal_frame(form, foot), foot)

    def _errors(self):
        """Largest principal radius error (m) and cylinder axis error (deg) now.

        NaN while the estimate gives none.
        """
        report = self._report()
        err = report.get("principal_radii_error_m", [math.nan])
        largest = max(err) if err and not any(math.isnan(e) for e in err) else math.nan
        return largest, report.get("cylinder_axis_error_deg", math.nan)

    def _report(self) -> dict:
        if self.estimator.n_samples == 0:
            return {}
        anchor = self.estimator.estimate().anchor
        true_foot = project_on(self.truth, anchor)
        if true_foot is None:
            return {}
        true_radii, _, _ = principal_frame(self.truth, true_foot)
        out = {"true_principal_radii_m": true_radii.tolist()}
        est = self._estimate_at(anchor)
        radii = est[0] if est is not None else np.full(2, math.nan)
        finite = np.isfinite(true_radii)
        out["principal_radii_error_m"] = np.abs(radii[finite] - true_radii[finite]).tolist()
        out["surface_kind"] = classify_radii(radii)
        if self.true_axis is not None:
            axis = est[1][:, 1] if est is not None else np.full(3, math.nan)
            out["cylinder_axis"] = axis.tolist()
            out["cylinder_axis_error_deg"] = (_angle_deg(axis, self.true_axis)
                                              if est is not None else math.nan)
        return out

    def contacts_to_reach(self, radius_error: float) -> float:
        """Valid contacts after which the radius error stays within ``radius_error`` (m).

        The error is the largest over the finite true principal radii (a cylinder's curved
        one), counted at chunk ends; it must stay within the bound to the end of the run.
        NaN if it never does.
        """
        return _reached(self.history, 1, radius_error)

    def summary(self) -> dict:
        """The 3-D entries of the run's summary (empty for a planar finger).

        ``exploration_strategy``; at the last contact point (where the estimate's
        ``principal_radii_m`` of the tracker's summary are), the true object's
        ``true_principal_radii_m`` and the errors ``principal_radii_error_m`` (finite true
        radii only, in the same order), ``surface_kind``
        (:func:`~itsense_cosim.geometry.quadric.classify_radii`) and ``quadric_kind`` (the
        whole estimate's classification); for a cylinder ``cylinder_axis`` and
        ``cylinder_axis_error_deg`` and the contacts to an axis error of 1 degree;
        ``contacts_to_1mm`` and ``contacts_to_0.5mm`` (:meth:`contacts_to_reach`).
        """
        if not self.spatial:
            return {}
        if not self.history or self.history[-1][0] != self.contacts:
            self.history.append((self.contacts, *self._errors()))
        out = {"exploration_strategy": self.name, **self._report()}
        try:
            out["quadric_kind"] = self.estimator.estimate().shape().kind
        except (ITSenseError, ArithmeticError, ValueError, np.linalg.LinAlgError):
            out["quadric_kind"] = "unknown"
        out["contacts_to_1mm"] = self.contacts_to_reach(1e-3)
        out["contacts_to_0.5mm"] = self.contacts_to_reach(5e-4)
        if self.true_axis is not None:
            out["contacts_to_axis_1deg"] = _reached(self.history, 2, 1.0)
        return out


def _reached(history, column, limit) -> float:
    """Contacts at the first record after which ``history[column]`` stays within ``limit``."""
    values = np.array([h[column] for h in history], dtype=float)
    good = np.isfinite(values) & (values <= limit)
    if not len(good) or not good[-1]:
        return math.nan
    bad = np.flatnonzero(~good)
    first = bad[-1] + 1 if bad.size else 0
    return float(history[first][0])


class RasterStrategy(ExplorationStrategy):
    """``"raster"``: a boustrophedon over a square patch (see the module docstring)."""

    name = "raster"

    def __init__(self, loop, tracker):
        super().__init__(loop, tracker)
        self._spacing = loop.scenario.values["control"]["raster_spacing"]

    def _start(self, point, normal):
        # The first leg follows the scenario's own direction of travel, axis x n_tip.
        self._e1 = _unit(np.cross(self._axis0, -normal))
        self._e2 = np.cross(normal, self._e1)
        self._sweep, self._row, self._step, self._shifting = 1.0, 0.0, 1.0, False

    def direction(self, point, normal):
        a, b = (point - self.origin) @ self._e1, (point - self.origin) @ self._e2
        if self._shifting:
            if (b - self._row) * self._step < 0:
                return self._step * self._e2
            self._shifting, self._sweep = False, -self._sweep
        if self._sweep * a >= 0.5 * self.span:
            if abs(self._row + self._step * self._spacing) > 0.5 * self.span + 1e-9:
                self._step = -self._step  # the last row: sweep the patch back the other way
            self._row += self._step * self._spacing
            self._shifting = True
            return self._step * self._e2
        # Along the leg, steer back to the row line over about _CORRECTION_LENGTH.
        return self._sweep * self._e1 + (self._row - b) / _CORRECTION_LENGTH * self._e2


class ActiveStrategy(RasterStrategy):
    """``"active"``: the raster, then the direction that most raises the excitation.

    The raster runs until the estimate is well conditioned; then every
    :data:`COMMIT_LENGTH` the strategy takes the direction whose predicted contacts most
    raise the excitation (see the module docstring).
    """

    name = "active"

    def __init__(self, loop, tracker):
        super().__init__(loop, tracker)
        self._chosen_at, self._chosen = None, None
        # The plan weighs the path ahead against the contacts so far on a least-squares fit
        # of its own, fed with the tracker's contacts at the spacing of its predictions: one
        # mean per LOOK_AHEAD / _PREDICTED of travel (about 100 contacts at 5 mm/s and
        # 1 kHz). Fed every contact, the few predicted ones would weigh nothing against
        # thousands.
        travel = loop.scenario.values["control"]["tangential_speed"] * loop.period
        per_mean = LOOK_AHEAD / _PREDICTED / max(travel, 1e-12) / tracker.average
        self._means = ContactMeans(3, max(1, round(per_mean)))
        self._planner = QuadricEstimator(3, "lsq", shape=tracker.shape)
        self._fed = 0

    def steer(self, p, rows):
        points, normals = self.tracker.contacts(self._fed)
        self._fed += len(points)
        points, normals, _ = self._means.add(points, normals, np.zeros(len(points)))
        self._planner.update_many(points, normals)
        return super().steer(p, rows)

    def direction(self, point, normal):
        if self._planner.excitation < WELL_CONDITIONED:
            # Predictions on an estimate the data do not determine score its artefacts, not
            # the path's information; the raster's moves determine it. What was chosen
            # before does not hold on after them.
            self._chosen_at = None
            return super().direction(point, normal)
        # Keep a direction for COMMIT_LENGTH: re-chosen every chunk, the target zigzags
        # and the tip, millimetres behind, barely moves.
        if self._chosen_at is not None and \
                np.linalg.norm(point - self._chosen_at) < COMMIT_LENGTH:
            return self._chosen
        self._chosen_at, self._chosen = point, self._choose(point, normal)
        return self._chosen

    def _choose(self, point, normal):
        form = self._planner.estimate().homogeneous()
        t1, t2 = _candidate_plane(normal).T
        angles = 2.0 * math.pi * np.arange(CANDIDATES) / CANDIDATES
        steps = LOOK_AHEAD * np.arange(1, _PREDICTED + 1) / _PREDICTED
        candidates = [t for t in (math.cos(angle) * t1 + math.sin(angle) * t2
                                  for angle in angles)
                      if np.linalg.norm(point + LOOK_AHEAD * t - self.origin) <= 0.5 * self.span]
        if not candidates:
            return self._back_inside(point)
        guesses = point + steps[None, :, None] * np.array(candidates)[:, None, :]
        # On the estimate when it is near (a prediction), else on the tangent plane.
        feet = project_on(form, guesses.reshape(-1, 3), max_move=LOOK_AHEAD).reshape(
            guesses.shape)
        best, best_score = None, -math.inf
        for t, guess, foot in zip(candidates, guesses, feet, strict=True):
            found = ~np.isnan(foot[:, 0])
            points = np.where(found[:, None], foot, guess)
            normals = [_unit(form[0] @ f + form[1]) if ok else normal
                       for f, ok in zip(foot, found, strict=True)]
            trial = copy.deepcopy(self._planner)
            trial.update_many(points, normals)
            score = trial.excitation
            if score > best_score:
                best, best_score = t, score
        return self._back_inside(point) if best is None else best

    def _back_inside(self, point):
        """The direction at the edge of the disc in every direction: back inside."""
        return self.origin - point


def check_motion(scenario, chain) -> None:
    """Raise ScenarioError if ``scenario`` asks ``control.motion = "roll"`` of a planar ``chain``.

    The planar finger's two joints, held on the object, have one motion left, which the
    roll and the slide both follow (the tip turns and slips in a ratio its kinematics
    fixes), so a roll is no other path.
    """
    if scenario.values["control"]["motion"] == "roll" and chain.is_planar:
        raise ScenarioError(f"{scenario.source}: control.motion: 'roll' needs the spatial "
                            "finger (finger.chain = 'spatial_three_joint'); a planar finger "
                            "in contact has one degree of freedom, so its roll is its slide, "
                            "use 'slide'")


_CLASSES = {"fixed": ExplorationStrategy, "raster": RasterStrategy, "active": ActiveStrategy}


def exploration_strategy(loop, tracker) -> ExplorationStrategy:
    """The strategy that ``control.strategy`` of ``loop``'s scenario selects.

    ``tracker`` is the run's :class:`~.reconstruction.Reconstruction`, which the strategy
    reads its contacts and estimate from.

    Raises
    ------
    ScenarioError
        For ``"raster"`` or ``"active"`` with a planar finger, which has one tangent direction.
    """
    name = loop.scenario.values["control"]["strategy"]
    if name != "fixed" and loop.model.chain.is_planar:
        raise ScenarioError(f"{loop.scenario.source}: control.strategy: {name!r} needs the "
                            "spatial finger (finger.chain = 'spatial_three_joint'); a planar "
                            "finger has one direction of travel, use 'fixed'")
    return _CLASSES[name](loop, tracker)
