"""Surfaces of fingertips and explored objects.

Every surface gives the implicit function ``S(r)`` (negative inside, zero on the surface,
positive outside), its gradient, the unit outward normal, the signed distance and the
closest point. Each method accepts a numpy point of shape ``(3,)`` or a batch ``(N, 3)``,
or a CasADi ``(3, 1)`` column (SX or MX), and the parameters (radii, centres) may be CasADi
symbols too, so the plant can keep them as run-time parameters. All lengths are in m.

Signed distances are exact for the plane, sphere and cylinder. For the ellipsoid and the
general quadric they come from a fixed number of Newton steps, exact to rounding for points
within about half the smallest radius of curvature of the surface (the region that
contact needs); the fixed count keeps one formula valid for both numpy and CasADi.
"""

from abc import ABC, abstractmethod

import casadi as ca
import numpy as np

from .._checks import finite_array, is_symbolic, positive
from ..errors import ParameterError
from ._ops import as_point, ops_for
from .quadric import closest_point

__all__ = ["Surface", "Plane", "Sphere", "Ellipsoid", "Cylinder", "Quadric", "rotation_matrix"]

_NEWTON_STEPS = 8


def _vector3(name, value):
    if is_symbolic(value):
        if value.shape != (3, 1):
            raise ParameterError(f"{name}: expected a (3, 1) CasADi column, got {value.shape}")
        return value
    return finite_array(name, value, (3,))


def _unit(name, value):
    v = _vector3(name, value)
    if is_symbolic(v):
        return v / ca.norm_2(v)
    n = np.linalg.norm(v)
    if n == 0:
        raise ParameterError(f"{name}: expected a non-zero direction, got {v.tolist()}")
    return v / n


def _rotation(name, value):
    if value is None:
        return np.eye(3)
    if is_symbolic(value):
        return value
    m = finite_array(name, value, (3, 3))
    if not np.allclose(m @ m.T, np.eye(3), atol=1e-9) or np.linalg.det(m) < 0:
        raise ParameterError(f"{name}: expected a proper rotation matrix (R R^T = I, det R = 1)")
    return m


def rotation_matrix(axis, angle):
    """Rotation by ``angle`` (rad) about ``axis`` (Rodrigues' formula), numpy or CasADi.

    Written ``u u^T + cos (I - u u^T) + sin [u]x``: about a coordinate axis every entry is
    then exactly ``cos``, ``sin``, 0 or 1 (``I + sin K + (1 - cos) K^2`` gives
    ``1 - (1 - cos)``, two more operations per entry and a rounding error).
    """
    ops = ops_for(axis, angle)
    if ops.symbolic:
        u = ca.vec(ca.DM(axis)) if not is_symbolic(axis) else axis
        u = u / ca.norm_2(u)
        along = ca.mtimes(u, u.T)
        return along + ca.cos(angle) * (ca.DM.eye(3) - along) + ca.sin(angle) * ca.skew(u)
    u = _unit("axis", axis)
    k = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    along = np.outer(u, u)
    return along + np.cos(angle) * (np.eye(3) - along) + np.sin(angle) * k


class Surface(ABC):
    """A smooth closed or infinite surface given implicitly by ``S(r) = 0``."""

    @abstractmethod
    def implicit(self, r):
        """``S(r)`` at points ``r`` (m): negative inside, zero on the surface, positive outside.

        Dimensionless or in m, depending on the surface.
        """

    @abstractmethod
    def gradient(self, r):
        """Gradient of :meth:`implicit` with respect to ``r``."""

    @abstractmethod
    def signed_distance(self, r):
        """Distance (m) from ``r`` to the surface, negative inside."""

    @abstractmethod
    def closest_point(self, r):
        """The point of the surface closest to ``r`` (m)."""

    def normal(self, r):
        """Unit outward normal of the level set through ``r``."""
        r = as_point(r)
        ops = ops_for(r, *self._params())
        g = self.gradient(r)
        return ops.scale(1.0 / ops.sqrt(ops.dot(g, g)), g)

    def closest_normal(self, r):
        """Unit outward normal of the surface at the point closest to ``r``.

        Spheres, cylinders and planes give it from ``r`` directly, the direction along which
        their distance is measured, written to share its operations with
        :meth:`signed_distance` since the contact model evaluates it at every step.
        """
        return self.normal(self.closest_point(r))

    def as_quadric(self) -> "Quadric":
        """The same surface as ``r^T Q r + 2 p^T r = 1`` with the outward side kept."""
        raise NotImplementedError(f"{type(self).__name__} has no quadric form")

    def _params(self):
        return ()


