"""Online quadric (3-D) or conic (2-D) estimation from contact points and normals (sect. 3).

:class:`QuadricEstimator` takes measurements one at a time or in batches, checks them
(:mod:`~.inputs`), folds the contact step of its method over them (:mod:`~.contacts`) and
reads its estimate as the method's table says (:mod:`~.methods`: ``"paper"``,
``"gradient"``, ``"rls"``, ``"lsq"``, ``"bias_compensated"``).
"""

import functools

import numpy as np

from .._checks import positive
from ..compiled.folds import fold_states
from ..errors import ITSenseError, ParameterError
from ..geometry.quadric import curvature_radii
from ._bias import NoiseTerms, compensated_solve
from ._frame import Frame
from ._layout import Layout, check_options
from ._solve import guarded_solve
from .contacts import contact_fold, contact_step, sum_plan
from .estimate import QuadricEstimate, at_centre
from .inputs import UpdateStatus, check_batch, code, statuses
from .methods import METHOD_TABLE, METHODS

__all__ = ["METHODS", "QuadricEstimator", "UpdateStatus", "recorded_radii_together",
           "update_together"]

_READINGS = (None, False, True)
"""The readings of a state (``QuadricEstimator._reading``), by their codes in records."""

_FIRST_TRIES = 4
"""Contacts solved first when looking for the one from which the data determine every
parameter (:meth:`QuadricEstimator._mark_undetermined`); each further run is four times as
long."""


