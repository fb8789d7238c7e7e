"""The estimators' front end: what becomes of an IT contact before a method's step sees it.

One rule, written once as CasADi Functions that the compiled loop inlines every period
(:mod:`~itsense_cosim.scenarios.loop_estimators`) and that the numpy paths call compiled
(:class:`FrontEnd`, the checks of :func:`~.inputs.check_batch`):

- a period's contact is taken when it is valid and the finger presses (phase 1 or later);
- it is moved out along the object's normal by the pad's static Hunt-Crossley depth
  ``(f_n / k)^(2/3)``, where IT sensing locates it on the undeformed fingertip (optional);
- runs of ``average`` consecutive contacts are replaced by their mean, which divides the
  noise's bias of the algebraic fits;
- a contact with a non-finite entry or a normal without direction (norm below ``1e-12``) is
  not used; the others get a unit normal and its tangent basis (:func:`contact_check`);
- a record is due after every ``record_every`` contacts handed on, and a run of summed
  contacts starts at the first candidate after it.
"""

import functools

import casadi as ca
import numpy as np

from ..compiled.folds import compiled_fold, fold_states

__all__ = ["MIN_NORMAL", "FrontEnd", "checked_contacts", "contact_check", "contact_front_end",
           "front_size", "tangents"]

MIN_NORMAL = 1e-12
"""Norm under which a normal has no direction."""


def front_size(dim: int) -> int:
    """Size of the front end's state in ``dim`` dimensions (2 or 3).

    The state holds the open run's sums of points and normals, its length, the contacts
    handed on since the last record, and whether the next candidate starts a run of sums.
    """
    return 2 * dim + 3


def tangents(unit, dim: int):
    """The tangent basis of a unit normal, row after row: ``dim * (dim - 1)`` entries.

    In 2-D the normal turned by a quarter; in 3-D the first tangent is the normal crossed
    with the axis least aligned with it (the first of the smallest entries), the second
    the normal crossed with the first.

    Parameters
    ----------
    unit : casadi.SX or casadi.MX
        Unit normal, ``dim`` entries.
    dim : int
        2 or 3.

    Returns
    -------
    casadi.SX or casadi.MX
        The tangents as the columns of a ``(dim, dim - 1)`` matrix, stored row after row.
    """
    if dim == 2:
        return ca.vertcat(-unit[1], unit[0])

    def cross(a, b):
        return ca.vertcat(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                          a[0] * b[1] - a[1] * b[0])

    size = [ca.fabs(unit[i]) for i in range(3)]
    first = ca.logic_and(size[0] <= size[1], size[0] <= size[2])
    second = ca.logic_and(ca.logic_not(first), size[1] <= size[2])
    axis = [ca.DM(np.eye(3)[:, k]) for k in range(3)]
    t1 = ca.if_else(first, cross(unit, axis[0]),
                    ca.if_else(second, cross(unit, axis[1]), cross(unit, axis[2])))
    t1 = t1 / ca.sqrt(t1[0] * t1[0] + t1[1] * t1[1] + t1[2] * t1[2])
    t2 = cross(unit, t1)
    return ca.vertcat(*(ca.vertcat(t1[i], t2[i]) for i in range(3)))


@functools.cache
def contact_check(dim: int) -> ca.Function:
    """The checks of one measurement, its unit normal and tangent basis.

    Parameters
    ----------
    dim : int
        2 or 3.

    Returns
    -------
    casadi.Function
        Inputs the point (m) and the outward normal, ``dim`` entries each. Outputs
        ``checked``, the point (zeros unless both checks pass), the unit normal (the first
        axis unless they pass), its tangent basis (:func:`tangents`), and two flags: every
        entry of point and normal is finite; the normal's norm is at least
        :data:`MIN_NORMAL`.
    """
    point, normal = ca.SX.sym("point", dim), ca.SX.sym("normal", dim)
    entries = ca.vertcat(point, normal)
    finite = functools.reduce(ca.logic_and, (ca.fabs(entries[i]) < ca.inf for i in range(2 * dim)))
    size = ca.sqrt(sum((normal[i] * normal[i] for i in range(1, dim)), normal[0] * normal[0]))
    directed = size >= MIN_NORMAL
    ok = ca.logic_and(finite, directed)
    unit = ca.if_else(ok, normal / size, ca.DM.eye(dim)[:, 0])
    return ca.Function(f"contact_check_{dim}d", [point, normal],
                       [ca.if_else(ok, point, ca.DM.zeros(dim)), unit, tangents(unit, dim),
                        finite, directed],
                       ["point", "normal"], ["checked", "unit", "tangents", "finite", "directed"])


_INPUTS = ("contact_valid", "phase", "contact_point", "normal", "normal_force")
"""The front end's inputs after its state, one period's signals of the controller."""

_OUTPUTS = ("s_next", "mean_point", "mean_normal", "given", "record", "contact", "start",
            "candidate")


