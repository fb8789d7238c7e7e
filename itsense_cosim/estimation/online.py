"""Online quadric (3-D) or conic (2-D) estimation from contact points and normals (sect. 3).

Each measurement, a contact point ``c`` and the outward unit normal ``n`` there, gives the
point row of eq. 7 and the normal rows. Methods:

``"paper"``
    Eqs. 10-15 as written: parameters ``(theta, k)``, rows ``W`` of eq. 9 (point row and
    ``J(c) theta + k n = 0``), gain ``c = 2 / trace(W W^T)``. ``k`` stands for the gradient
    magnitude and is taken constant, which holds on circles, spheres and circular cylinders
    only; on an ellipse or ellipsoid no ``(theta, k)`` satisfies all rows and the estimate
    settles on a wrong surface. Used one row at a time the gain is a reflection and the
    error never shrinks (see :func:`~itsense_cosim.estimation.steps.projection_step`).
``"gradient"``
    The corrected form: ``k`` is eliminated with the tangent rows ``t_j . J(c) theta = 0``
    (``n x (Q c + p) = 0``), the gain is ``mu / trace(W W^T)``. One measurement per step.
``"rls"``
    Recursive least squares on the same rows with a forgetting factor, started from the
    batch solution once the data determine every parameter.
``"lsq"``
    Least squares on the same rows, solved on demand from the accumulated normal equations
    (``O(n^2)`` per update), guarded against ill-conditioning.
``"bias_compensated"``
    ``"lsq"`` with the expected contribution of the noise removed from the normal equations.
    The rows are quadratic in the measured point and use the measured normal, so the noise
    adds a systematic term to the sums, and ``"lsq"`` converges to a wrong surface: on a
    12 mm patch of a 25 mm sphere with a Nano17's noise, radii several millimetres off
    whatever the number of contacts. This method subtracts that term, to second order in
    the noise, at the level the residuals show (see ``_bias``): consistent, with the rows,
    weights and guard of ``"lsq"`` and two more running sums. :attr:`noise_scale` is the
    estimated level.

Every method also accumulates the normal equations, which give :attr:`excitation` and
:meth:`fit`. Rows are weighted by the expected noise: the point row's residual is about
``2 |Q c + p| d / scale`` for a distance error ``d``, a tangent row's ``|Q c + p| alpha`` for
a normal error ``alpha``, so the weights are ``(scale / (2 point_noise))^2`` and
``1 / normal_noise^2`` (the common factor ``|Q c + p|`` is constant on a circle or sphere).
"""

import bisect
import enum
import functools

import casadi as ca
import numpy as np

from .._checks import positive
from ..errors import ITSenseError, ParameterError
from ._bias import NoiseTerms, compensated_solve
from ._frame import Frame
from ._layout import Layout, check_options, row_norms, tangent_bases
from ._solve import guarded_solve
from .estimate import QuadricEstimate, curvature_radii
from .steps import blank_blocks, compiled_fold, fold_states, step_function

__all__ = ["METHODS", "QuadricEstimator", "UpdateStatus", "update_together"]

METHODS = ("paper", "gradient", "rls", "lsq", "bias_compensated")


class UpdateStatus(enum.Enum):
    """What :meth:`QuadricEstimator.update` did with a measurement."""

    OK = "ok"
    """Used; the data so far determine every parameter."""
    UNDERDETERMINED = "underdetermined"
    """Used, but the data do not determine every parameter yet (too few or clustered
    points); undetermined directions keep their previous value."""
    NOT_FINITE = "not_finite"
    """Ignored: NaN or inf in the point or normal."""
    BAD_SHAPE = "bad_shape"
    """Ignored: point or normal not of shape ``(dim,)``."""
    ZERO_NORMAL = "zero_normal"
    """Ignored: the normal has no direction."""
    REPEATED = "repeated"
    """Ignored: closer than ``min_spacing`` to the previous accepted point."""

    @property
    def accepted(self) -> bool:
        """Whether the measurement entered the estimate."""
        return self in (UpdateStatus.OK, UpdateStatus.UNDERDETERMINED)


# A batch's statuses are integer codes until they are returned: a Python list of enum members
# per contact had cost more than building the contacts' rows.
_STATUSES = tuple(UpdateStatus)
_CODE = {status: code for code, status in enumerate(_STATUSES)}
_STATUS_OF = np.array(_STATUSES, dtype=object)


