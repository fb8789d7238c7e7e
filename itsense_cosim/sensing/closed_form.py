"""Closed-form contact centroid on a sphere or ellipsoid fingertip, for numpy and CasADi.

It is written once for both.

The fingertip is the ellipsoid ``(r - c0)^T R A^2 R^T (r - c0) = 1`` with
``A = diag(1/a1, 1/a2, 1/a3)``. With the torque moved to the centre (``m_c = m - c0 x f``)
and expressed in the ellipsoid axes, the substitution ``y = A c``, ``g = A f``,
``mu = det(A) A^-1 m_c`` turns ``m_c = c x f + q n`` into the unit-sphere problem
``mu = y x g + kappa y`` with ``|y| = 1`` (Bicchi, Salisbury & Brock, IJRR 12(3), 1993).
Dividing ``g`` and ``mu`` by ``|g|`` makes it dimensionless; then with
``sigma = |mu|^2 - 1`` and ``e = g . mu``, the pushing solution (``g . y = p < 0``) is

    p^2 = (s - sigma) / 2,  kappa^2 = (s + sigma) / 2,  s = sqrt(sigma^2 + 4 e^2),
    kappa = e / p,  y = (kappa mu + g x mu + p g) / (kappa^2 + 1).

This is the paper's formula for ``c``; each square is taken from whichever of
``s -+ sigma`` does not cancel (their product is ``4 e^2``), so the result stays accurate
as ``e = f . m`` goes to zero. For ``|e|`` below ``hard_finger_tol`` (no spin torque, the
"hard finger") the contact lies on the wrench axis ``c(l) = f x m_c / |f|^2 + l f``; the
root of ``S(c(l)) = 0`` with ``f . n < 0`` is taken, and no real root means the axis misses
the fingertip.

Every division is guarded and every square root clamped, so both branches evaluate to
finite numbers for any input (numpy evaluates both sides of a ``where``; CasADi's
``if_else`` must not hide an inf either). The caller decides validity from ``axis_misses``
and the returned forces.
"""

import casadi as ca
import numpy as np

from ..geometry import _ops

__all__ = ["ellipsoid_contact", "ops_for"]


class _NumpyOps(_ops._NumpyOps):
    @staticmethod
    def where_vec(cond, a, b):
        return np.where(np.asarray(cond)[..., None], a, b)

    fmax = staticmethod(np.maximum)
    logic_and = staticmethod(np.logical_and)

    @staticmethod
    def norm(v):
        return np.sqrt(np.sum(np.asarray(v) ** 2, axis=-1))


class _CasadiOps(_ops._CasadiOps):
    @staticmethod
    def where_vec(cond, a, b):
        return ca.if_else(cond, a, b)

    fmax = staticmethod(ca.fmax)
    logic_and = staticmethod(ca.logic_and)
    norm = staticmethod(ca.norm_2)


def ops_for(*values):
    """The operation set for the given arguments: CasADi if any of them is symbolic."""
    return _CasadiOps if _ops.ops_for(*values).symbolic else _NumpyOps


def _safe(ops, x, ok):
    """``x`` where ``ok`` holds, else 1: a denominator that is never zero."""
    return ops.where(ok, x, 1.0)


