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

import enum

import numpy as np

from .._checks import positive
from ..errors import ITSenseError, ParameterError
from ._bias import NoiseTerms, compensated_solve
from ._frame import Frame
from ._layout import Layout, check_options, tangent_bases
from ._solve import guarded_solve
from .estimate import QuadricEstimate, curvature_radii
from .steps import projection_step, rls_step, spaced

__all__ = ["METHODS", "QuadricEstimator", "UpdateStatus"]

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
        self.reset()

    def reset(self) -> None:
        """Forget every measurement, the estimation frame and the records."""
        n = self.layout.n_params
        self._frame = None
        self._theta = np.zeros(n + (self.method == "paper"))
        self._info = np.zeros((n, n))
        self._rhs = np.zeros(n)
        self._orient = np.zeros(n)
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

    def _checked(self, points, normals):
        """``(points, unit normals, status codes)`` of a batch: shapes ``(N, dim)`` twice and
        ``(N,)`` indices into :data:`_STATUSES` (all None when the arrays are not numbers of
        shape ``(N, dim)``); the ones not ``OK`` are not used."""
        try:
            c = np.array(points, dtype=float, ndmin=2)
            n = np.array(normals, dtype=float, ndmin=2)
        except (TypeError, ValueError):
            return None, None, None
        if c.ndim != 2 or c.shape[1] != self.dim or n.shape != c.shape:
            return None, None, None
        finite = np.isfinite(c).all(axis=1) & np.isfinite(n).all(axis=1)
        n = np.where(finite[:, None], n, 1.0)
        size = np.sqrt(np.einsum("ij,ij->i", n, n))
        ok = finite & (size >= 1e-12)
        n = n / np.where(ok, size, 1.0)[:, None]
        codes = np.where(ok, _CODE[UpdateStatus.OK],
                         np.where(finite, _CODE[UpdateStatus.ZERO_NORMAL],
                                  _CODE[UpdateStatus.NOT_FINITE]))
        # Repeated: within min_spacing of the previous accepted point.
        index = np.flatnonzero(ok)
        codes[index[~spaced(c[index], self._last, self.min_spacing)]] = \
            _CODE[UpdateStatus.REPEATED]
        return c, n, codes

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
        c, n, codes = self._checked(points, normals)
        if codes is None:
            raise ParameterError(f"points, normals: expected two arrays of shape (N, "
                                 f"{self.dim}), got {np.shape(points)} and "
                                 f"{np.shape(normals)}")
        record_at = np.asarray(record_at, dtype=int).ravel()
        if record_at.size and (record_at[0] < 0 or record_at[-1] > len(codes)
                               or np.any(np.diff(record_at) < 0)):
            raise ParameterError(f"record_at: expected ascending positions from 0 to "
                                 f"{len(codes)}, got {record_at.tolist()}")
        use = np.flatnonzero(codes == _CODE[UpdateStatus.OK])
        # Until dim * n_samples reaches the parameter count the data cannot determine them.
        short = max(0, -(-self.layout.n_params // self.dim) - 1 - self.n_samples)
        self._accept(c[use], n[use], np.searchsorted(use, record_at))
        codes[use[:short]] = _CODE[UpdateStatus.UNDERDETERMINED]
        for code, count in enumerate(np.bincount(codes, minlength=len(_STATUSES))):
            self.counts[_STATUSES[code]] += int(count)
        status = [_STATUSES[code] for code in codes.tolist()]
        if status:
            self.last_status = status[-1]
        return status

    def _accept(self, c, n, cuts):
        """Accepted measurements ``c``, unit normals ``n`` (shapes ``(N, dim)``), recording
        the estimate after the first ``k`` of them for each ``k`` of ``cuts``."""
        if len(c) and self._frame is None:
            self._start(c[0], n[0])
        rows = self._rows(c, n) if len(c) else None
        start = 0
        for k, stop in enumerate([*cuts, len(c)]):
            if stop > start:
                self._add(c[start:stop], n[start:stop], *(r[start:stop] for r in rows))
                start = stop
            if k < len(cuts):
                self.record()

    def _rows(self, c, n):
        """``(rows, along, steps)`` of accepted measurements: the weighted point and tangent
        rows, ``n^T J(u)``, and the rows of the projection step (eq. 9's for ``"paper"``)."""
        layout, wp, wn = self.layout, self._w_point, self._w_normal
        u = (c - self._frame.center) / self.length_scale
        jac = layout.gradient_map(u)                       # J(u), (N, dim, n_params)
        phi = layout.point_row(u, jac)
        # Point row and dim - 1 tangent rows t . (Q u + p) = 0, weighted by the noise.
        tangent = np.einsum("ndk,ndp->nkp", tangent_bases(n), jac)
        rows = np.concatenate([wp * phi[:, None], wn * tangent], axis=1)
        along = np.einsum("nd,ndp->np", n, jac)
        if self.method != "paper":
            return rows, along, rows
        return rows, along, np.concatenate(
            [np.concatenate([phi[:, None], np.zeros((len(c), 1, 1))], axis=2),
             np.concatenate([jac, n[:, :, None]], axis=2)], axis=1)

    def _add(self, c, n, rows, along, steps):
        """Accepted measurements in order, with their :meth:`_rows`."""
        wp = self._w_point
        self._info += np.einsum("nkp,nkq->pq", rows, rows)
        self._rhs += wp * rows[:, 0].sum(axis=0)
        self._orient += along.sum(axis=0)
        if self._noise is not None:
            self._noise.add(along, n)
        first = self.n_samples
        self.n_samples += len(c)
        self._last = c[-1].copy()
        self._cache = {}
        if self.method == "paper":
            self._theta = projection_step(self._theta, steps, self._paper_targets, 2.0)
        elif self.method == "gradient":
            self._theta = projection_step(self._theta, steps, self._targets, self.mu)
        elif self.method == "rls":
            k = 0
            while self._cov is None and k < len(rows):
                if (first + k + 1) * self.dim >= self.layout.n_params:
                    # The batch solution of the rows up to this one (those after it are
                    # already in the sums: take them out again for the start).
                    later = rows[k + 1:]
                    self._start_rls(self._info - np.einsum("nkp,nkq->pq", later, later),
                                    self._rhs - wp * later[:, 0].sum(axis=0))
                k += 1
            if self._cov is not None and k < len(rows):
                self._theta, self._cov = rls_step(self._theta, self._cov, rows[k:],
                                                  self._targets, self.forgetting,
                                                  self._max_trace)

    def _start(self, c, n):
        """Frame from the first contact; prior: the tangent plane there, ``-n . u = 1``."""
        self._frame = Frame.from_contact(np.array(c), np.array(n), self.length_scale)
        q, p = np.zeros((self.dim, self.dim)), -0.5 * np.array(n)
        self._theta[:self.layout.n_params] = self.layout.pack(q, p)
        if self.method == "paper":
            self._theta[-1] = 0.5  # J(u1) theta + k n = -n / 2 + k n = 0
        self._prior = self._theta[:self.layout.n_params].copy()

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
            self._cache[compensated] = self._solve(self._info, self._rhs, self.n_samples,
                                                   self._noise.sums if compensated else None)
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
        orientation = float(np.sign(self._orient @ theta[:self.layout.n_params]))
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

        Only what it is read from is copied (a few small arrays); the records are solved
        together when their radii are asked for, at a fraction of the cost of solving each
        one here.
        """
        if not self.n_samples:
            self._records.append(None)
            return
        reading = self._reading()
        if reading is None:
            state = self._theta[:self.layout.n_params].copy()
        else:
            sums = tuple(np.copy(a) for a in self._noise.sums) if reading else None
            state = (self._info.copy(), self._rhs.copy(), self.n_samples, sums)
        self._records.append((reading, state, self._orient.copy(), self._last.copy()))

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
        theta = np.empty((len(kept), self.layout.n_params))
        for reading in (None, False, True):
            rows = [i for i, k in enumerate(kept) if records[k][0] is reading]
            if not rows:
                continue
            states = [records[kept[i]][1] for i in rows]
            if reading is None:
                theta[rows] = states
                continue
            info, rhs, count = (np.array([state[j] for state in states]) for j in range(3))
            sums = (tuple(np.array([state[3][j] for state in states]) for j in range(3))
                    if reading else None)
            theta[rows] = self._solve(info, rhs, count, sums)[0]
        orient = np.array([records[k][2] for k in kept])
        anchor = np.array([records[k][3] for k in kept])
        orientation = np.where(np.einsum("kp,kp->k", orient, theta) >= 0, 1.0, -1.0)
        q, p = self.layout.unpack(theta)
        found = curvature_radii(q, p, orientation, self._frame.scale,
                                self._frame.to_internal(anchor))[0][:, 0]
        radii[kept] = np.where(np.isfinite(found), np.abs(found), np.nan)
        return radii
