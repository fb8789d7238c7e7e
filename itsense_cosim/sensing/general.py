"""Contact from a wrench on any smooth convex fingertip: a batched Levenberg-Marquardt solve.

Unknowns are the contact point ``c`` (3) and the spin torque ``q``; the four equations are
``m = c x f + q n(c)`` and ``S(c) = 0``. They are scaled to order one with the fingertip
size ``L`` and the force magnitude: ``c = L c^``, ``q = |f| L q^``, torque residual over
``|f| L`` and the surface residual ``S / (L |grad S|)`` (a distance over ``L``). The
residual and its exact Jacobian come from the tip's own CasADi form
(:class:`~itsense_cosim.geometry.Surface` methods accept SX), compiled once per tip and
mapped over the batch.
"""

import weakref

import casadi as ca
import numpy as np

from ..geometry import Cylinder, Ellipsoid, Plane, Quadric, Sphere

__all__ = ["length_scale", "solve", "wrench_axis_seed"]

# Typical fingertip radius (m, literature range 8.5-20 mm): the scale of tips without a size.
_TYPICAL_SIZE = 0.01
# Surfaces whose implicit function is a polynomial of degree <= 2 in the position.
_QUADRATIC = (Sphere, Ellipsoid, Cylinder, Quadric, Plane)
_LAMBDA0, _LAMBDA_MIN, _LAMBDA_MAX = 1e-3, 1e-12, 1e12

_residual_cache: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def length_scale(tip) -> float:
    """Size of the fingertip ``tip`` (m) used to scale the solve."""
    if isinstance(tip, Sphere):
        return float(tip.radius)
    if isinstance(tip, Ellipsoid):
        return float(np.max(tip.semi_axes))
    return _TYPICAL_SIZE


def _residual_function(tip) -> ca.Function:
    """``(x, f_hat, m_hat) -> (r, dr/dx)`` for one tip, built and cached on first use."""
    fun = _residual_cache.get(tip)
    if fun is None:
        scale = length_scale(tip)
        x = ca.SX.sym("x", 4)
        f_hat = ca.SX.sym("f_hat", 3)
        m_hat = ca.SX.sym("m_hat", 3)
        c = scale * x[:3]
        grad = tip.gradient(c)
        n = grad / ca.norm_2(grad)
        r = ca.vertcat(ca.cross(x[:3], f_hat) + x[3] * n - m_hat,
                       tip.implicit(c) / (scale * ca.norm_2(grad)))
        fun = ca.Function("contact_residual", [x, f_hat, m_hat], [r, ca.jacobian(r, x)])
        _residual_cache[tip] = fun
    return fun


def wrench_axis_seed(force, torque, tip):
    """Starting points (N, 3) on the wrench axis ``c(l) = f x m / |f|^2 + l f``.

    For surfaces with a quadratic implicit function the root of ``S(c(l)) = 0`` where
    ``f . grad S < 0`` (pushing) is exact; otherwise, or where there is no such root, the
    closest surface point to the axis foot ``f x m / |f|^2`` is used. The seed is good for
    spin torques small against ``|f|`` times the tip size, as on real fingertips.

    Parameters
    ----------
    force : numpy.ndarray
        Forces (N) in the sensor frame, shape (N, 3).
    torque : numpy.ndarray
        Torques (N m) about the sensor origin, shape (N, 3).
    tip : itsense_cosim.geometry.Surface
        The fingertip surface in the sensor frame (m).
    """
    f2 = np.sum(force * force, axis=1)
    f_abs = np.sqrt(f2)
    ok = f_abs > 0
    direction = force / np.where(ok, f_abs, 1.0)[:, None]
    foot = np.cross(force, torque) / np.where(ok, f2, 1.0)[:, None]
    if not isinstance(tip, _QUADRATIC):
        return _projected(tip, foot)
    step = length_scale(tip)
    s_minus = tip.implicit(foot - step * direction)
    s_zero = tip.implicit(foot)
    s_plus = tip.implicit(foot + step * direction)
    alpha = (s_plus + s_minus - 2.0 * s_zero) / (2.0 * step**2)
    beta = (s_plus - s_minus) / (2.0 * step)
    disc = beta * beta - 4.0 * alpha * s_zero
    # Both roots without cancellation; the pushing one has dS/dl = 2 alpha l + beta < 0.
    half = -0.5 * (beta + np.where(beta >= 0, 1.0, -1.0) * np.sqrt(np.maximum(disc, 0.0)))
    roots, pushing = [], []
    for num, den in ((half, alpha), (s_zero, half)):
        good = (np.abs(den) > 1e-300) & (disc >= 0)
        root = np.where(good, num / np.where(good, den, 1.0), 0.0)
        roots.append(root)
        pushing.append(good & (2.0 * alpha * root + beta < 0))
    l_root = np.where(pushing[0], roots[0], np.where(pushing[1], roots[1], 0.0))
    seed = foot + l_root[:, None] * direction
    off_axis = ~(pushing[0] | pushing[1])
    if off_axis.any():
        seed[off_axis] = _projected(tip, foot[off_axis])
    return seed