def _sum_plan(p: int, noise: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """How the running sums of ``p`` parameters are built: each is the sum, over the rows of
    the contacts, of the product of two entries of a row extended to ``[w, a, 1, g]``, with
    ``w`` the weighted row, ``a = n^T J(u)`` and 1 in a contact's first row (0 in the
    others), and ``g`` the row of ``J_Q(n)`` (see :class:`~._bias.NoiseTerms`) when there
    is ``noise``.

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
    return np.concatenate(first), np.concatenate(second), full


@functools.cache
def _contact_fold(dim: int, shape: str, method: str):
    """:func:`contact_step` folded over blocks of candidates and compiled
    (:func:`~.steps.compiled_fold`)."""
    return compiled_fold(contact_step(dim, shape, method), 1)


@functools.cache
def contact_step(dim: int, shape: str, method: str) -> ca.Function:
    """The spacing rule, a contact's rows, their run sums and the step of ``method``, for
    one candidate: ``(state, block, *constants) -> state``.

    A block is a candidate: its point (m) and unit normal, its tangent basis (``dim - 1``
    columns, row after row), and three flags: it starts a run of contacts summed on their
    own, it is stepped, it is a candidate (0 for the padding). The state is the last point
    kept, whether the candidate was (farther than ``min_spacing`` from the last point kept
    before it: the spacing rule, sequential by nature; a resting finger gives thousands of
    candidates in a row), the run's sums of :func:`_sum_plan` (each added to in order,
    contact after contact and row after row), then the stepped parameters (``"rls"``: and
    its covariance, column-major). The constants are the estimation frame's centre (m) and
    scale (m), the weights of the point and tangent rows, ``min_spacing**2`` (m^2), then the
    step's targets and options (:func:`~.steps.step_function`).

    The rows are those of the module docstring; ``J(u)`` is linear in ``u``, taken from the
    layout at the origin and the axes.
    """
    layout = Layout(dim, shape)
    p, noise = layout.n_params, method == "bias_compensated"
    first, second, _ = _sum_plan(p, noise)
    origin = layout.gradient_map(np.zeros(dim))
    base = ca.sparsify(ca.DM(origin))
    axes = [ca.sparsify(ca.DM(layout.gradient_map(axis) - origin)) for axis in np.eye(dim)]

    def linear(v):
        """``J(v) - J(0)``, sparse: its structural zeros cost no operations."""
        return sum((v[i] * axes[i] for i in range(1, dim)), v[0] * axes[0])

    state = ca.SX.sym("state", dim + 1 + len(first))
    last, sums = state[:dim], state[dim + 1:]
    contact = ca.SX.sym("contact", 2 * dim + dim * (dim - 1) + 3)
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
    if method in ("paper", "gradient", "rls"):
        kind = "rls" if method == "rls" else "projection"
        block = (ca.vertcat(ca.horzcat(phi, 0), ca.horzcat(jac, normal))
                 if method == "paper" else rows)
        step = step_function(kind, *block.shape)
        inner = ca.SX.sym("stepped", step.numel_in(0))
        constants = [ca.SX.sym(step.name_in(i), step.sparsity_in(i))
                     for i in range(3, step.n_in())]
        state = ca.vertcat(state, inner)
        outputs.append(step(inner, ca.vec(block.T), keep * stepped, *constants))
    return ca.Function(f"contacts_{method}_{dim}d_{shape}",
                       [state, contact, center, scale, w_point, w_normal, near, *constants],
                       [ca.vertcat(*outputs)])


def _checked(dim, points, normals):
    """``(points, unit normals, status codes)`` of a batch: shapes ``(N, dim)`` twice and
    ``(N,)`` indices into :data:`_STATUSES` (all None when the arrays are not numbers of
    shape ``(N, dim)``); the ones not ``OK`` are not used, the others are candidates for
    the spacing rule (:func:`_contact_fold`)."""
    try:
        c = np.array(points, dtype=float, ndmin=2)
        n = np.array(normals, dtype=float, ndmin=2)
    except (TypeError, ValueError):
        return None, None, None
    if c.ndim != 2 or c.shape[1] != dim or n.shape != c.shape:
        return None, None, None
    # Whole batches are finite as a rule: rows are looked at only when one is not.
    finite = None
    if not (np.isfinite(c).all() and np.isfinite(n).all()):
        finite = np.isfinite(c).all(axis=1) & np.isfinite(n).all(axis=1)
        n = np.where(finite[:, None], n, 1.0)
    size = row_norms(n)
    ok = size >= 1e-12
    if finite is None and ok.all():
        return c, n / size[:, None], np.full(len(c), _CODE[UpdateStatus.OK])
    codes = np.where(ok, _CODE[UpdateStatus.OK], _CODE[UpdateStatus.ZERO_NORMAL])
    if finite is not None:
        ok &= finite
        codes[~finite] = _CODE[UpdateStatus.NOT_FINITE]
    return c, n / np.where(ok, size, 1.0)[:, None], codes


def _blocks(c, n, starts):
    """The blocks of :func:`_contact_fold` of candidates ``c``, unit normals ``n``, the
    runs of contacts starting at positions ``starts``, stepped from the first on; with
    the padding after them (:func:`~.steps.blank_blocks`)."""
    count, dim = c.shape
    blocks = blank_blocks(count, 2 * dim + dim * (dim - 1) + 3)
    blocks[:count, :dim], blocks[:count, dim:2 * dim] = c, n
    blocks[:count, 2 * dim:-3] = tangent_bases(n).reshape(count, -1)
    blocks[:count, -2:] = 1.0
    blocks[starts, -3] = 1.0
    return blocks


class _Batch:
    """Candidates of a checked batch, as :meth:`QuadricEstimator._accept` takes them:
    ``points``, unit ``normals`` (shapes ``(N, dim)``), ``cuts`` (positions after which the
    estimate is recorded, ascending), and, built once for every estimator given the batch,
    ``ends`` (where each run of summed contacts ends) and the fold's ``blocks``."""

    def __init__(self, points, normals, cuts):
        self.points, self.normals, self.cuts = points, normals, cuts
        count = len(points)
        self.ends = sorted({cut for cut in cuts if 0 < cut < count} | {count})

    @functools.cached_property
    def blocks(self):
        return _blocks(self.points, self.normals, [0, *self.ends[:-1]])


