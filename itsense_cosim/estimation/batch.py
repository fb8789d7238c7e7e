"""Batch fits of a quadric (3-D) or conic (2-D) to contact points and normals.

``"paper"``
    Least squares on the rows of eq. 9, with the gradient magnitude ``k`` as one unknown:
    the algebraic solution the paper describes before turning to eq. 11. Exact on circles,
    spheres and circular cylinders; biased on surfaces where ``|grad S|`` varies.
``"lsq"``
    Least squares on the point row and the tangent rows ``t_j . (Q c + p) = 0`` (``k``
    eliminated), each weighted by the expected noise; the same solution as
    :meth:`QuadricEstimator.fit`.
``"geometric"``
    Errors in both points and normals, to first order: minimises the sum of squared
    distances ``S / |grad S|`` over ``point_noise`` and of the tangent-row residuals
    ``t . (Q c + p)`` over their standard deviation, ``|Q c + p| normal_noise`` from the
    normal and ``|Q^T t| point_noise`` from the point error moving the gradient. The cost
    depends on neither the frame nor the scale of the parameters (an algebraic fit's
    weights do); started from ``"lsq"``, it gives the same surface on noiseless data.
"""

import numpy as np

from .._checks import finite_array
from ..errors import ParameterError
from ._frame import Frame
from ._layout import Layout, check_options
from ._solve import guarded_solve
from .estimate import QuadricEstimate
from .front_end import checked_contacts

__all__ = ["FIT_METHODS", "fit_quadric", "fit_quadrics"]

FIT_METHODS = ("paper", "lsq", "geometric")

_FTOL = _XTOL = 1e-14
"""Relative tolerances of the geometric fit on the sum of squares and on the parameters
(scaled by the Jacobian's columns): those scipy's Levenberg-Marquardt had here before."""
_DAMPING = 1e-3
"""Marquardt's first damping, relative to the diagonal of ``J^T J``, after a failed step;
each success divides it by 10, back to Gauss-Newton (no damping) from this."""
_MAX_STEPS = 100
"""Steps per parameter before the geometric fit gives up (scipy's default evaluations)."""


def fit_quadric(points, normals, method: str = "geometric", *, shape: str = "general",
                length_scale: float | None = None, point_noise: float = 1e-4,
                normal_noise: float = 0.005, min_excitation: float = 1e-10) -> QuadricEstimate:
    """Fit ``S(r) = r^T Q r + 2 p^T r - 1 = 0`` to contact points and outward normals.

    Parameters
    ----------
    points : array_like
        Contact points (m), shape ``(N, dim)`` with ``dim`` 2 or 3.
    normals : array_like
        Outward unit normals of the object at the points, shape ``(N, dim)`` (normalised here).
    method : str
        ``"paper"``, ``"lsq"`` or ``"geometric"`` (see the module docstring).
    shape : str
        ``"general"`` or ``"sphere"`` (``Q = q I``, a circle in 2-D).
    length_scale : float, optional
        Unit of the estimation frame (m); default the RMS distance of the points from their
        centroid. The frame's origin is this far outside the first point along its normal.
    point_noise, normal_noise : float
        Expected errors of the points (m) and normals (rad), for the row weights.
    min_excitation : float
        Relative eigenvalue below which a direction counts as undetermined; such directions
        keep the value of the tangent plane at the first point.

    Returns
    -------
    QuadricEstimate
        ``determined`` is False when the data do not fix every parameter (too few or
        clustered points); nothing is raised for that.
    """
    return fit_quadrics(points, normals, (method,), shape=shape, length_scale=length_scale,
                        point_noise=point_noise, normal_noise=normal_noise,
                        min_excitation=min_excitation)[method]