@functools.cache
def contact_front_end(dim: int, corrected: bool) -> ca.Function:
    """One period's contact through the front end (the module's rules).

    Parameters
    ----------
    dim : int
        2 or 3.
    corrected : bool
        Whether the contact is moved out by the pad's penetration.

    Returns
    -------
    casadi.Function
        Inputs: the state ``s`` (:func:`front_size`); ``contact_valid`` and ``phase`` (the
        controller's); ``contact_point`` (m) and ``normal`` (the fingertip's, whose
        opposite is the object's), ``dim`` entries; ``normal_force`` (N); the constants
        ``c``: ``record_every``, ``average`` and, when ``corrected``, the pad's stiffness
        (N/m^1.5). Outputs: ``s_next``; the contact handed on, ``mean_point`` (m) and
        ``mean_normal`` (the object's, not yet unit; zeros unless ``given``); ``given``,
        whether a contact (the mean of a run) is handed on; ``record``, whether a record is
        due after it; ``contact``, the candidate's point, unit normal and tangents
        (:func:`contact_check`); ``start``, whether it starts a run of sums; and
        ``candidate``, whether it passed the checks.
    """
    s = ca.SX.sym("s", front_size(dim))
    signals = [ca.SX.sym(name, size) for name, size in
               zip(_INPUTS, (1, 1, dim, dim, 1), strict=True)]
    valid, phase, point, sensed, force = signals
    c = ca.SX.sym("c", 2 + corrected)
    record_every, average = c[0], c[1]
    fed = ca.logic_and(valid > 0.5, phase >= 1)
    normal = -sensed
    if corrected:
        depth = ca.fmax(force, 0.0) / c[2]
        point = point + depth ** (2.0 / 3.0) * normal
    # A period without a contact leaves every sum as it is, and its values may be anything.
    entry = ca.if_else(fed, ca.vertcat(point, normal), ca.DM.zeros(2 * dim))
    sums, count = s[:2 * dim] + entry, s[2 * dim] + fed
    given = ca.logic_and(fed, count == average)
    mean = ca.if_else(given, sums / average, ca.DM.zeros(2 * dim))
    checked, unit, basis, finite, directed = contact_check(dim)(mean[:dim], mean[dim:])
    candidate = ca.logic_and(given, ca.logic_and(finite, directed))
    handed, starts = s[2 * dim + 1], s[2 * dim + 2]
    counted = handed + given
    record = counted == record_every
    s_next = ca.vertcat(
        ca.if_else(given, ca.DM.zeros(2 * dim), ca.if_else(fed, sums, s[:2 * dim])),
        ca.if_else(given, 0.0, count), ca.if_else(record, 0.0, counted),
        ca.if_else(record, 1.0, ca.if_else(candidate, 0.0, starts)))
    outputs = [s_next, mean[:dim], mean[dim:], given, record,
               ca.vertcat(checked, unit, basis), ca.logic_and(candidate, starts > 0.5),
               candidate]
    return ca.Function(f"front_end_{dim}d{'_corrected' * corrected}", [s, *signals, c],
                       outputs, ["s", *_INPUTS, "c"], list(_OUTPUTS))


def _read_size(dim: int) -> int:
    """Entries of a period that the numpy path reads: ``mean_point``, ``mean_normal``,
    ``given``, ``record``, ``contact`` (point, unit normal, tangents) and ``candidate``."""
    return 2 * dim + 2 + 2 * dim + dim * (dim - 1) + 1


@functools.cache
def _front_fold(dim: int, corrected: bool):
    """:func:`contact_front_end` folded over periods and compiled, its state extended by
    what the numpy path reads of a period (:func:`_read_size`)."""
    front = contact_front_end(dim, corrected)
    size = front_size(dim)
    state = ca.SX.sym("state", size + _read_size(dim))
    signals = ca.SX.sym("signals", 2 * dim + 3)
    c = ca.SX.sym("c", front.numel_in(len(_INPUTS) + 1))
    parts = ca.vertsplit(signals, np.cumsum([0, 1, 1, dim, dim, 1]).tolist())
    out = front(state[:size], *parts, c)
    step = ca.Function(f"{front.name()}_step", [state, signals, c],
                       [ca.vertcat(*out[:6], out[7])])
    return compiled_fold(step, 1)