class Plane(Surface):
    """The plane through ``point`` with outward unit ``normal``."""

    def __init__(self, normal=(0.0, 0.0, 1.0), point=(0.0, 0.0, 0.0)):
        self.normal_vector = _unit("normal", normal)
        self.point = _vector3("point", point)

    def _params(self):
        return (self.normal_vector, self.point)

    def implicit(self, r):
        r = as_point(r)
        ops = ops_for(r, *self._params())
        return ops.dot(r - self._p(ops), self._n(ops))

    def _n(self, ops):
        return ops.asvec(self.normal_vector)

    def _p(self, ops):
        return ops.asvec(self.point)

    def gradient(self, r):
        r = as_point(r)
        ops = ops_for(r, *self._params())
        return ops.broadcast_like(self._n(ops), r)

    def signed_distance(self, r):
        return self.implicit(r)

    def closest_normal(self, r):
        return self.gradient(r)

    def closest_point(self, r):
        r = as_point(r)
        ops = ops_for(r, *self._params())
        return r - ops.scale(self.implicit(r), self._n(ops))

    def as_quadric(self):
        n = np.asarray(self.normal_vector, dtype=float)
        offset = float(n @ np.asarray(self.point, dtype=float))
        if abs(offset) < 1e-12:
            raise ParameterError("plane passes through the origin: no quadric '= 1' form")
        # n.(r - p0) = 0  <=>  (n / (2 n.p0)) . 2r = 1; outward side where S > 0.
        return Quadric(np.zeros((3, 3)), n / (2 * offset), sign=float(np.sign(offset)))


class _RoundSurface(Surface):
    """The points at distance ``radius`` (m) from a core: a point (sphere) or a line (cylinder).

    A subclass gives the offset ``d`` of ``r`` from its nearest core point and that point;
    ``S = |d|^2 / radius^2 - 1`` and the exact distance, projection and normal follow from
    ``d`` alone.
    """

    @abstractmethod
    def _offset(self, r, ops):
        """``r`` minus its nearest core point."""

    @abstractmethod
    def _core_point(self, r, d, ops):
        """The core point nearest ``r``, whose offset is ``d``."""

    def implicit(self, r):
        r = as_point(r)
        ops = ops_for(r, *self._params())
        d = self._offset(r, ops)
        return ops.dot(d, d) / self.radius**2 - 1.0

    def gradient(self, r):
        r = as_point(r)
        ops = ops_for(r, *self._params())
        return ops.scale(2.0 / self.radius**2, self._offset(r, ops))

    def signed_distance(self, r):
        r = as_point(r)
        ops = ops_for(r, *self._params())
        d = self._offset(r, ops)
        return ops.sqrt(ops.dot(d, d)) - self.radius

    def closest_point(self, r):
        r = as_point(r)
        ops = ops_for(r, *self._params())
        d = self._offset(r, ops)
        return self._core_point(r, d, ops) + ops.scale(self.radius / ops.sqrt(ops.dot(d, d)), d)

    def closest_normal(self, r):
        r = as_point(r)
        ops = ops_for(r, *self._params())
        d = self._offset(r, ops)
        return ops.scale(1.0 / ops.sqrt(ops.dot(d, d)), d)


