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
from scipy.optimize import least_squares

from .._checks import finite_array
from ..errors import ParameterError
from ._frame import Frame
from ._layout import Layout, check_options, tangent_bases
from ._solve import guarded_solve
from .estimate import QuadricEstimate

__all__ = ["FIT_METHODS", "fit_quadric"]

FIT_METHODS = ("paper", "lsq", "geometric")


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
    pts = finite_array("points", points, (None, None))
    dim = pts.shape[1]
    nrm = finite_array("normals", normals, (pts.shape[0], dim))
    if len(pts) == 0:
        raise ParameterError("points: expected at least one point")
    size = np.linalg.norm(nrm, axis=1)
    if np.any(size < 1e-12):
        raise ParameterError(f"normals: zero vector at rows {np.flatnonzero(size < 1e-12)}")
    nrm = nrm / size[:, None]
    if length_scale is None:
        length_scale = max(float(np.sqrt(np.mean(np.sum((pts - pts.mean(0))**2, 1)))), 1e-6)
    scale, point_noise, normal_noise = check_options(
        dim, method, FIT_METHODS, shape, length_scale, point_noise, normal_noise)
    layout = Layout(dim, shape)
    frame = Frame.from_contact(pts[0], nrm[0], scale)
    u = frame.to_internal(pts)
    jac = layout.gradient_map(u)
    phi = layout.point_row(u, jac)
    prior = layout.pack(np.zeros((dim, dim)), -0.5 * nrm[0])
    orient = np.einsum("nij,ni->j", jac, nrm)
    rel_point = point_noise / scale

    if method == "paper":
        rows = np.concatenate([np.append(phi, np.zeros((len(u), 1)), 1)[:, None, :],
                               np.concatenate([jac, nrm[:, :, None]], 2)], 1)
        y = np.zeros(rows.shape[1])
        y[0] = 1.0
        theta, excitation = guarded_solve(np.einsum("nri,nrj->ij", rows, rows),
                                          np.einsum("nri,r->i", rows, y),
                                          np.append(prior, 0.5), min_excitation)
        theta = theta[:-1]
    else:
        bases = tangent_bases(nrm)
        tangent_rows = np.einsum("nik,nij->nkj", bases, jac)
        # |Q c + p| taken as 1 at every sample: exact for circles and spheres.
        wp, wt = 1.0 / (2.0 * rel_point) ** 2, 1.0 / normal_noise**2
        info = wp * phi.T @ phi + wt * np.einsum("nki,nkj->ij", tangent_rows, tangent_rows)
        theta, excitation = guarded_solve(info, wp * phi.sum(0), prior, min_excitation)
        if method == "geometric" and excitation >= min_excitation:
            theta = _refine(layout, u, bases, theta, rel_point, normal_noise)
    return QuadricEstimate(layout, frame, theta, float(np.sign(orient @ theta)),
                           excitation=excitation, determined=excitation >= min_excitation,
                           n_samples=len(pts), anchor=pts[-1])


def _refine(layout, u, bases, theta, rel_point, normal_noise):
    """Minimise the first-order geometric errors, each over its standard deviation.

    Unlike reweighting the algebraic rows, this cost does not depend on the scale of the
    parameters or on the frame; Levenberg-Marquardt from the least-squares solution, with
    the residuals' exact Jacobian: finite differences cost one residual evaluation per
    parameter.
    """
    evaluate = geometric_residuals(layout, u, bases, rel_point, normal_noise)
    last = {}

    def cached(th):
        key = th.tobytes()
        if key not in last:
            last.clear()
            last[key] = evaluate(th)
        return last[key]

    return least_squares(lambda th: cached(th)[0], theta, jac=lambda th: cached(th)[1],
                         method="lm", x_scale="jac", xtol=1e-14, ftol=1e-14, gtol=1e-14).x


def geometric_residuals(layout, u, bases, rel_point, normal_noise):
    """``evaluate(theta) -> (residuals, jacobian)`` of the geometric fit.

    Point rows ``S(u) / (2 rel_point |h|)`` and tangent rows ``t_k . h / spread_k`` with
    ``h = Q u + p``, the half gradient; both are ratios of functions linear or quadratic in
    the parameters, so the Jacobian is exact.
    """
    jac_h = layout.gradient_map(u)                     # h = Q u + p = jac_h theta
    phi = layout.point_row(u, jac_h)                   # S(u) + 1 = phi theta
    unit_q = np.stack([layout.unpack(e)[0] for e in np.eye(layout.n_params)])
    moved_by = np.einsum("nik,mij->nkjm", bases, unit_q)  # d(B_k^T Q)/d theta

    def evaluate(th):
        q, _ = layout.unpack(th)
        half_grad = jac_h @ th
        grad2 = np.sum(half_grad**2, axis=1)
        norm = np.sqrt(grad2)
        level = phi @ th - 1.0
        d_grad2 = 2.0 * np.einsum("ni,nim->nm", half_grad, jac_h)
        point = level / (2.0 * rel_point * norm)
        d_point = (phi / norm[:, None] - (level / (2.0 * grad2 * norm))[:, None] * d_grad2) \
            / (2.0 * rel_point)
        # A point error delta moves t . (Q c + p) by t . Q delta.
        moved = np.einsum("nik,ij->nkj", bases, q)
        spread2 = grad2[:, None] * normal_noise**2 + rel_point**2 * np.sum(moved**2, 2)
        spread = np.sqrt(spread2)
        along = np.einsum("nik,ni->nk", bases, half_grad)
        d_along = np.einsum("nik,nim->nkm", bases, jac_h)
        d_spread2 = (normal_noise**2 * d_grad2[:, None, :]
                     + 2.0 * rel_point**2 * np.einsum("nkj,nkjm->nkm", moved, moved_by))
        tangent = along / spread
        d_tangent = (d_along / spread[..., None]
                     - (along / (2.0 * spread2 * spread))[..., None] * d_spread2)
        return (np.concatenate([point, tangent.ravel()]),
                np.concatenate([d_point, d_tangent.reshape(-1, th.size)]))

    return evaluate