def fit_quadrics(points, normals, methods=FIT_METHODS, *, shape: str = "general",
                 length_scale: float | None = None, point_noise: float = 1e-4,
                 normal_noise: float = 0.005, min_excitation: float = 1e-10) -> dict:
    """:func:`fit_quadric` by several methods on the same contacts.

    The methods share the checks, the estimation frame, the rows and (``"lsq"`` and
    ``"geometric"``) the least-squares solution.

    Parameters
    ----------
    points, normals : array_like
        As :func:`fit_quadric`.
    methods : sequence of str
        Some of :data:`FIT_METHODS`.
    shape, length_scale, point_noise, normal_noise, min_excitation
        As :func:`fit_quadric`.

    Returns
    -------
    dict
        The :class:`QuadricEstimate` of each method.
    """
    pts = finite_array("points", points, (None, None))
    dim = pts.shape[1]
    nrm = finite_array("normals", normals, (pts.shape[0], dim))
    if len(pts) == 0:
        raise ParameterError("points: expected at least one point")
    if length_scale is None:
        spread = pts - pts.mean(axis=0)
        length_scale = max(float(np.sqrt(np.einsum("ij,ij->", spread, spread) / len(pts))),
                           1e-6)
    methods = tuple(methods)
    if not methods:
        raise ParameterError(f"methods: expected some of {', '.join(FIT_METHODS)}, got none")
    for method in methods:
        scale, point_noise, normal_noise = check_options(
            dim, method, FIT_METHODS, shape, length_scale, point_noise, normal_noise)
    _, nrm, _, _, directed = checked_contacts(pts, nrm)
    if not directed.all():
        raise ParameterError(f"normals: zero vector at rows {np.flatnonzero(~directed)}")
    layout = Layout(dim, shape)
    frame = Frame.from_contact(pts[0], nrm[0], scale)
    rows = contact_rows(layout, frame.to_internal(pts), nrm)
    jac, phi, _, tangent_rows = rows
    prior = layout.pack(np.zeros((dim, dim)), -0.5 * nrm[0])
    orient = nrm.ravel() @ jac.reshape(-1, layout.n_params)
    rel_point = point_noise / scale

    def estimate(theta, excitation):
        return QuadricEstimate(layout, frame, theta, float(np.sign(orient @ theta)),
                               excitation=excitation, determined=excitation >= min_excitation,
                               n_samples=len(pts), anchor=pts[-1])

    fits = {}
    if "paper" in methods:
        paper = np.concatenate([np.append(phi, np.zeros((len(pts), 1)), 1)[:, None, :],
                                np.concatenate([jac, nrm[:, :, None]], 2)], 1)
        y = np.zeros(paper.shape[1])
        y[0] = 1.0
        theta, excitation = guarded_solve(np.einsum("nri,nrj->ij", paper, paper),
                                          np.einsum("nri,r->i", paper, y),
                                          np.append(prior, 0.5), min_excitation)
        fits["paper"] = estimate(theta[:-1], excitation)
    if "lsq" in methods or "geometric" in methods:
        # |Q c + p| taken as 1 at every sample: exact for circles and spheres.
        wp, wt = 1.0 / (2.0 * rel_point) ** 2, 1.0 / normal_noise**2
        flat = tangent_rows.reshape(-1, layout.n_params)
        info = wp * phi.T @ phi + wt * flat.T @ flat
        theta, excitation = guarded_solve(info, wp * (np.ones(len(pts)) @ phi), prior,
                                          min_excitation)
        fits["lsq"] = estimate(theta, excitation)
        if "geometric" in methods:
            if excitation >= min_excitation:
                theta = _refine(geometric_residuals(layout, rows, rel_point, normal_noise),
                                theta)
            fits["geometric"] = estimate(theta, excitation)
    return {method: fits[method] for method in methods}


def contact_rows(layout, u, normals):
    """``(jac, phi, bases, tangent)`` of contacts at internal points ``u`` with unit
    ``normals`` (shapes ``(N, dim)``): ``J(u)``, the point rows ``phi(u)``, the tangent
    bases and the tangent rows ``t_k^T J(u)``, for the least-squares and geometric fits."""
    jac = layout.gradient_map(u)
    count, dim = normals.shape
    bases = checked_contacts(u, normals)[2].reshape(count, dim, dim - 1)
    if dim == 2:
        return (jac, *_planar_rows(layout, u, jac, bases))
    return jac, layout.point_row(u, jac), bases, np.einsum("nik,nij->nkj", bases, jac)


def _from_zero(first, second):
    """``first + second`` summed from zero, as einsum sums two products (so that a sum of
    two -0.0 is 0.0 as there); ``first`` is overwritten."""
    first += 0.0
    first += second
    return first


