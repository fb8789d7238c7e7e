"""Online surface reconstruction during a run: the valid IT contacts feed the estimators.

Each valid contact (contact centroid and the object's outward normal, the opposite of the
fingertip's) updates the online estimators in order. Their per-contact steps run inside the
compiled loop (:mod:`~itsense_cosim.scenarios.loop_estimators`); between chunks the runner
hands over the chunk's records and those steps' states, from which the estimators make
their records and solves (without the states, they fold the contacts themselves: the same
result to round-off). A planar exploration fits a conic in the plane
of motion, a spatial one the 10-parameter quadric. At the end the batch fits (least squares
and the geometric fit) are made on all contacts, the baselines the paper compares with.

The IT contacts carry the sensor's noise (about 0.07 mm and 0.5 degree per contact with a
Nano17), which biases the least-squares forms; ``estimator.average`` feeds the mean of runs
of consecutive contacts instead, dividing that bias. ``"bias_compensated"`` removes it and
needs no averaging: every contact is one update.
"""

import math

import numpy as np

from ..errors import ITSenseError, ScenarioError
from ..estimation import (
    METHODS,
    QuadricEstimator,
    equivalent_radii,
    fit_quadrics,
    recorded_radii_together,
    update_together,
)
from ..estimation.front_end import FrontEnd

__all__ = ["Reconstruction", "ContactMeans", "CONVERGED_WITHIN", "estimated_methods"]

CONVERGED_WITHIN = 1e-3
"""Radius error (m) under which the estimate counts as converged."""


def estimated_methods(scenario) -> tuple:
    """The online estimation methods a ``scenario`` runs.

    Returns
    -------
    tuple of str
        Its ``estimator.method`` alone, or every method of
        :data:`~itsense_cosim.estimation.methods.METHODS` with ``estimator.compare``.
    """
    est = scenario.values["estimator"]
    return METHODS if est["compare"] else (est["method"],)


class ContactMeans:
    """Consecutive contacts in runs of ``size``, each run replaced by its mean.

    A run is carried over from one call to the next. This is the estimators' averaging
    (:class:`~itsense_cosim.estimation.front_end.FrontEnd`) on contacts already taken.

    The algebraic fits' bias grows with the noise variance, which the mean of ``size`` white
    samples divides by ``size`` (``bias_compensated`` has none); and a mean stands for the
    contacts along its share of the path, as an exploration plan predicts them.

    Parameters
    ----------
    dim : int
        2 or 3.
    size : int
        Contacts per run, at least 1.
    """

    def __init__(self, dim: int, size: int):
        self.size = int(size)
        self._front = FrontEnd(dim, math.inf, self.size)

    def add(self, points, normals, times):
        """The runs completed by these contacts.

        Parameters
        ----------
        points, normals : numpy.ndarray
            Contact points (m) and outward normals, shapes ``(M, dim)``.
        times : numpy.ndarray
            Shape ``(M,)``: the time, or any label, of each contact.

        Returns
        -------
        points, normals, times : numpy.ndarray
            Per completed run, the mean point and normal and the label of its last
            contact, shapes ``(K, dim)``, ``(K, dim)`` and ``(K,)``.
        """
        points, normals = np.asarray(points, dtype=float), np.asarray(normals, dtype=float)
        ones = np.ones((len(points), 1))
        # Taken contacts of the object's normals: valid, pressing, the fingertip's normals.
        at, means, mean_normals, _ = self._front.feed(
            np.hstack([ones, ones, points, -normals, np.zeros((len(points), 1))]))
        return means, mean_normals, np.asarray(times)[at]