class Sphere(_RoundSurface):
    """Sphere of ``radius`` (m) about ``center`` (m)."""

    def __init__(self, radius, center=(0.0, 0.0, 0.0)):
        self.radius = positive("radius", radius)
        self.center = _vector3("center", center)

    def _params(self):
        return (self.radius, self.center)

    def _offset(self, r, ops):
        return r - ops.asvec(self.center)

    def _core_point(self, r, d, ops):
        return ops.asvec(self.center)

    def support_point(self, direction):
        """The surface point farthest along ``direction`` (where the outward normal is it)."""
        ops = ops_for(direction, *self._params())
        d = ops.asvec(direction)
        return ops.asvec(self.center) + ops.scale(self.radius / ops.sqrt(ops.dot(d, d)), d)

    def as_quadric(self):
        c = np.asarray(self.center, dtype=float)
        s = float(self.radius) ** 2 - c @ c
        if abs(s) < 1e-15:
            raise ParameterError("sphere passes through the origin: no quadric '= 1' form")
        return Quadric(np.eye(3) / s, -c / s, sign=float(np.sign(s)))


class Ellipsoid(Surface):
    """Ellipsoid with ``semi_axes`` (m) along the columns of ``rotation``, about ``center``."""

    def __init__(self, semi_axes, center=(0.0, 0.0, 0.0), rotation=None):
        axes = _vector3("semi_axes", semi_axes)
        if not is_symbolic(axes):
            for i, a in enumerate(axes):
                positive(f"semi_axes[{i}]", a)
        self.semi_axes = axes
        self.center = _vector3("center", center)
        self.rotation = _rotation("rotation", rotation)

    def _params(self):
        return (self.semi_axes, self.center, self.rotation)

    def _to_local(self, r, ops):
        return ops.matvec(self.rotation.T, r - ops.asvec(self.center))

    def _to_world(self, y, ops):
        return ops.matvec(self.rotation, y) + ops.asvec(self.center)

    def _inv_sq(self, ops):
        a = ops.asvec(self.semi_axes)
        return 1.0 / (a * a)

    def implicit(self, r):
        r = as_point(r)
        ops = ops_for(r, *self._params())
        y = self._to_local(r, ops)
        return ops.dot(y * y, self._inv_sq(ops)) - 1.0

    def gradient(self, r):
        r = as_point(r)
        ops = ops_for(r, *self._params())
        y = self._to_local(r, ops)
        return ops.matvec(self.rotation, 2.0 * y * self._inv_sq(ops))

    def _foot(self, r, ops):
        """The point in local coordinates, its closest point and its level ``s``.

        Newton on the Lagrange multiplier t of x_i = y_i a_i^2 / (a_i^2 + t), solving
        sum (x_i / a_i)^2 = 1.
        """
        y = self._to_local(r, ops)
        a = ops.asvec(self.semi_axes)
        a2 = a * a
        grad = 2.0 * y / a2
        s = ops.dot(y * y, 1.0 / a2) - 1.0
        t = 2.0 * s / ops.dot(grad, grad)
        for _ in range(_NEWTON_STEPS):
            den = a2 + _expand(t, ops)
            x = a2 * y / den
            f = ops.dot(x * x, 1.0 / a2) - 1.0
            df = -2.0 * ops.dot(x * x, 1.0 / (a2 * den))
            t = t - f / df
        return y, a2 * y / (a2 + _expand(t, ops)), s

    def signed_distance(self, r):
        r = as_point(r)
        ops = ops_for(r, *self._params())
        y, x, s = self._foot(r, ops)
        d = y - x
        return ops.sign(s) * ops.sqrt(ops.dot(d, d))

    def closest_point(self, r):
        r = as_point(r)
        ops = ops_for(r, *self._params())
        _, x, _ = self._foot(r, ops)
        return self._to_world(x, ops)

    def support_point(self, direction):
        """The surface point whose outward normal is ``direction``."""
        ops = ops_for(direction, *self._params())
        d_local = ops.matvec(self.rotation.T, ops.asvec(direction))
        a = ops.asvec(self.semi_axes)
        ad = a * d_local
        y = ops.scale(1.0 / ops.sqrt(ops.dot(ad, ad)), a * ad)
        return self._to_world(y, ops)

    def as_quadric(self):
        rot = np.asarray(self.rotation, dtype=float)
        c = np.asarray(self.center, dtype=float)
        m = rot @ np.diag(1.0 / np.asarray(self.semi_axes, dtype=float) ** 2) @ rot.T
        # (r-c)^T M (r-c) = 1  <=>  r^T M r - 2 (M c)^T r = 1 - c^T M c =: s
        s = 1.0 - c @ m @ c
        if abs(s) < 1e-15:
            raise ParameterError("ellipsoid passes through the origin: no quadric '= 1' form")
        return Quadric(m / s, -(m @ c) / s, sign=float(np.sign(s)))