def _planar_rows(layout, u, jac, bases):
    """``(phi, bases, tangent)`` of :func:`contact_rows` in 2-D, a parameter at a time
    along the contacts: einsum's loops over rows of three parameters cost more than their
    two products and one sum, which are made here in
    the same order, to the bit."""
    by_axis = [np.ascontiguousarray(jac[:, i].T) for i in range(2)]  # (n_params, N) each
    phi = _from_zero(u[:, 0] * by_axis[0], u[:, 1] * by_axis[1])
    phi[layout.n_q:] += u.T
    along = _from_zero(bases[:, 0, 0] * by_axis[0], bases[:, 1, 0] * by_axis[1])
    return np.ascontiguousarray(phi.T), bases, np.ascontiguousarray(along.T)[:, None, :]


def _refine(evaluate, theta):
    """Minimise the first-order geometric errors of :func:`geometric_residuals`
    ``evaluate``, each over its standard deviation, from ``theta``.

    Unlike reweighting the algebraic rows, this cost does not depend on the scale of the
    parameters or on the frame. Levenberg-Marquardt from the least-squares solution, with
    the residuals' exact Jacobian (finite differences cost one residual evaluation per
    parameter) and the damping scaled by the diagonal of ``J^T J`` (scipy's
    ``x_scale="jac"``). From that start it is Gauss-Newton in practice: on the 10 000 noisy
    contacts of a planar run over a cylinder the steps shrink to 1e-3, 2e-6 and 7e-11 of
    the parameters, three evaluations of the residuals; where the residuals are large (the
    spatial runs, a shape that does not fit) it converges linearly, in ten to twenty. It
    stops at a step whose predicted reduction of the sum of squares is below :data:`_FTOL`
    of it, or which moves the parameters by less than :data:`_XTOL` of their size, and
    takes that step without evaluating the residuals again: the cost could not tell.
    """
    def sums(theta):
        # Only these are kept: a step's residuals are not looked at again, and letting go of
        # them before the next evaluation lets that reuse their memory.
        res, jac = evaluate(theta)
        return res @ res, jac.T @ jac, jac.T @ res

    (cost, hess, grad), damping = sums(theta), 0.0
    for _ in range(_MAX_STEPS * len(theta)):
        weight = np.diag(hess)
        try:
            step = np.linalg.solve(hess + damping * np.diag(weight), -grad)
        except np.linalg.LinAlgError:
            step = np.full_like(theta, np.nan)
        if np.all(np.isfinite(step)):
            predicted = -step @ (2.0 * grad + hess @ step)  # cost - |res + jac step|^2
            if (predicted <= _FTOL * cost
                    or weight @ step**2 <= _XTOL**2 * (weight @ theta**2)):
                return theta + step
            new = sums(theta + step)
            if new[0] < cost:  # False for NaN: rejected
                theta, (cost, hess, grad) = theta + step, new
                damping = 0.0 if damping <= _DAMPING else damping / 10.0
                continue
        damping = max(10.0 * damping, _DAMPING)
    return theta