def update_together(estimators, points, normals, *, record_at=(), states=None) -> list:
    """:meth:`QuadricEstimator.update_many` of several estimators of one dimension on the
    same measurements, each as if alone: the batch is checked and its blocks built once (a
    run comparing the five methods had done it five times).

    ``states``, per estimator, are its :func:`contact_step` states after each measurement,
    shape ``(N, size)``, computed elsewhere from its :meth:`~QuadricEstimator.loop_start`
    (inside a compiled loop): it takes them instead of folding the batch itself.

    Returns
    -------
    list
        Per estimator, in order, its statuses of the measurements.
    """
    estimators = list(estimators)
    dims = sorted({est.dim for est in estimators})
    if len(dims) > 1:
        raise ParameterError(f"estimators: expected one dimension, got {dims}")
    dim = dims[0] if dims else np.shape(points)[-1]
    c, n, codes = _checked(dim, points, normals)
    if codes is None:
        raise ParameterError(f"points, normals: expected two arrays of shape (N, {dim}), "
                             f"got {np.shape(points)} and {np.shape(normals)}")
    cuts = np.asarray(record_at, dtype=int).ravel().tolist()
    if cuts and (cuts[0] < 0 or cuts[-1] > len(codes) or cuts != sorted(cuts)):
        raise ParameterError(f"record_at: expected ascending positions from 0 to "
                             f"{len(codes)}, got {cuts}")
    use = np.flatnonzero(codes == _CODE[UpdateStatus.OK])
    batch = (_Batch(c, n, cuts) if len(use) == len(codes)
             else _Batch(c[use], n[use], np.searchsorted(use, cuts).tolist()))
    if states is None:
        return [est._update(codes.copy(), use, batch) for est in estimators]
    if len(states) != len(estimators):
        raise ParameterError(f"states: expected one array per estimator "
                             f"({len(estimators)}), got {len(states)}")
    every = len(use) == len(codes)
    return [est._update(codes.copy(), use, batch, given if every else given[use])
            for est, given in zip(estimators, states, strict=True)]