class Reconstruction:
    """The estimators of one run.

    Parameters
    ----------
    scenario : Scenario
        Reads ``[estimator]`` (method, shape, compare, record_every, average,
        penetration_correction) and the true object.
    dim : int
        2 for a planar exploration (a conic in the plane of motion), 3 for a spatial one.
    contact_stiffness : float, optional
        The fingertip pad's Hunt-Crossley stiffness (N/m^1.5) for
        ``estimator.penetration_correction``; the loop's plant value by :meth:`for_loop`.
    """

    def __init__(self, scenario, dim: int = 2, contact_stiffness: float | None = None):
        est = scenario.values["estimator"]
        if est["penetration_correction"] and not (contact_stiffness or 0) > 0:
            raise ScenarioError(f"{scenario.source}: estimator.penetration_correction needs "
                                f"the contact stiffness (N/m^1.5), got {contact_stiffness!r}")
        self.contact_stiffness = contact_stiffness if est["penetration_correction"] else None
        self.dim = dim
        self._axes = ("x", "y", "z")[:dim]
        self.primary = est["method"]
        self.methods = estimated_methods(scenario)
        self.shape = est["shape"]
        self.record_every = est["record_every"]
        self.average = est["average"]
        self.estimators = {m: QuadricEstimator(dim=dim, method=m, shape=self.shape)
                           for m in self.methods}
        obj = scenario.values["object"]
        self.true_radius = obj.get("radius") if obj["kind"] in ("cylinder", "sphere") else None
        self._fitted = np.empty((0, 2, dim))  # points and normals as fitted; capacity doubles
        self._count = 0
        self.front = FrontEnd(dim, self.record_every, self.average, self.contact_stiffness)
        self._records = []
        self._index = None

    @classmethod
    def for_loop(cls, loop) -> "Reconstruction":
        """The estimators of a built ``loop``'s scenario, with the plant's contact stiffness.

        The stiffness (N/m^1.5) is taken as the estimators know it: the plant's value times
        one plus ``model_error.contact_stiffness``; the dimension is 2 for a planar finger.

        Returns
        -------
        Reconstruction
            The run's estimators, not yet fed.

        Raises
        ------
        ScenarioError
            If ``estimator.penetration_correction`` is set and the modelled stiffness is not
            positive.
        """
        values = loop.model.parameter_set.as_dict(loop.p_plant)
        error = loop.scenario.values["model_error"]["contact_stiffness"]
        return cls(loop.scenario, dim=2 if loop.model.chain.is_planar else 3,
                   contact_stiffness=values["contact_stiffness"] * (1.0 + error))

    def _columns(self, columns):
        """Where the rows hold the front end's signals
        (:meth:`~itsense_cosim.estimation.front_end.FrontEnd.feed`): validity, phase,
        contact point, normal and normal force."""
        if self._index is None:
            where = {name: i for i, (name, _, _) in enumerate(columns)}
            # Without the correction the force is not read: any column will do.
            force = (where["sensed_normal_force"] if self.contact_stiffness is not None
                     else where["phase"])
            self._index = [where["contact_valid"], where["phase"],
                           *(where[f"sensed_{kind}_{a}"] for kind in ("contact_point", "normal")
                             for a in self._axes), force]
        return self._index

    @property
    def fed(self) -> int:
        """Updates given to the estimators so far."""
        return self._count

    def update(self, rows: np.ndarray, columns, times: np.ndarray, states=None) -> None:
        """Feed the contacts of a chunk of control periods to the estimators.

        The rows go through the estimators' front end
        (:class:`~itsense_cosim.estimation.front_end.FrontEnd`: valid and pressing,
        corrected, each run of ``estimator.average`` consecutive ones as their mean), in
        order, to the estimators (:func:`~itsense_cosim.estimation.update_together`),
        which record the estimate every ``estimator.record_every`` updates.

        Parameters
        ----------
        rows : numpy.ndarray
            One row per control period, in the columns ``columns``.
        columns : sequence of (str, int, str)
            The rows' columns (name first), with ``contact_valid``, ``phase``,
            ``sensed_contact_point_*``, ``sensed_normal_*`` and ``sensed_normal_force``.
        times : numpy.ndarray
            The periods' times (s), ``(periods,)``.
        states : numpy.ndarray, optional
            The methods' step states after each of the periods, one after the other in the
            order of the methods (shape ``(periods, total size)``), computed in the compiled
            loop from :meth:`~itsense_cosim.scenarios.loop_estimators.EstimatorStage.seed`;
            the estimators then read them at their contacts instead of folding the
            contacts themselves.
        """
        at, points, normals, cuts, checked = self.front.feed_checked(
            rows[:, self._columns(columns)])
        if not len(points):
            return
        ends = times[at]
        done = self._count
        if states is not None:
            # Each reads its few rows itself (those of the cuts and the last contact).
            cut = np.cumsum([0, *(est.fold_size for est in self.estimators.values())])
            states = [states[:, a:b] for a, b in zip(cut[:-1], cut[1:], strict=True)]
        update_together(self.estimators.values(), points, normals, record_at=cuts,
                        states=states, rows=None if states is None else at, checked=checked)
        self._records.extend((done + stop, ends[stop - 1]) for stop in cuts)
        self._count += len(points)
        if self._count > len(self._fitted):
            grown = np.empty((max(self._count, 2 * len(self._fitted)), 2, self.dim))
            grown[:done] = self._fitted[:done]
            self._fitted = grown
        self._fitted[done:self._count] = np.stack([points, normals], axis=1)

    def contacts(self, start: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """The contacts the estimators have been given from update ``start`` on.

        They are the contacts as fitted: corrected and averaged.

        Returns
        -------
        points, normals : numpy.ndarray
            Contact points (m) and the object's outward unit normals, shapes ``(M, dim)``.
        """
        fitted = self._fitted[:self._count][start:]
        return fitted[:, 0].copy(), fitted[:, 1].copy()

    def history_columns(self) -> dict:
        """:meth:`history`'s columns by name as numpy arrays, made without pandas.

        Returns
        -------
        dict
            ``step``, ``time`` (s), ``method`` and ``radius`` (m); empty arrays without
            records.
        """
        if not self._records:
            return {"step": np.empty(0, dtype=np.int64), "time": np.empty(0),
                    "method": np.empty(0, dtype=object), "radius": np.empty(0)}
        radii = np.stack(recorded_radii_together(self.estimators.values()), axis=-1)
        steps, times = zip(*self._records, strict=True)
        methods = len(self.estimators)
        return {"step": np.repeat(np.array(steps, dtype=np.int64), methods),
                "time": np.repeat(np.array(times, dtype=float), methods),
                "method": np.tile(np.array(list(self.estimators), dtype=object), len(steps)),
                "radius": radii.ravel()}

    def history(self):
        """Estimated radius (m) against exploration step for each method, as a table.

        Returns
        -------
        pandas.DataFrame
            Columns ``step`` (contacts fed), ``time`` (s), ``method`` and ``radius`` (m); one
            row per record and method, the methods of a record together.
        """
        import pandas as pd  # here: a run saves its estimates from history_columns() alone

        columns = self.history_columns()
        # An empty history untyped, as it has always been.
        return pd.DataFrame(columns if self._records else None, columns=list(columns))

    def summary(self) -> dict:
        """The reconstruction's scalar results, for the run's summary.

        Returns
        -------
        dict
            ``estimated_radius_m`` of the scenario's method and, for a cylinder or a sphere,
            ``radius_error_m`` (m) and ``time_to_converge_1mm_s``, the time (s) after which
            the error stays within :data:`CONVERGED_WITHIN`; every method's and batch fit's
            radius (``radius_by_method_m``) and error; ``principal_radii_m`` in 3-D; the
            method, shape and contact counts.
        """
        out = {"estimator_method": self.primary, "estimator_shape": self.shape,
               "contacts_used": self._count, "contacts_averaged": self.average,
               "true_radius_m": self.true_radius}
        radii = self._radii()
        out["estimated_radius_m"] = radii.get(self.primary, math.nan)
        if self.dim == 3:
            out["principal_radii_m"] = _principal_radii(self.estimators[self.primary])
        out["radius_by_method_m"] = radii
        if self.true_radius is not None:
            out["radius_error_m"] = abs(out["estimated_radius_m"] - self.true_radius)
            out["radius_error_by_method_m"] = {m: abs(r - self.true_radius)
                                               for m, r in radii.items()}
            out["time_to_converge_1mm_s"] = self._converged_time()
        return out

    def _radii(self) -> dict:
        """Every method's and batch fit's radius (m) at the latest point, NaN while
        undetermined, read in one pass (:func:`~itsense_cosim.estimation.equivalent_radii`)."""
        estimates, names = {}, list(self.estimators)
        for method, estimator in self.estimators.items():
            try:
                estimates[method] = estimator.estimate()
            except (ITSenseError, ArithmeticError, ValueError, np.linalg.LinAlgError):
                continue  # no measurement yet: no radius
        if self._count >= 3:
            for method, fit in fit_quadrics(*self.contacts(), ("lsq", "geometric"),
                                            shape=self.shape).items():
                estimates[f"batch_{method}"] = fit
                names.append(f"batch_{method}")
        radii = dict.fromkeys(names, math.nan)
        radii.update(zip(estimates, equivalent_radii(estimates.values()).tolist(), strict=True))
        return radii

    def estimated_form(self):
        """The scenario's method's surface ``(A, b, c)`` (r in m, base frame), or None.

        None while the data do not determine it."""
        estimator = self.estimators[self.primary]
        if not estimator.determined:
            return None
        return estimator.estimate().homogeneous()

    def _converged_time(self):
        # The scenario's method's records alone: a run that saves its history reads the
        # others' then (the ones read are kept), and one that does not never pays for them.
        radius = self.estimators[self.primary].recorded_radii()
        if not radius.size:
            return math.nan
        bad = ~(np.abs(radius - self.true_radius) <= CONVERGED_WITHIN)  # NaN counts as bad
        if bad[-1]:
            return math.nan
        last_bad = np.flatnonzero(bad)
        first_good = last_bad[-1] + 1 if last_bad.size else 0
        return float(self._records[first_good][1])


def _principal_radii(estimate) -> list:
    """The two principal radii (m) of a surface estimate at the latest point (NaN while
    undetermined; inf along a flat direction)."""
    try:
        return [float(r) for r in estimate.principal_radii()]
    except (ITSenseError, ArithmeticError, ValueError, np.linalg.LinAlgError):
        return [math.nan, math.nan]