def _projected(tip, points):
    """Closest surface points, or the points themselves where the projection fails.

    The solve then moves those onto the surface.
    """
    try:
        with np.errstate(invalid="ignore", divide="ignore"):
            projected = tip.closest_point(points)
    except np.linalg.LinAlgError:
        return points
    return np.where(np.isfinite(projected), projected, points)


def solve(force, torque, tip, seed, max_iter, tol) -> dict:
    """Levenberg-Marquardt solve for ``N`` wrenches from the seed points (N, 3).

    Parameters
    ----------
    force, torque, tip
        As for :func:`wrench_axis_seed`.
    seed : numpy.ndarray
        Starting contact points (m), shape (N, 3), as from :func:`wrench_axis_seed`.
    max_iter : int
        Most iterations.
    tol : float
        Residual (dimensionless, lengths scaled by :func:`length_scale`) below which a row
        has converged.

    Returns
    -------
    dict
        ``point``, ``normal``, ``spin_torque``, ``normal_force``, ``tangential_force`` as
        in :func:`~itsense_cosim.sensing.closed_form.ellipsoid_contact`, and ``converged``
        (N,) bool. Rows that did not converge hold finite placeholders.
    """
    count = len(force)
    scale = length_scale(tip)
    f_abs = np.linalg.norm(force, axis=1)
    f_safe = np.where(f_abs > 0, f_abs, 1.0)
    f_hat = force / f_safe[:, None]
    m_hat = torque / (f_safe * scale)[:, None]
    mapped = _residual_function(tip).map(count)

    def evaluate(x):
        r, jac = mapped(x.T, f_hat.T, m_hat.T)
        r = np.asarray(r).T
        jac = np.asarray(jac).reshape(4, count, 4).transpose(1, 0, 2)
        cost = np.sum(r * r, axis=1)
        return r, jac, np.where(np.isfinite(cost), cost, np.inf)

    with np.errstate(invalid="ignore", divide="ignore"):
        n0 = tip.normal(seed)
    n0 = np.where(np.isfinite(n0), n0, 0.0)
    x = np.column_stack([seed / scale, np.sum(n0 * (m_hat - np.cross(seed / scale, f_hat)),
                                               axis=1)])
    r, jac, cost = evaluate(x)
    lam = np.full(count, _LAMBDA0)
    eye = np.eye(4)
    for _ in range(max_iter):
        active = cost > tol * tol
        if not active.any():
            break
        jac_ok = np.where(np.isfinite(jac), jac, 0.0)
        jtj = np.einsum("nki,nkj->nij", jac_ok, jac_ok)
        grad = np.einsum("nki,nk->ni", jac_ok, np.where(np.isfinite(r), r, 0.0))
        damping = jtj * eye + 1e-12 * (1.0 + np.trace(jtj, axis1=1, axis2=2))[:, None, None] * eye
        step = -np.linalg.solve(jtj + lam[:, None, None] * damping, grad[..., None])[..., 0]
        x_new = np.where(active[:, None], x + step, x)
        r_new, jac_new, cost_new = evaluate(x_new)
        accept = active & (cost_new < cost)
        x = np.where(accept[:, None], x_new, x)
        r = np.where(accept[:, None], r_new, r)
        jac = np.where(accept[:, None, None], jac_new, jac)
        cost = np.where(accept, cost_new, cost)
        lam = np.clip(np.where(accept, lam / 3.0, lam * 4.0), _LAMBDA_MIN, _LAMBDA_MAX)

    point = scale * x[:, :3]
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = tip.normal(point)
    normal = np.where(np.isfinite(normal), normal, 0.0)
    f_n = np.sum(force * normal, axis=1)
    return {
        "point": point,
        "normal": normal,
        "spin_torque": np.sum(normal * (torque - np.cross(point, force)), axis=1),
        "normal_force": -f_n,
        "tangential_force": force - f_n[:, None] * normal,
        "converged": cost <= tol * tol,
    }