class FrontEnd:
    """The front end of a stream of control periods, with its state between chunks.

    Parameters
    ----------
    dim : int
        2 or 3.
    record_every : float
        Contacts handed on between records (``inf``: no records).
    average : int
        Consecutive contacts averaged into one.
    stiffness : float, optional
        The pad's Hunt-Crossley stiffness (N/m^1.5) by which contacts are moved out; None
        for no correction.
    """

    def __init__(self, dim: int, record_every: float, average: int,
                 stiffness: float | None = None):
        self.dim, self.corrected = dim, stiffness is not None
        self.constants = np.array([record_every, average, *([stiffness] if self.corrected
                                                            else [])], dtype=float)
        self._state = np.zeros(front_size(dim))

    @property
    def state(self) -> np.ndarray:
        """The state the next chunk starts from, ``(2 dim + 3,)``.

        Every chunk starts a run of sums at its first candidate, as the estimators sum the
        contacts of one update on their own.
        """
        state = self._state.copy()
        state[-1] = 1.0
        return state

    def feed(self, signals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
        """Pass a chunk of periods through the front end.

        Parameters
        ----------
        signals : numpy.ndarray
            Shape ``(N, 2 dim + 3)``, one period a row: ``contact_valid``, ``phase``, the
            contact point (m), the fingertip's normal and the normal force (N; any value
            without correction).

        Returns
        -------
        at : numpy.ndarray of int
            The periods whose contact is handed on, ``(M,)``.
        points, normals : numpy.ndarray
            Those contacts (m) and the object's normals there (not yet unit), ``(M, dim)``.
        cuts : list of int
            Positions from 1 to ``M`` after which a record is due.
        """
        return self.feed_checked(signals)[:4]

    def feed_checked(self, signals: np.ndarray) -> tuple:
        """:meth:`feed`, with the checks of the contacts handed on, made in the same pass.

        Parameters
        ----------
        signals : numpy.ndarray
            As :meth:`feed`.

        Returns
        -------
        at, points, normals, cuts
            As :meth:`feed`.
        checked : tuple of numpy.ndarray or None
            The contacts' unit normals and tangent bases (:func:`contact_check`), shapes
            ``(M, dim)`` and ``(M, dim * (dim - 1))``, for
            :func:`~.online.update_together`; None when some contact fails the checks.
        """
        dim, size = self.dim, front_size(self.dim)
        start = np.zeros(size + _read_size(dim))
        start[:size] = self.state
        states = fold_states(_front_fold(dim, self.corrected), start,
                             np.asarray(signals, dtype=float), self.constants)[:, 1:]
        self._state = states[:size, -1].copy() if states.shape[1] else self._state
        at = np.flatnonzero(states[size + 2 * dim] > 0.5)
        read = states[size:, at].T
        given, contact = read[:, :2 * dim], read[:, 2 * dim + 2:-1]
        record = np.flatnonzero(read[:, 2 * dim + 1] > 0.5)
        checked = ((contact[:, dim:2 * dim].copy(), contact[:, 2 * dim:].copy())
                   if np.all(read[:, -1] > 0.5) else None)
        return (at, given[:, :dim].copy(), given[:, dim:].copy(), (record + 1).tolist(),
                checked)


@functools.cache
def _check_fold(dim: int):
    """:func:`contact_check` over a stack of measurements, compiled: a fold whose state is
    the last measurement's outputs."""
    check = contact_check(dim)
    width = 2 * dim + dim * (dim - 1) + 2
    state, given = ca.SX.sym("state", width), ca.SX.sym("given", 2 * dim)
    step = ca.Function(f"{check.name()}_step", [state, given],
                       [ca.vertcat(*check(given[:dim], given[dim:]))])
    return compiled_fold(step, 1)


def checked_contacts(points: np.ndarray, normals: np.ndarray) -> tuple:
    """:func:`contact_check` of each of a stack of measurements.

    Parameters
    ----------
    points, normals : numpy.ndarray
        Points (m) and outward normals, shapes ``(N, dim)``.

    Returns
    -------
    points, units : numpy.ndarray
        Shapes ``(N, dim)``: the points (zeros where a check fails) and unit normals.
    bases : numpy.ndarray
        Shape ``(N, dim * (dim - 1))``: the tangent bases, row after row.
    finite, directed : numpy.ndarray of bool
        Shapes ``(N,)``: the two checks.
    """
    count, dim = points.shape
    if dim == 2:
        return _checked_planar(points, normals)
    width = 2 * dim + dim * (dim - 1) + 2
    out = fold_states(_check_fold(dim), np.zeros(width), np.hstack([points, normals]),
                      np.zeros(0))[:, 1:]
    cut = np.cumsum([0, dim, dim, dim * (dim - 1)])
    return (out[cut[0]:cut[1]].T, out[cut[1]:cut[2]].T, out[cut[2]:cut[3]].T,
            out[-2] > 0.5, out[-1] > 0.5)


def _checked_planar(points: np.ndarray, normals: np.ndarray) -> tuple:
    """:func:`checked_contacts` in 2-D, in numpy: the same operations as the compiled check.

    Its basis is the normal turned by a quarter, elementwise arithmetic that numpy computes
    as the compiled C does (no contraction on x86-64), column by column (a reduction along
    rows of two costs more than the arithmetic). The unit normal's first entry is CasADi's
    ``if_else`` of a nonzero default, a sum that turns ``-0.0`` into ``0.0``."""
    n0, n1 = normals[:, 0], normals[:, 1]
    with np.errstate(all="ignore"):  # a failed check's NaN or zero size is not used
        size = np.sqrt(n0 * n0 + n1 * n1)
        units = normals / size[:, None]
        directed = size >= MIN_NORMAL
    finite = (np.isfinite(points[:, 0]) & np.isfinite(points[:, 1]) & np.isfinite(n0)
              & np.isfinite(n1))
    units[:, 0] += 0.0
    points = points.copy()
    failed = ~(finite & directed)
    if failed.any():
        units[failed], points[failed] = (1.0, 0.0), 0.0
    bases = np.empty_like(units)
    bases[:, 0], bases[:, 1] = -units[:, 1], units[:, 0]
    return points, units, bases, finite, directed