def update_together(estimators, points, normals, *, record_at=(), states=None,
                    rows=None, checked=None) -> list:
    """:meth:`QuadricEstimator.update_many` of several estimators on the same measurements.

    Each is updated as if alone; the batch is checked and its blocks built once.

    Parameters
    ----------
    estimators : iterable of QuadricEstimator
        Estimators of one dimension.
    points, normals : array_like
        Shapes ``(N, dim)``: contact points (m) and outward normals.
    record_at : sequence of int, optional
        As in :meth:`QuadricEstimator.update_many`.
    states : sequence of numpy.ndarray, optional
        Per estimator, its :func:`~.contacts.contact_step` states after each measurement,
        shape ``(N, size)``, computed elsewhere from its
        :meth:`~QuadricEstimator.loop_start` (inside a compiled loop): it takes them
        instead of folding the batch itself.
    rows : numpy.ndarray of int, optional
        With ``states``: the row of ``states`` after each measurement, shape ``(N,)``
        (default row ``k`` after the ``k``-th), so that the states of every control period
        of a chunk can be given as they are, without picking the contacts' rows.
    checked : tuple of numpy.ndarray, optional
        The measurements' unit normals and tangent bases when they have passed the checks
        already (:meth:`~.front_end.FrontEnd.feed_checked`), as in
        :func:`~.inputs.check_batch`.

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
    codes, use, batch = check_batch(dim, points, normals, record_at, checked)
    if states is None:
        if rows is not None:
            raise ParameterError("rows: given without states, whose rows they are")
        return [est._update(codes.copy(), use, batch) for est in estimators]
    if len(states) != len(estimators):
        raise ParameterError(f"states: expected one array per estimator "
                             f"({len(estimators)}), got {len(states)}")
    index = np.arange(len(codes)) if rows is None else np.asarray(rows, dtype=int)
    if index.shape != codes.shape:
        raise ParameterError(f"rows: expected one row per measurement ({len(codes)}), got "
                             f"shape {index.shape}")
    index = index if len(use) == len(codes) else index[use]
    return [est._update(codes.copy(), use, batch, (given, index))
            for est, given in zip(estimators, states, strict=True)]


@functools.lru_cache(maxsize=64, typed=True)
def _checked_options(dim, method, shape, length_scale, point_noise, normal_noise, mu,
                     forgetting, min_spacing, min_excitation) -> tuple:
    """:class:`QuadricEstimator`'s options checked: ``(length_scale, point_noise,
    normal_noise, min_spacing, min_excitation)`` as floats.

    Kept per options: every run's five estimators check the same ones.
    """
    checked = check_options(dim, method, METHODS, shape, length_scale, point_noise,
                            normal_noise)
    if not 0 < positive("mu", mu) < 2:
        raise ParameterError(f"mu: expected a value in (0, 2), got {mu!r}")
    if not 0 < positive("forgetting", forgetting) <= 1:
        raise ParameterError(f"forgetting: expected a value in (0, 1], got {forgetting!r}")
    return (*checked, positive("min_spacing", min_spacing, allow_zero=True),
            positive("min_excitation", min_excitation))


class QuadricEstimator:
    """Estimate ``S(r) = r^T Q r + 2 p^T r - 1 = 0`` from contact points and normals.

    Parameters
    ----------
    dim : int
        3 for a surface, 2 for a conic in the plane of a planar exploration.
    method : str
        ``"paper"``, ``"gradient"``, ``"rls"``, ``"lsq"`` or ``"bias_compensated"`` (see
        :data:`~.methods.METHOD_TABLE`).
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
        Size of the state of its per-contact step (:func:`~.contacts.contact_step`).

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
        options = (dim, method, shape, length_scale, point_noise, normal_noise, mu,
                   forgetting, min_spacing, min_excitation)
        try:
            checked = _checked_options(*options)
        except TypeError:  # an unhashable value, such as an array of one number
            checked = _checked_options.__wrapped__(*options)
        scale, point_noise, normal_noise, min_spacing, min_excitation = checked
        self.dim, self.method, self._method = dim, method, METHOD_TABLE[method]
        self.layout = Layout(dim, shape)
        self.length_scale = scale
        self._w_point = scale / (2.0 * point_noise)
        self._w_normal = 1.0 / normal_noise
        self._noise_ratio = point_noise / scale / normal_noise
        self.mu, self.forgetting = float(mu), float(forgetting)
        self.min_spacing, self.min_excitation = min_spacing, min_excitation
        self._plan = sum_plan(self.layout.n_params, self._method.compensated)
        self._width = int(max(self._plan[0].max(), self._plan[1].max())) + 1
        self.fold_size = contact_step(dim, shape, method).numel_in(0)
        self.reset()

    def reset(self) -> None:
        """Forget every measurement, the estimation frame and the records."""
        n = self.layout.n_params
        self._frame = None
        self._theta = np.zeros(n + self._method.with_k)
        # The running sums of the contacts, in one array (see _split). This array, the
        # parameters and the last point are replaced by each update, never changed in place,
        # so that the records share them.
        self._sums = np.zeros(len(self._plan[0]))
        self._cov, self._max_trace = None, np.inf
        self._last = None
        self._cache = {}
        self._noise = (NoiseTerms(self.layout, self._noise_ratio)
                       if self._method.compensated else None)
        self._targets = np.zeros(self.dim)
        self._targets[0] = self._w_point
        self._paper_targets = np.zeros(self.dim + 1)
        self._paper_targets[0] = 1.0
        self.n_samples = 0
        self.counts = {status: 0 for status in UpdateStatus}
        self.last_status = None
        # Whether the data have determined every parameter at some contact: from it on
        # the statuses are OK (UpdateStatus.OK) and need no more solves.
        self._determined_once = False
        self._prefix = None
        self._records = []
        self._recorded, self._solved = np.empty(0), 0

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
        """Add measurements in order, as :meth:`update` one after the other would.

        The rows of the whole batch are built and summed at once.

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
        the fold's states computed elsewhere and the row of them after each candidate."""
        # Until dim * n_samples reaches the parameter count the data cannot determine them.
        short = max(0, -(-self.layout.n_params // self.dim) - 1 - self.n_samples)
        kept = self._accept(batch, given)
        if not kept.all():
            codes[use[~kept]] = code(UpdateStatus.REPEATED)
            use = use[kept]
        if short:
            codes[use[:short]] = code(UpdateStatus.UNDERDETERMINED)
        if not self._determined_once:
            self._mark_undetermined(codes, use, np.flatnonzero(kept))
        status = statuses(codes, self.counts)
        if status:
            self.last_status = status[-1]
        return status

    def _mark_undetermined(self, codes, use, taken):
        """Turn ``OK`` into ``UNDERDETERMINED`` for the accepted contacts (their positions
        ``use`` in ``codes``, their candidate indices ``taken``) up to which the data have
        not yet determined every parameter: :attr:`excitation` of the sums up to each, as
        :meth:`_accept` left them in ``_prefix``, has not reached ``min_excitation``. From
        the first that reaches it on, the statuses stay ``OK`` (see :class:`UpdateStatus`)."""
        ok = codes[use] == code(UpdateStatus.OK)
        prefix, self._prefix = self._prefix, None
        if not ok.any():
            return
        at = taken[ok]
        first, start, size = len(at), 0, _FIRST_TRIES
        # The data usually determine the parameters within a few contacts of the start: the
        # contacts are solved in growing runs until one reaches it, not all of the batch.
        while start < len(at):
            reached = self._excitation_at(prefix, at[start:start + size]) >= self.min_excitation
            if reached.any():
                first = start + int(np.argmax(reached))
                break
            start, size = start + size, 4 * size
        codes[use[ok][:first]] = code(UpdateStatus.UNDERDETERMINED)
        self._determined_once = first < len(at)

    def _excitation_at(self, prefix, at):
        """:attr:`excitation` of the sums up to each of the candidates ``at`` of the batch
        whose ``prefix`` :meth:`_accept` kept."""
        within, rows, sums, ends, counts = prefix
        totals = within[rows[at]]
        totals[:, -self.layout.n_params:] *= self._w_point  # as _running_sums scales them
        totals += sums[np.searchsorted(ends, at, side="right")]
        info, rhs, _, noise = self._split(totals, counts[at])
        return self._solve(info, rhs, counts[at], noise)[1]

    def _accept(self, batch, given=None):
        """The candidates of ``batch`` in order, recording the estimate after the first ``k``
        of them for each ``k`` of its cuts; which the spacing rule kept, shape ``(N,)``.
        ``given``: ``(states, rows)``, the fold's states computed from :meth:`loop_start`
        and the row of them after each candidate, shape ``(N,)``; not read when that had
        nothing to start from."""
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
        stepped, start, (after, rows) = self._states(batch, given, cuts)
        picks = batch.picks(rows)
        dim, size = self.dim, self._sums.size
        kept = after[rows, dim] > 0.5
        total = np.cumsum(kept)
        sums = self._running_sums(after[picks.end_rows, dim + 1:dim + 1 + size])
        if not self._determined_once:  # what _mark_undetermined reads
            self._prefix = (after[:, dim + 1:dim + 1 + size], rows, sums, picks.ends,
                            self.n_samples + total)
        if cuts:
            self._records.append(self._block_of(picks, stepped, reading, start, after, sums,
                                                total))
        last = after[rows[-1]]
        if stepped <= count:
            self._set_stepped(last[dim + 1 + size:].copy())
        self._sums = sums[-1]
        self.n_samples += int(total[-1])
        self._last = last[:dim].copy()
        self._cache = {}
        return kept

    def _block_of(self, picks, stepped, reading, start, after, sums, total):
        """The block of records (:meth:`_snapshot`) at the cuts of a batch that
        :meth:`_accept` folded, whose indices are ``picks`` (:meth:`~.contacts.Batch.picks`):
        parameters stepped from candidate ``stepped`` on, else read as ``reading``; the
        fold's states ``start`` and ``after`` each candidate; the running sums ``sums``
        after each run; the cumulative count of kept candidates ``total``."""
        dim, size, n = self.dim, self._sums.size, self.layout.n_params
        cuts = picks.cuts
        # The records' states, as rows of a small array of their own (a cut at 0: the start).
        at = after[picks.cut_rows]
        if picks.at_start:
            at[:picks.at_start] = start
        stepped_theta = (at[:, dim + 1 + size:dim + 1 + size + n]
                         if self._method.step is not None else np.zeros((len(cuts), n)))
        return (np.where(cuts >= stepped, 0, _READINGS.index(reading)), stepped_theta,
                sums[picks.run_of_cut],
                self.n_samples + np.where(picks.after_start, total[picks.before], 0),
                at[:, :dim])

    def _states(self, batch, given, cuts):
        """``(stepped, start, (after, rows))`` of :meth:`_accept`: from which candidate of
        ``batch`` on the parameters are stepped (one more than its size when none), the
        fold's state before it (None when no cut of ``cuts`` is at 0, which reads it), and
        ``given`` or the fold's states with, per candidate, the row of them after it."""
        count, ends = len(batch.points), batch.ends
        stepped = count + 1 if self._method.step is None else 0
        if given is not None:
            return stepped, self._fold_start() if cuts and not cuts[0] else None, given
        if self._waiting:
            # Not started: the sums alone, up to the contact from which on it can be (on a
            # copy: the other estimators of the batch read the blocks as built).
            blocks = batch.blocks.copy()
            blocks[:count, -2] = 0.0
            stepped = self._start_within(blocks, self._fold(blocks, count), ends)
            blocks[stepped:count, -2] = 1.0
            states = self._fold(blocks, count)
        else:
            states = self._fold(batch.blocks, count)
        return stepped, states[:, 0], (states[:, 1:].T, np.arange(count))

    def _fold(self, blocks, count, state=None):
        """The states of :func:`~.contacts.contact_fold` over the first ``count`` of padded
        ``blocks`` (:attr:`~.contacts.Batch.blocks`), one column each, the first ``state``
        (by default :meth:`_fold_start`)."""
        return fold_states(contact_fold(self.dim, self.layout.shape, self.method),
                           self._fold_start() if state is None else state, blocks,
                           self.fold_constants(), count)

    def _fold_start(self) -> np.ndarray:
        """The state :func:`~.contacts.contact_step` starts a batch from: the estimator's
        last point, no contact summed yet, its stepped parameters (and covariance, zero
        before the start)."""
        p = self.layout.n_params
        parts = [np.full(self.dim, np.inf) if self._last is None else self._last,
                 np.zeros(1 + self._sums.size)]
        if self._method.step is not None:
            parts.append(self._theta)
        if self._method.covariance:
            parts.append(np.zeros(p * p) if self._cov is None else self._cov.ravel(order="F"))
        return np.concatenate(parts)

    @property
    def _waiting(self) -> bool:
        """Whether the method waits for its start: one with a covariance starts from the
        batch solution, once the data determine every parameter."""
        return self._method.covariance and self._cov is None

    @property
    def _stepping(self) -> bool:
        """Whether the contacts step the parameters now."""
        return self._method.step is not None and not self._waiting

    @property
    def _continues(self) -> bool:
        """Whether :func:`~.contacts.contact_step` can continue from the estimator's state
        elsewhere: the frame is set, and the method has started."""
        return self._frame is not None and not self._waiting

    def loop_start(self) -> tuple[np.ndarray, bool]:
        """``(state, ready)``: where its per-contact step continues from in a compiled loop.

        The state is that of :func:`~.contacts.contact_step` (zeros before the frame is
        set); ``ready`` whether the step can continue from it (else the estimator folds its
        next batch itself)."""
        if self._frame is None:
            return np.zeros(self.fold_size), False
        return self._fold_start(), self._continues

    def fold_constants(self) -> np.ndarray:
        """The constants of its per-contact step (:func:`~.contacts.contact_step`), in order.

        Returns
        -------
        numpy.ndarray
            Once the frame is set: the frame's centre (m), scale (m), the weights of the
            point and tangent rows and ``min_spacing**2`` (m^2), then the step's targets
            and options (:attr:`~.methods.Method.options`).
        """
        constants = [*self._frame.center, self.length_scale, self._w_point, self._w_normal,
                     self.min_spacing**2]
        if self._method.step is not None:
            options = {"reflection": 2.0, "mu": self.mu, "forgetting": self.forgetting,
                       "max_trace": self._max_trace}
            constants += [*(self._paper_targets if self._method.with_k else self._targets),
                          *(options[name] for name in self._method.options)]
        return np.array(constants)

    def _set_stepped(self, stepped):
        """The stepped parameters (and covariance) from the end of a state of
        :meth:`_fold`."""
        if self._method.covariance:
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
        # J(u1) theta + k n = -n / 2 + k n = 0 for eq. 9's k
        self._theta = np.r_[self._prior, 0.5] if self._method.with_k else self._prior.copy()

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
        return None if self._stepping else self._method.compensated

    @property
    def excitation(self) -> float:
        """How well the data so far determine the parameters (dimensionless, 0 to 1).

        It is the smallest over the largest eigenvalue of the equilibrated information
        matrix of the point and tangent rows (0 when a parameter is undetermined); for
        ``"bias_compensated"``, of that matrix with the noise terms removed."""
        if self._frame is None:
            return 0.0
        return self._solution(self._noise is not None)[1]

    @property
    def noise_scale(self) -> float:
        """``"bias_compensated"`` only: the noise level the data show.

        It is a factor on the model's variances ``point_noise^2`` and ``normal_noise^2``
        (dimensionless; 0 while the residuals show no noise).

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
        """Batch least squares over everything accepted so far, whatever the method.

        It is solved from the accumulated normal equations, without bias compensation."""
        return self._make(*self._solution()[:2])

    @property
    def Q(self) -> np.ndarray:  # noqa: N802 (the paper's symbol)
        """``Q`` of the current estimate in the user's frame (1/m^2)."""
        return self.estimate().Q

    @property
    def p(self) -> np.ndarray:
        """``p`` of the current estimate in the user's frame (1/m)."""
        return self.estimate().p

    def principal_radii(self, point=None, *, require_determined: bool = True) -> np.ndarray:
        """Principal radii (m) of the current estimate near ``point``.

        ``point`` defaults to the last accepted point; ``require_determined`` as in
        :meth:`QuadricEstimate.principal_radii`."""
        return self.estimate().principal_radii(point, require_determined=require_determined)

    def equivalent_radius(self, point=None, *, require_determined: bool = True) -> float:
        """Radius (m) of the most curved direction at ``point``.

        ``point`` defaults to the last accepted point; ``require_determined`` as in
        :meth:`QuadricEstimate.equivalent_radius`."""
        return self.estimate().equivalent_radius(point, require_determined=require_determined)

    # -- records ------------------------------------------------------------------------

    def record(self) -> None:
        """Keep the current estimate for :meth:`recorded_radii`.

        Only what it is read from is kept (a few small arrays); the records are solved
        together when their radii are asked for, at a fraction of the cost of solving each
        one here.
        """
        self._records.append(self._snapshot())

    def _snapshot(self):
        """A block of records of the current state alone.

        A block holds records as arrays, one row each: the code of their :meth:`_reading`
        (the index in :data:`_READINGS`), the stepped parameters (read where that is None),
        the running sums, the count of contacts they sum (0: no radius) and the last
        accepted point."""
        last = np.zeros(self.dim) if self._last is None else self._last
        return (np.array([_READINGS.index(self._reading())]),
                self._theta[None, :self.layout.n_params], self._sums[None],
                np.array([self.n_samples]), last[None])

    def recorded_radii(self) -> np.ndarray:
        """Equivalent radius (m) of the estimate at each :meth:`record`.

        It is read at the point last accepted before the record.

        As :meth:`equivalent_radius` with ``require_determined=False`` then (records are read
        while the data do not yet determine every parameter too), but NaN where that raises
        (no measurement accepted yet, no surface near the point) or the surface is flat
        there. Records not solved by
        an earlier call are solved together.
        """
        return recorded_radii_together([self])[0]

    def _pending_forms(self):
        """``(count, kept, (q, p, orientation, u))`` of the records not yet read by
        :meth:`recorded_radii`: how many, which have contacts (their indices) and, for
        those, the estimates' forms, orientations and last points, in the estimation frame
        (solved as stacks); None when there are none."""
        blocks = self._records[self._solved:]
        if not blocks:
            return None
        readings, stepped, sums, counts, last = (np.concatenate(parts)
                                                 for parts in zip(*blocks, strict=True))
        kept = np.flatnonzero(counts)
        if not len(kept):
            return len(counts), kept, None
        readings, count = readings[kept], counts[kept]
        info, rhs, orient, noise = self._split(sums[kept], count)
        theta = np.empty((len(kept), self.layout.n_params))
        for index, reading in enumerate(_READINGS):
            rows = np.flatnonzero(readings == index)
            if not len(rows):
                continue
            if reading is None:
                theta[rows] = stepped[kept[rows]]
                continue
            theta[rows] = self._solve(info[rows], rhs[rows], count[rows],
                                      tuple(a[rows] for a in noise) if reading else None)[0]
        orientation = np.where(np.einsum("kp,kp->k", orient, theta) >= 0, 1.0, -1.0)
        return len(counts), kept, (*self.layout.unpack(theta), orientation,
                                   self._frame.to_internal(last[kept]))


def recorded_radii_together(estimators) -> list:
    """:meth:`QuadricEstimator.recorded_radii` of several estimators.

    The records not yet read are projected and their curvatures taken in one stack for
    every estimator of one dimension and length scale (one pass instead of one each; the
    points are independent of each other in it).

    Parameters
    ----------
    estimators : iterable of QuadricEstimator
        Any estimators.

    Returns
    -------
    list of numpy.ndarray
        Per estimator, in order, its :meth:`~QuadricEstimator.recorded_radii`.
    """
    estimators = list(estimators)
    pending = [est._pending_forms() for est in estimators]
    groups = {}
    for k, (est, forms) in enumerate(zip(estimators, pending, strict=True)):
        if forms is not None and forms[2] is not None:
            groups.setdefault((est.dim, est._frame.scale), []).append(k)
    found = {}
    for (_, scale), members in groups.items():
        q, p, orientation, u = (np.concatenate([pending[k][2][i] for k in members])
                                for i in range(4))
        radii = curvature_radii(q, p, orientation, scale, u)[0][:, 0]
        # at a centre, as QuadricEstimate.principal_radii refuses it
        radii[at_centre(q, p, u)] = np.nan
        cuts = np.cumsum([len(pending[k][1]) for k in members])[:-1]
        found.update(zip(members, np.split(radii, cuts), strict=True))
    for k, (est, forms) in enumerate(zip(estimators, pending, strict=True)):
        if forms is None:
            continue
        radii = np.full(forms[0], np.nan)
        if k in found:
            radii[forms[1]] = np.where(np.isfinite(found[k]), np.abs(found[k]), np.nan)
        est._recorded = np.concatenate([est._recorded, radii])
        est._solved = len(est._records)
    return [est._recorded.copy() for est in estimators]