class QuadricEstimator:
    """Estimate ``S(r) = r^T Q r + 2 p^T r - 1 = 0`` from contact points and normals.

    Parameters
    ----------
    dim : int
        3 for a surface, 2 for a conic in the plane of a planar exploration.
    method : str
        ``"paper"``, ``"gradient"``, ``"rls"``, ``"lsq"`` or ``"bias_compensated"`` (see the
        module docstring).
    shape : str
        ``"general"`` (any quadric) or ``"sphere"`` (``Q = q I``: a sphere, or a circle in 2-D).
    length_scale : float
        Characteristic size of the explored object (m): unit length of the estimation frame,
        whose origin is this far outside the first point along its normal.
    point_noise : float
        Expected error of the contact points (m, per axis), for the row weights; with
        ``"bias_compensated"`` also the shape of its noise model, whose level is estimated.
    normal_noise : float
        Expected error of the normals (rad, per tangent axis), as ``point_noise``.
    mu : float
        Gain numerator of ``"gradient"``, in (0, 2). ``"paper"`` uses 2 (eq. 15).
    forgetting : float
        Forgetting factor of ``"rls"``, in (0, 1].
    min_spacing : float
        A point closer than this (m) to the previous accepted one is flagged ``REPEATED``.
    min_excitation : float
        Relative eigenvalue of the information matrix below which a direction counts as
        undetermined (see :attr:`excitation`).

    Attributes
    ----------
    fold_size : int
        Size of the state of its per-contact step (:func:`contact_step`).

    Notes
    -----
    Normals must be the outward normals of the explored object (pointing out of it). The
    cost of :meth:`update` is fixed (``O(n^2)`` in the number of parameters); ``"lsq"`` and
    ``"rls"`` before initialisation solve a small eigenproblem when the estimate is read.
    A history of estimates is cheaper kept with :meth:`record` (or ``record_at`` of
    :meth:`update_many`) and read with :meth:`recorded_radii`, which solves the records
    together, than read estimate by estimate.
    """

    def __init__(self, dim: int = 3, method: str = "lsq", *, shape: str = "general",
                 length_scale: float = 0.02, point_noise: float = 1e-4,
                 normal_noise: float = 0.005, mu: float = 1.0, forgetting: float = 0.999,
                 min_spacing: float = 1e-7, min_excitation: float = 1e-10):
        scale, point_noise, normal_noise = check_options(
            dim, method, METHODS, shape, length_scale, point_noise, normal_noise)
        if not 0 < positive("mu", mu) < 2:
            raise ParameterError(f"mu: expected a value in (0, 2), got {mu!r}")
        if not 0 < positive("forgetting", forgetting) <= 1:
            raise ParameterError(f"forgetting: expected a value in (0, 1], got {forgetting!r}")
        self.dim, self.method = dim, method
        self.layout = Layout(dim, shape)
        self.length_scale = scale
        self._w_point = scale / (2.0 * point_noise)
        self._w_normal = 1.0 / normal_noise
        self._noise_ratio = point_noise / scale / normal_noise
        self.mu, self.forgetting = float(mu), float(forgetting)
        self.min_spacing = positive("min_spacing", min_spacing, allow_zero=True)
        self.min_excitation = positive("min_excitation", min_excitation)
        self._plan = _sum_plan(self.layout.n_params, method == "bias_compensated")
        self._width = int(max(self._plan[0].max(), self._plan[1].max())) + 1
        self.fold_size = contact_step(dim, shape, method).numel_in(0)
        self.reset()

    def reset(self) -> None:
        """Forget every measurement, the estimation frame and the records."""
        n = self.layout.n_params
        self._frame = None
        self._theta = np.zeros(n + (self.method == "paper"))
        # The running sums of the contacts, in one array (see _split). This array, the
        # parameters and the last point are replaced by each update, never changed in place,
        # so that the records share them.
        self._sums = np.zeros(len(self._plan[0]))
        self._cov = None
        self._last = None
        self._cache = {}
        self._noise = (NoiseTerms(self.layout, self._noise_ratio)
                       if self.method == "bias_compensated" else None)
        self._targets = np.zeros(self.dim)
        self._targets[0] = self._w_point
        self._paper_targets = np.zeros(self.dim + 1)
        self._paper_targets[0] = 1.0
        self.n_samples = 0
        self.counts = {status: 0 for status in UpdateStatus}
        self.last_status = None
        self._records = []
        self._recorded = np.empty(0)

    # -- data ---------------------------------------------------------------------------

    def update(self, point, normal) -> UpdateStatus:
        """Add one measurement; never raises on bad data.

        Parameters
        ----------
        point : array_like
            Contact point (m), shape ``(dim,)``.
        normal : array_like
            Outward normal of the object there, shape ``(dim,)`` (normalised here).

        Returns
        -------
        UpdateStatus
            Also recorded in :attr:`last_status` and counted in :attr:`counts`.
        """
        try:
            c, n = np.asarray(point, dtype=float), np.asarray(normal, dtype=float)
        except (TypeError, ValueError):
            status = UpdateStatus.NOT_FINITE
        else:
            if c.shape == n.shape == (self.dim,):
                return self.update_many(c[None], n[None])[0]
            status = UpdateStatus.BAD_SHAPE
        self.last_status = status
        self.counts[status] += 1
        return status

    def update_many(self, points, normals, *, record_at=()) -> list:
        """Add measurements in order, as :meth:`update` one after the other would, with the
        rows of the whole batch built and summed at once.

        Parameters
        ----------
        points, normals : array_like
            Shapes ``(N, dim)``: contact points (m) and outward normals.
        record_at : sequence of int, optional
            Ascending positions ``k`` in the batch, ``0 <= k <= N``: the estimate after its
            first ``k`` measurements is kept as by :meth:`record` (a history of estimates
            along a batch checks and builds the rows once, not once per record).

        Returns
        -------
        list of UpdateStatus
            One per measurement; :attr:`last_status` is the last one.
        """
        return update_together([self], points, normals, record_at=record_at)[0]

    def _update(self, codes, use, batch, given=None) -> list:
        """The statuses of a checked batch (:func:`update_together`): ``codes`` the checks'
        (changed here), ``use`` where they are ``OK``, ``batch`` the candidates, ``given``
        the fold's states after each candidate when computed elsewhere."""
        # Until dim * n_samples reaches the parameter count the data cannot determine them.
        short = max(0, -(-self.layout.n_params // self.dim) - 1 - self.n_samples)
        kept = self._accept(batch, given)
        if not kept.all():
            codes[use[~kept]] = _CODE[UpdateStatus.REPEATED]
            use = use[kept]
        if short:
            codes[use[:short]] = _CODE[UpdateStatus.UNDERDETERMINED]
        met = np.bincount(codes, minlength=len(_STATUSES)).tolist()
        for code, count in enumerate(met):
            if count:
                self.counts[_STATUSES[code]] += count
        if not len(codes):
            return []
        # A batch of one status, as a rule, is a list of it.
        first = int(codes[0])
        status = ([_STATUSES[first]] * len(codes) if met[first] == len(codes)
                  else _STATUS_OF[codes].tolist())
        self.last_status = status[-1]
        return status

    def _accept(self, batch, given=None):
        """The candidates of ``batch`` in order, recording the estimate after the first ``k``
        of them for each ``k`` of its cuts; which the spacing rule kept, shape ``(N,)``.
        ``given``: the fold's states after each candidate, shape ``(N, size)``, computed
        from :meth:`loop_start`; not read when that had nothing to start from."""
        c, n, cuts = batch.points, batch.normals, batch.cuts
        count = len(c)
        if not count:
            self._records.extend([self._snapshot()] * len(cuts))
            return np.zeros(0, dtype=bool)
        if not self._continues:
            given = None
        if self._frame is None:
            self._start(c[0], n[0])  # kept: nothing was before it
        reading = self._reading()
        # Each run of contacts between two cuts is summed on its own, contact after contact
        # and row after row, and its sum added to the running sums, as a batch of that run
        # alone would be: at the start of a run the normal equations of a few clustered
        # contacts are nearly singular, and summing in another order moved the radii
        # recorded from them by 1e-9 relative.
        ends = batch.ends
        # From which candidate on the parameters are stepped.
        stepped = count + 1 if self.method in ("lsq", "bias_compensated") else 0
        if given is not None:
            states = np.empty((given.shape[1], count + 1))
            states[:, 0], states[:, 1:] = self._fold_start(), given.T
        elif self.method == "rls" and self._cov is None:
            # Not started: the sums alone, up to the contact from which on it can be (on a
            # copy: the other estimators of the batch read the blocks as built).
            blocks = batch.blocks.copy()
            blocks[:count, -2] = 0.0
            stepped = self._start_within(blocks, self._fold(blocks, count), ends)
            blocks[stepped:count, -2] = 1.0
            states = self._fold(blocks, count)
        else:
            states = self._fold(batch.blocks, count)
        dim, size = self.dim, self._sums.size
        kept = states[dim, 1:] > 0.5
        total = np.cumsum(kept)
        sums = self._running_sums(states[dim + 1:dim + 1 + size, ends].T)
        # The records' states, as rows of a small array of their own.
        at = states[:, cuts].T
        for k, cut in enumerate(cuts):
            read = cut >= stepped
            self._records.append(self._entry(
                None if read else reading, at[k, dim + 1 + size:] if read else None,
                sums[bisect.bisect_right(ends, cut)],
                self.n_samples + (int(total[cut - 1]) if cut else 0), at[k, :dim]))
        if stepped <= count:
            self._set_stepped(states[dim + 1 + size:, -1].copy())
        self._sums = sums[-1]
        self.n_samples += int(total[-1])
        self._last = states[:dim, -1].copy()
        self._cache = {}
        return kept

    def _fold(self, blocks, count, state=None):
        """The states of :func:`_contact_fold` over the first ``count`` of padded ``blocks``
        (:func:`_blocks`), one column each, the first ``state`` (by default
        :meth:`_fold_start`)."""
        return fold_states(_contact_fold(self.dim, self.layout.shape, self.method),
                           self._fold_start() if state is None else state, blocks,
                           self._fold_constants(), count)

    def _fold_start(self) -> np.ndarray:
        """The state :func:`contact_step` starts a batch from: the estimator's last point, no
        contact summed yet, its stepped parameters."""
        p = self.layout.n_params
        parts = [np.full(self.dim, np.inf) if self._last is None else self._last,
                 np.zeros(1 + self._sums.size)]
        if self.method in ("paper", "gradient", "rls"):
            parts.append(self._theta)
        if self.method == "rls":  # and its covariance, zero before the start
            parts.append(np.zeros(p * p) if self._cov is None else self._cov.ravel(order="F"))
        return np.concatenate(parts)

    @property
    def _continues(self) -> bool:
        """Whether :func:`contact_step` can continue from the estimator's state elsewhere:
        the frame is set, and ``"rls"`` has started."""
        return self._frame is not None and (self.method != "rls" or self._cov is not None)

    def loop_start(self) -> tuple[np.ndarray, bool]:
        """``(state, ready)``: the state :func:`contact_step` continues from in a compiled
        loop (zeros before the frame is set), and whether it can (else the estimator folds
        its next batch itself)."""
        if self._frame is None:
            return np.zeros(self.fold_size), False
        return self._fold_start(), self._continues

    def _fold_constants(self) -> np.ndarray:
        """The constants of :func:`contact_step` in its order, once the frame is set."""
        constants = [*self._frame.center, self.length_scale, self._w_point, self._w_normal,
                     self.min_spacing**2]
        if self.method == "paper":
            constants += [*self._paper_targets, 2.0]
        elif self.method == "gradient":
            constants += [*self._targets, self.mu]
        elif self.method == "rls":
            constants += [*self._targets, self.forgetting,
                          self._max_trace if self._cov is not None else np.inf]
        return np.array(constants)

    def _set_stepped(self, stepped):
        """The stepped parameters (and ``"rls"``'s covariance) from the end of a state of
        :meth:`_fold`."""
        if self.method == "rls":
            p = self.layout.n_params
            self._theta, self._cov = stepped[:p], stepped[p:].reshape(p, p).T
        else:
            self._theta = stepped

    def _running_sums(self, runs):
        """The running sums before the batch and after each run of contacts, one row each,
        from the runs' sums ``runs`` (one row each)."""
        sums = np.empty((len(runs) + 1, self._sums.size))
        sums[0] = self._sums
        sums[1:] = runs
        p = self.layout.n_params
        sums[1:, -p:] *= self._w_point  # sum W^T y: the point rows' target
        return np.cumsum(sums, axis=0)

    def _split(self, sums, count):
        """``(info, rhs, orient, noise sums)`` of running sums (shape ``(..., F)``) of
        ``count`` contacts: the normal equations ``sum W^T W`` and ``sum W^T y`` of the
        weighted rows, the sum of ``n^T J(u)`` and, for ``"bias_compensated"``, the sums of
        :class:`~._bias.NoiseTerms` (None otherwise)."""
        full, p = self._plan[2], self.layout.n_params
        info, orient, rhs = sums[..., full[0]], sums[..., -2 * p:-p], sums[..., -p:]
        noise = None
        if self._noise is not None:
            noise = (sums[..., full[1]], sums[..., full[2]], count)
        return info, rhs, orient, noise

    def _start_within(self, blocks, states, ends):
        """``"rls"``: start from the batch solution at the first contact of the batch whose
        rows determine every parameter (see :meth:`_start_rls`), given the states of
        :meth:`_fold` over ``blocks`` (the runs ending at ``ends``); the candidate after it,
        from which on the rows are stepped (one more than the batch's size when none)."""
        dim, size = self.dim, self._sums.size
        sums = self._running_sums(states[dim + 1:dim + 1 + size, ends].T)
        kept = states[dim, 1:] > 0.5
        taken = self.n_samples + np.cumsum(kept)
        start = 0
        for k, stop in enumerate(ends):
            info, rhs = self._split(sums[k + 1], None)[:2]
            for at in range(start, stop):
                if not kept[at] or taken[at] * self.dim < self.layout.n_params:
                    continue
                # The batch solution of the rows up to this one: those after it in its run
                # are already in the sums, and are taken out again (summed on their own,
                # from this contact as the last kept).
                later = np.zeros_like(blocks)
                later[:stop - at - 1] = blocks[at + 1:stop]
                later[0, -3] = 1.0
                run = self._fold(later, stop - at - 1, np.r_[blocks[at, :dim], 0.0, np.zeros(
                    states.shape[0] - dim - 1)])[dim + 1:dim + 1 + size, -1]
                later_info, later_rhs = self._split(run, None)[:2]
                self._start_rls(info - later_info, rhs - self._w_point * later_rhs)
                if self._cov is not None:
                    return at + 1
            start = stop
        return ends[-1] + 1

    def _start(self, c, n):
        """Frame from the first contact; prior: the tangent plane there, ``-n . u = 1``."""
        self._frame = Frame.from_contact(np.array(c), np.array(n), self.length_scale)
        q, p = np.zeros((self.dim, self.dim)), -0.5 * np.array(n)
        self._prior = self.layout.pack(q, p)
        # J(u1) theta + k n = -n / 2 + k n = 0 for "paper"'s k
        self._theta = np.r_[self._prior, 0.5] if self.method == "paper" else self._prior.copy()

    def _start_rls(self, info, rhs):
        """Exact initialisation: the batch solution of ``info``, ``rhs`` and the inverse
        information, once every parameter is determined (no prior bias, unlike a large
        initial covariance)."""
        theta, excitation = guarded_solve(info, rhs, self._prior, self.min_excitation)
        if excitation >= self.min_excitation:
            self._theta = theta
            self._cov = np.linalg.inv(info)
            self._max_trace = float(np.trace(self._cov))

    # -- estimate -----------------------------------------------------------------------

    def _solution(self, compensated=False):
        """``(theta, excitation, noise scale)`` of the accumulated rows, with the noise terms
        removed when ``compensated`` (scale None otherwise); cached until the next update."""
        if self._frame is None:
            raise ITSenseError("QuadricEstimator: no measurement accepted yet")
        if compensated not in self._cache:
            info, rhs, _, noise = self._split(self._sums, self.n_samples)
            self._cache[compensated] = self._solve(info, rhs, self.n_samples,
                                                   noise if compensated else None)
        return self._cache[compensated]

    def _solve(self, info, rhs, count, sums):
        """:meth:`_solution` of the normal equations ``info``, ``rhs`` of ``count`` contacts
        whose noise sums are ``sums`` (None: not compensated), or of stacks of them."""
        if sums is None:
            return (*guarded_solve(info, rhs, self._prior, self.min_excitation), None)
        noise_info, noise_rhs = self._noise.expected(rhs / self._w_point**2, sums)
        return compensated_solve(info, rhs, self._w_point**2 * np.asarray(count, dtype=float),
                                 noise_info, noise_rhs, self._prior, self.min_excitation)

    def _reading(self):
        """How :meth:`estimate` reads the state: None, the stepped parameters; False or
        True, :meth:`_solution` without or with compensation."""
        if self.method == "bias_compensated":
            return True
        if self.method == "lsq" or (self.method == "rls" and self._cov is None):
            return False
        return None

    @property
    def excitation(self) -> float:
        """How well the data so far determine the parameters: smallest over largest
        eigenvalue of the equilibrated information matrix of the point and tangent rows
        (dimensionless, 0 when a parameter is undetermined, at most 1); for
        ``"bias_compensated"``, of that matrix with the noise terms removed."""
        if self._frame is None:
            return 0.0
        return self._solution(self._noise is not None)[1]

    @property
    def noise_scale(self) -> float:
        """``"bias_compensated"`` only: the noise level the data show, as a factor on the
        model's variances ``point_noise^2`` and ``normal_noise^2`` (dimensionless; 0 while
        the residuals show no noise).

        Raises
        ------
        ITSenseError
            For another method, or before the first accepted measurement.
        """
        if self._noise is None:
            raise ITSenseError(f"noise_scale: method {self.method!r} estimates no noise "
                               "level; use method='bias_compensated'")
        return self._solution(True)[2]

    @property
    def determined(self) -> bool:
        """Whether :attr:`excitation` has reached ``min_excitation``."""
        return self.excitation >= self.min_excitation

    def _make(self, theta, excitation) -> QuadricEstimate:
        if self._frame is None:
            raise ITSenseError("QuadricEstimator: no measurement accepted yet")
        orient = self._split(self._sums, None)[2]
        orientation = float(np.sign(orient @ theta[:self.layout.n_params]))
        return QuadricEstimate(self.layout, self._frame, theta[:self.layout.n_params],
                               orientation, excitation=excitation,
                               determined=excitation >= self.min_excitation,
                               n_samples=self.n_samples, anchor=np.array(self._last))

    def estimate(self) -> QuadricEstimate:
        """The current estimate of the chosen method.

        Raises
        ------
        ITSenseError
            Before the first accepted measurement (check :attr:`n_samples`).
        """
        reading = self._reading()
        if reading is None:
            return self._make(self._theta, self.excitation)
        return self._make(*self._solution(reading)[:2])

    def fit(self) -> QuadricEstimate:
        """Batch least squares over everything accepted so far (whatever the method),
        from the accumulated normal equations, without bias compensation."""
        return self._make(*self._solution()[:2])

    @property
    def Q(self) -> np.ndarray:  # noqa: N802 (the paper's symbol)
        """``Q`` of the current estimate in the user's frame (1/m^2)."""
        return self.estimate().Q

    @property
    def p(self) -> np.ndarray:
        """``p`` of the current estimate in the user's frame (1/m)."""
        return self.estimate().p

    def principal_radii(self, point=None) -> np.ndarray:
        """Principal radii (m) of the current estimate near ``point`` (default: the last
        accepted point); see :meth:`QuadricEstimate.principal_radii`."""
        return self.estimate().principal_radii(point)

    def equivalent_radius(self, point=None) -> float:
        """Radius (m) of the most curved direction at ``point`` (default: the last accepted
        point); see :meth:`QuadricEstimate.equivalent_radius`."""
        return self.estimate().equivalent_radius(point)

    # -- records ------------------------------------------------------------------------

    def record(self) -> None:
        """Keep the current estimate for :meth:`recorded_radii`.

        Only what it is read from is kept (a few small arrays); the records are solved
        together when their radii are asked for, at a fraction of the cost of solving each
        one here.
        """
        self._records.append(self._snapshot())

    def _snapshot(self):
        """The record of the current state (see :meth:`_entry`)."""
        return self._entry(self._reading(), self._theta, self._sums, self.n_samples,
                           self._last)

    def _entry(self, reading, theta, sums, count, last):
        """A record: None before the first measurement, else ``(reading, parameters,
        sums, count, last)``, of the state whose :meth:`_reading` is ``reading``, stepped
        parameters ``theta`` (kept only when ``reading`` is None, as they are read then),
        running sums ``sums`` of ``count`` contacts, and last accepted point ``last``."""
        if not count:
            return None
        return (reading, theta[:self.layout.n_params] if reading is None else None, sums,
                count, last)

    def recorded_radii(self) -> np.ndarray:
        """Equivalent radius (m) of the estimate at each :meth:`record`, at the point last
        accepted before it.

        As :meth:`equivalent_radius` then, but NaN where that raises (no measurement accepted
        yet, no surface near the point) or the surface is flat there. Records not solved by
        an earlier call are solved together.
        """
        pending = self._records[len(self._recorded):]
        if pending:
            self._recorded = np.concatenate([self._recorded, self._radii(pending)])
        return self._recorded.copy()

    def _radii(self, records) -> np.ndarray:
        """The radii of :meth:`recorded_radii` for ``records``, solved as stacks."""
        radii = np.full(len(records), np.nan)
        kept = [k for k, r in enumerate(records) if r is not None]
        if not kept:
            return radii
        readings = [records[k][0] for k in kept]
        count = np.array([records[k][3] for k in kept])
        info, rhs, orient, noise = self._split(np.array([records[k][2] for k in kept]), count)
        anchor = np.array([records[k][4] for k in kept])
        theta = np.empty((len(kept), self.layout.n_params))
        for reading in (None, False, True):
            rows = [i for i, value in enumerate(readings) if value is reading]
            if not rows:
                continue
            if reading is None:
                theta[rows] = [records[kept[i]][1] for i in rows]
                continue
            theta[rows] = self._solve(info[rows], rhs[rows], count[rows],
                                      tuple(a[rows] for a in noise) if reading else None)[0]
        orientation = np.where(np.einsum("kp,kp->k", orient, theta) >= 0, 1.0, -1.0)
        q, p = self.layout.unpack(theta)
        found = curvature_radii(q, p, orientation, self._frame.scale,
                                self._frame.to_internal(anchor))[0][:, 0]
        radii[kept] = np.where(np.isfinite(found), np.abs(found), np.nan)
        return radii