def ellipsoid_contact(force, torque, semi_axes, center, rotation, ops, hard_finger_tol):
    """Contact point and normal on an ellipsoid fingertip from the measured wrench.

    Parameters
    ----------
    force, torque : array (3,) or (N, 3), or casadi (3, 1)
        Force on the fingertip (N) and torque about the sensor origin (N m), sensor frame.
    semi_axes : array (3,) or casadi (3, 1)
        Semi-axes (m); equal values give a sphere.
    center : array (3,) or casadi (3, 1)
        Centre of the fingertip in the sensor frame (m).
    rotation : array (3, 3) or None
        Columns are the ellipsoid axes in the sensor frame; ``None`` for axis-aligned.
    ops : operation set from :func:`ops_for`.
    hard_finger_tol : float
        Bound on the dimensionless ``|e| = |g . mu|`` below which the wrench-axis branch
        is used.

    Returns
    -------
    dict
        ``point`` (m), ``normal`` (unit), ``spin_torque`` (N m), ``normal_force`` (N),
        ``tangential_force`` (N) and ``axis_misses`` (bool, hard-finger case without a root).
        Values are finite but meaningless where the force is zero or ``axis_misses`` holds.
    """
    a = ops.asvec(semi_axes)
    c0 = ops.asvec(center)
    m_c = torque - ops.cross(c0, force)
    if rotation is None:
        f_l, m_l = force, m_c
    else:
        f_l, m_l = ops.matvec(rotation.T, force), ops.matvec(rotation.T, m_c)

    gh, mu, e, sigma = _unit_sphere_wrench(ops, f_l, m_l, a)
    y_closed = _closed_form_point(ops, gh, mu, e, sigma)
    y_axis, disc = _wrench_axis_point(ops, f_l, m_l, a, gh)
    hard = ops.abs(e) <= hard_finger_tol
    y = ops.where_vec(hard, y_axis, y_closed)

    n_l = y / a
    n_norm = ops.norm(n_l)
    n_l = ops.scale(1.0 / _safe(ops, n_norm, n_norm > 0), n_l)
    c_l = a * y
    if rotation is None:
        point, normal = c_l + c0, n_l
    else:
        point = ops.matvec(rotation, c_l) + c0
        normal = ops.matvec(rotation, n_l)

    f_n = ops.dot(force, normal)
    return {
        "point": point,
        "normal": normal,
        "spin_torque": ops.dot(normal, torque - ops.cross(point, force)),
        "normal_force": -f_n,
        "tangential_force": force - ops.scale(f_n, normal),
        "axis_misses": ops.logic_and(hard, disc < 0),
    }


def _unit_sphere_wrench(ops, f_l, m_l, a):
    """The wrench of the equivalent unit-sphere problem, made dimensionless by ``|g|``.

    ``f_l`` (N) and ``m_l`` (N m, about the centre) are in the ellipsoid axes, ``a`` its
    semi-axes (m). Returns ``gh = g / |g|``, ``mu``, ``e = gh . mu`` and
    ``sigma = |mu|^2 - 1`` of the module docstring.
    """
    g = f_l / a
    g_norm = ops.norm(g)
    g_safe = _safe(ops, g_norm, g_norm > 0)
    gh = ops.scale(1.0 / g_safe, g)
    mu = ops.scale(1.0 / (g_safe * a[0] * a[1] * a[2]), a * m_l)
    return gh, mu, ops.dot(gh, mu), ops.dot(mu, mu) - 1.0


def _closed_form_point(ops, gh, mu, e, sigma):
    """Bicchi's pushing solution ``y`` on the unit sphere (module docstring).

    Each square root is taken from whichever of ``s -+ sigma`` does not cancel.
    """
    g_x_mu = ops.cross(gh, mu)
    s = ops.sqrt(sigma * sigma + 4.0 * e * e)
    neg = sigma < 0
    p2 = ops.where(neg, 0.5 * (s - sigma), 2.0 * e * e / _safe(ops, s + sigma, s + sigma > 0))
    p = -ops.sqrt(p2)
    kappa = ops.where(neg, e / _safe(ops, p, p < 0),
                      -ops.sign(e) * ops.sqrt(ops.fmax(0.5 * (s + sigma), 0.0)))
    return ops.scale(1.0 / (kappa * kappa + 1.0),
                     ops.scale(kappa, mu) + g_x_mu + ops.scale(p, gh))


def _wrench_axis_point(ops, f_l, m_l, a, gh):
    """The hard-finger contact ``y`` on the unit sphere: where the wrench axis enters it.

    In the ellipsoid axes the axis is ``c_l(l) = f_l x m_l / |f_l|^2 + l f_l``, that is
    ``y(l) = w + l' gh`` with ``w = A (f_l x m_l) / |f_l|^2`` and ``l' = l |g|``; the
    entering root is the one where the force pushes. Returns ``y`` and the discriminant,
    negative where the axis misses the sphere.
    """
    f2 = ops.dot(f_l, f_l)
    w = ops.scale(1.0 / _safe(ops, f2, f2 > 0), ops.cross(f_l, m_l)) / a
    b = ops.dot(w, gh)
    disc = b * b - ops.dot(w, w) + 1.0
    return w + ops.scale(-b - ops.sqrt(ops.fmax(disc, 0.0)), gh), disc