class Cylinder(_RoundSurface):
    """Infinite circular cylinder of ``radius`` (m) about a line.

    The line runs through ``point`` (m) along the unit vector ``axis``.
    """

    def __init__(self, radius, axis=(0.0, 0.0, 1.0), point=(0.0, 0.0, 0.0)):
        self.radius = positive("radius", radius)
        self.axis = _unit("axis", axis)
        self.point = _vector3("point", point)

    def _params(self):
        return (self.radius, self.axis, self.point)

    def _offset(self, r, ops):
        d = r - ops.asvec(self.point)
        u = ops.asvec(self.axis)
        return d - ops.scale(ops.dot(d, u), u)

    def _core_point(self, r, d, ops):
        return r - d

    def as_quadric(self):
        u = np.asarray(self.axis, dtype=float)
        c = np.asarray(self.point, dtype=float)
        m = (np.eye(3) - np.outer(u, u)) / float(self.radius) ** 2
        s = 1.0 - c @ m @ c
        if abs(s) < 1e-15:
            raise ParameterError("cylinder passes through the origin: no quadric '= 1' form")
        return Quadric(m / s, -(m @ c) / s, sign=float(np.sign(s)))


class Quadric(Surface):
    """General quadric ``sign * (r^T Q r + 2 p^T r - 1) = 0`` (the paper's eq. 6).

    ``sign`` (+1 or -1) says which side is outside: ``S > 0`` there.
    """

    def __init__(self, Q, p, sign=1.0):
        if is_symbolic(Q) or is_symbolic(p):
            self.Q, self.p = Q, p
        else:
            q = finite_array("Q", Q, (3, 3))
            if not np.allclose(q, q.T, atol=1e-12 * max(1.0, np.abs(q).max())):
                raise ParameterError("Q: expected a symmetric 3x3 matrix")
            self.Q, self.p = 0.5 * (q + q.T), finite_array("p", p, (3,))
        if sign not in (1.0, -1.0, 1, -1):
            raise ParameterError(f"sign: expected +1 or -1, got {sign!r}")
        self.sign = float(sign)

    def _params(self):
        return (self.Q, self.p)

    def implicit(self, r):
        r = as_point(r)
        ops = ops_for(r, *self._params())
        return self.sign * (ops.dot(r, ops.matvec(self.Q, r)) + 2.0 * ops.dot(ops.asvec(self.p), r)
                            - 1.0)

    def gradient(self, r):
        r = as_point(r)
        ops = ops_for(r, *self._params())
        return self.sign * 2.0 * (ops.matvec(self.Q, r) + ops.asvec(self.p))

    def signed_distance(self, r):
        r = as_point(r)
        ops = ops_for(r, *self._params())
        d = r - closest_point(self.Q, self.p, r, ops)
        return ops.sign(self.implicit(r)) * ops.sqrt(ops.dot(d, d))

    def closest_point(self, r):
        r = as_point(r)
        return closest_point(self.Q, self.p, r, ops_for(r, *self._params()))

    def as_quadric(self):
        return self


def _expand(t, ops):
    """Broadcast a per-point scalar against the coordinate axis."""
    return t if ops.symbolic else np.asarray(t)[..., None]
