"""A contact's rows, their running sums and its method's step, as one compiled CasADi step.

The step is folded over the contacts of a batch.

Each measurement, a contact point ``c`` and the outward unit normal ``n`` there, gives the
point row of eq. 7 and the tangent rows weighted as :mod:`~.methods` says. The spacing rule,
the rows, their sums and the step are one symbolic function (:func:`contact_step`), which
the estimator folds over a batch's contacts in compiled code and the compiled loop calls
every period (:mod:`~itsense_cosim.scenarios.loop_estimators`).
"""

import functools
from typing import NamedTuple

import casadi as ca
import numpy as np

from ..compiled.folds import blank_blocks, compiled_fold
from ._layout import Layout
from .methods import METHOD_TABLE
from .steps import step_function

__all__ = ["Batch", "contact_fold", "contact_step", "sum_plan"]


@functools.cache
def sum_plan(p: int, noise: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """How the running sums of ``p`` parameters are built.

    Made once per ``(p, noise)``: every estimator of a run shares the (read-only) arrays.

    Each sum is the sum, over the rows of the contacts, of the product of two entries of a
    row extended to ``[w, a, 1, g]``, with ``w`` the weighted row, ``a = n^T J(u)`` and 1
    in a contact's first row (0 in the others), and ``g`` the row of ``J_Q(n)`` (see
    :class:`~._bias.NoiseTerms`) when there is ``noise``.

    Returns
    -------
    first, second : numpy.ndarray of int
        The two entries of each sum: the upper triangle of ``sum w w^T`` (the information
        matrix); with noise that of ``sum a a^T`` and ``sum g g^T``; then ``sum a`` and
        ``sum w`` (the right-hand side without its weight).
    full : numpy.ndarray of int, shape ``(1 or 3, p, p)``
        Where each element of the symmetric matrices lies among the sums.
    """
    upper = np.triu_indices(p)
    size = len(upper[0])
    index = np.empty((p, p), dtype=int)
    index[upper] = index[upper[::-1]] = np.arange(size)
    one = 2 * p
    groups = [(0, 0)] + ([(p, p), (one + 1, one + 1)] if noise else [])
    first = [offset + upper[0] for offset, _ in groups] + [p + np.arange(p), np.arange(p)]
    second = ([offset + upper[1] for _, offset in groups] + [np.full(p, one)] * 2)
    full = np.array([k * size + index for k in range(len(groups))])
    plan = np.concatenate(first), np.concatenate(second), full
    for array in plan:
        array.flags.writeable = False
    return plan


@functools.cache
def contact_fold(dim: int, shape: str, method: str):
    """:func:`contact_step` folded over blocks of candidates and compiled
    (:func:`~itsense_cosim.compiled.folds.compiled_fold`)."""
    return compiled_fold(contact_step(dim, shape, method), 1)


def _block_width(dim: int) -> int:
    """Entries of a candidate's block: point, normal, tangent basis and three flags."""
    return 2 * dim + dim * (dim - 1) + 3


@functools.cache
def contact_step(dim: int, shape: str, method: str) -> ca.Function:
    """The spacing rule, a contact's rows, their run sums and the step of ``method``, for
    one candidate: ``(state, block, *constants) -> state``.

    A block is a candidate: its point (m) and unit normal, its tangent basis (``dim - 1``
    columns, row after row), and three flags: it starts a run of contacts summed on their
    own, it is stepped, it is a candidate (0 for the padding). The state is the last point
    kept, whether the candidate was (farther than ``min_spacing`` from the last point kept
    before it: the spacing rule, sequential by nature; a resting finger gives thousands of
    candidates in a row), the run's sums of :func:`sum_plan` (each added to in order,
    contact after contact and row after row), then the stepped parameters and covariance
    (:meth:`~.methods.Method.stepped_size`). The constants are the estimation frame's
    centre (m) and scale (m), the weights of the point and tangent rows,
    ``min_spacing**2`` (m^2), then the step's targets and options
    (:func:`~.steps.step_function`).

    The rows are those of :mod:`~.methods`; ``J(u)`` is linear in ``u``, taken from the
    layout at the origin and the axes. For the paper's method they are eq. 9's ``W``: the
    point row ``phi(u)`` states eq. 7 (the centroid lies on the quadric), the rows
    ``[J(u), n]`` eq. 8 (the gradient is parallel to the sensed normal, ``k`` the last
    parameter).
    """
    layout, spec = Layout(dim, shape), METHOD_TABLE[method]
    p, noise = layout.n_params, spec.compensated
    first, second, _ = sum_plan(p, noise)
    origin = layout.gradient_map(np.zeros(dim))
    base = ca.sparsify(ca.DM(origin))
    axes = [ca.sparsify(ca.DM(layout.gradient_map(axis) - origin)) for axis in np.eye(dim)]

    def linear(v):
        """``J(v) - J(0)``, sparse: its structural zeros cost no operations."""
        return sum((v[i] * axes[i] for i in range(1, dim)), v[0] * axes[0])

    state = ca.SX.sym("state", dim + 1 + len(first))
    last, sums = state[:dim], state[dim + 1:]
    contact = ca.SX.sym("contact", _block_width(dim))
    point, normal = contact[:dim], contact[dim:2 * dim]
    tangents = ca.reshape(contact[2 * dim:-3], dim - 1, dim).T
    start, stepped, candidate = contact[-3], contact[-2], contact[-1]
    center, scale = ca.SX.sym("center", dim), ca.SX.sym("scale")
    w_point, w_normal, near = ca.SX.sym("w_point"), ca.SX.sym("w_normal"), ca.SX.sym("near")
    keep = ca.logic_and(candidate > 0, ca.sumsqr(point - last) > near)
    u = (point - center) / scale
    jac = base + linear(u)
    phi = ca.mtimes(u.T, jac) + ca.mtimes(u.T, base)  # u^T Q u + 2 p^T u, p^T u = u^T J(0)
    rows = ca.vertcat(w_point * phi, w_normal * ca.mtimes(tangents.T, jac))
    # The entries the sums multiply, zero for a contact not kept (times 1 or 0 exactly).
    along, gram = keep * ca.mtimes(normal.T, jac), keep * linear(normal) if noise else None
    run = ca.if_else(start > 0, ca.DM.zeros(len(first)), sums)
    for k in range(dim):
        head = [along, keep] if k == 0 else [ca.DM.zeros(1, p), ca.DM.zeros(1, 1)]
        extended = ca.horzcat(keep * rows[k, :], *head, *([gram[k, :]] if noise else [])).T
        run = run + extended[first.tolist()] * extended[second.tolist()]
    outputs, constants = [ca.if_else(keep, point, last), keep, run], []
    if spec.step is not None:
        block = ca.vertcat(ca.horzcat(phi, 0), ca.horzcat(jac, normal)) if spec.with_k else rows
        step = step_function(spec.step, *block.shape)
        inner = ca.SX.sym("stepped", step.numel_in(0))
        constants = [ca.SX.sym(step.name_in(i), step.sparsity_in(i))
                     for i in range(3, step.n_in())]
        state = ca.vertcat(state, inner)
        outputs.append(step(inner, ca.vec(block.T), keep * stepped, *constants))
    return ca.Function(f"contacts_{method}_{dim}d_{shape}",
                       [state, contact, center, scale, w_point, w_normal, near, *constants],
                       [ca.vertcat(*outputs)])


def _blocks(c, n, bases, starts):
    """The blocks of :func:`contact_fold` of candidates ``c``, unit normals ``n`` and their
    tangent bases ``bases`` (row after row), the runs of contacts starting at positions
    ``starts``, stepped from the first on; with the padding after them
    (:func:`~itsense_cosim.compiled.folds.blank_blocks`)."""
    count, dim = c.shape
    blocks = blank_blocks(count, _block_width(dim))
    blocks[:count, :dim], blocks[:count, dim:2 * dim] = c, n
    blocks[:count, 2 * dim:-3] = bases
    blocks[:count, -2:] = 1.0
    blocks[starts, -3] = 1.0
    return blocks


class Picks(NamedTuple):
    """Indices of a batch's runs and cuts (:meth:`Batch.picks`), the same for every
    estimator."""

    ends: np.ndarray
    """Where each run of summed contacts ends (:attr:`Batch.ends`)."""
    end_rows: np.ndarray
    """The row of the states after each run's last candidate."""
    cuts: np.ndarray
    """The cuts."""
    cut_rows: np.ndarray
    """The row of the states after the candidate before each cut (the first for a cut at
    0, which does not read it)."""
    before: np.ndarray
    """The candidate before each cut (0 for a cut at 0)."""
    after_start: np.ndarray
    """Whether each cut follows a candidate."""
    at_start: int
    """How many cuts are at 0."""
    run_of_cut: np.ndarray
    """Per cut, the count of runs that end at or before it."""


class Batch:
    """Candidates of a checked batch, as the estimator takes them.

    Parameters
    ----------
    points, normals : numpy.ndarray
        Candidate points (m) and unit normals, shapes ``(N, dim)``.
    bases : numpy.ndarray
        Their tangent bases, row after row, shape ``(N, dim * (dim - 1))``
        (:func:`~.front_end.contact_check`).
    cuts : list of int
        Positions after which the estimate is recorded, ascending.

    Attributes
    ----------
    ends : list of int
        Where each run of summed contacts ends, built once for every estimator given the
        batch, as are the fold's ``blocks``.
    """

    def __init__(self, points, normals, bases, cuts):
        self.points, self.normals, self.bases, self.cuts = points, normals, bases, cuts
        count = len(points)
        self.ends = sorted({cut for cut in cuts if 0 < cut < count} | {count})
        self._picks = None

    def picks(self, rows: np.ndarray) -> "Picks":
        """Where the states after the candidates, at ``rows`` (one per candidate), are read.

        The estimators given one array of rows share them: computed for the last array
        asked about (the same object), they are not computed again."""
        if self._picks is None or self._picks[0] is not rows:
            ends, cuts = np.asarray(self.ends), np.asarray(self.cuts, dtype=int)
            before = np.maximum(cuts, 1) - 1
            self._picks = rows, Picks(ends, rows[ends - 1], cuts, rows[before], before,
                                      cuts > 0, int(np.count_nonzero(cuts == 0)),
                                      np.searchsorted(ends, cuts, side="right"))
        return self._picks[1]

    @functools.cached_property
    def blocks(self) -> np.ndarray:
        """The fold's blocks (:func:`contact_fold`), runs starting after each cut."""
        return _blocks(self.points, self.normals, self.bases, [0, *self.ends[:-1]])