def geometric_residuals(layout, rows, rel_point, normal_noise):
    """``evaluate(theta) -> (residuals, jacobian)`` of the geometric fit of contacts whose
    :func:`contact_rows` are ``rows``.

    Point rows ``S(u) / (2 rel_point |h|)`` and tangent rows ``t_k . h / spread_k`` with
    ``h = Q u + p``, the half gradient; both are ratios of functions linear or quadratic in
    the parameters, so the Jacobian is exact.
    """
    jac_h, phi, bases, along_by = rows  # h = jac_h theta, S(u) + 1 = phi theta, t_k . h
    n, m, tangents = len(phi), layout.n_params, along_by.shape[1]
    moved_by = _moved_by(layout, bases)
    if jac_h.shape[1] == 2:
        return _planar_residuals(rows, moved_by, rel_point, normal_noise)
    flat_h, flat_along, flat_moved = (a.reshape(-1, m) for a in (jac_h, along_by, moved_by))

    def evaluate(th):
        # The residuals and rows are computed into their places in the results: concatenated
        # afterwards, they took another 0.6 MB of fresh memory per evaluation.
        res, jac = np.empty(n * (1 + tangents)), np.empty((n * (1 + tangents), m))
        half_grad = (flat_h @ th).reshape(n, -1)
        grad2 = np.einsum("ni,ni->n", half_grad, half_grad)
        norm = np.sqrt(grad2)
        level = phi @ th - 1.0
        d_half2 = np.einsum("ni,nim->nm", half_grad, jac_h)   # d(|h|^2 / 2) / d theta
        np.divide(level, 2.0 * rel_point * norm, out=res[:n])
        np.multiply(phi - (level / grad2)[:, None] * d_half2,
                    (0.5 / (rel_point * norm))[:, None], out=jac[:n])
        # A point error delta moves t . (Q c + p) by t . Q delta.
        moved = (flat_moved @ th).reshape(moved_by.shape[:3])
        spread2 = (normal_noise**2 * grad2[:, None]
                   + rel_point**2 * np.einsum("nkj,nkj->nk", moved, moved))
        spread = np.sqrt(spread2)
        along = (flat_along @ th).reshape(n, -1)
        np.divide(along, spread, out=res[n:].reshape(n, tangents))
        d_half_spread2 = (normal_noise**2 * d_half2[:, None, :]
                          + rel_point**2 * np.einsum("nkj,nkjm->nkm", moved, moved_by))
        np.divide(along_by - (along / spread2)[..., None] * d_half_spread2, spread[..., None],
                  out=jac[n:].reshape(n, tangents, m))
        return res, jac

    return evaluate


def _moved_by(layout, bases):
    """How a point error moves the tangent rows, ``B_k^T Q`` as a matrix on the parameters
    (shape ``(N, tangents, dim, n_params)``), of the contacts' tangent ``bases``."""
    unit_q = layout.unpack(np.eye(layout.n_params))[0]
    # Built with tensordot: the equivalent einsum loops over every index, 40 times slower.
    return np.tensordot(bases, unit_q, axes=([1], [1])).transpose(0, 1, 3, 2).copy()


def _planar_residuals(rows, moved_by, rel_point, normal_noise):
    """:func:`geometric_residuals` of planar contacts (one tangent each), ``moved_by`` as
    :func:`_moved_by` gives it.

    The Jacobian's rows are computed a parameter at a time along the contacts: numpy's
    loops over rows of three parameters cost more than their arithmetic. The operations
    and their order are those of the general evaluation (einsum sums a product of two axes
    in order), so its results to the bit; the same einsum calls and products as there give
    the sums they keep."""
    jac_h, phi, _, along_by = rows
    n, m = len(phi), phi.shape[1]
    flat_h, flat_along, flat_moved = (a.reshape(-1, m) for a in (jac_h, along_by, moved_by))
    jac_0, jac_1, moved_0, moved_1, phi_t, along_t = (
        np.ascontiguousarray(a.T) for a in (jac_h[:, 0], jac_h[:, 1], moved_by[:, 0, 0],
                                            moved_by[:, 0, 1], phi, along_by[:, 0]))

    def evaluate(th):
        res, jac = np.empty(2 * n), np.empty((2 * n, m))
        half_grad = (flat_h @ th).reshape(n, -1)
        grad2 = np.einsum("ni,ni->n", half_grad, half_grad)
        norm = np.sqrt(grad2)
        level = phi @ th - 1.0
        d_half2 = _from_zero(half_grad[:, 0] * jac_0, half_grad[:, 1] * jac_1)  # by parameter
        np.divide(level, 2.0 * rel_point * norm, out=res[:n])
        jac[:n] = ((phi_t - (level / grad2) * d_half2) * (0.5 / (rel_point * norm))).T
        moved = (flat_moved @ th).reshape(n, 1, 2)
        spread2 = (normal_noise**2 * grad2[:, None]
                   + rel_point**2 * np.einsum("nkj,nkj->nk", moved, moved))[:, 0]
        spread = np.sqrt(spread2)
        along = (flat_along @ th).reshape(n, -1)[:, 0]
        np.divide(along, spread, out=res[n:])
        d_spread2 = normal_noise**2 * d_half2 + rel_point**2 * _from_zero(
            moved[:, 0, 0] * moved_0, moved[:, 0, 1] * moved_1)
        jac[n:] = ((along_t - (along / spread2) * d_spread2) / spread).T
        return res, jac

    return evaluate
