"""A quadric (3-D) or conic (2-D) estimate and what is read from it: ``Q``, ``p``, principal
radii, the shape and its semi-axes."""

import functools
from dataclasses import dataclass

import numpy as np

from ..errors import ITSenseError, ParameterError
from ._frame import Frame
from ._layout import Layout, tangent_bases

__all__ = ["QuadricEstimate", "QuadricShape"]

# |curvature| below this (in units of 1 / frame scale) counts as flat: radius reported inf.
_FLAT = 1e-8
_PROJECTION_STEPS = 30
_FEW_POINTS = 16  # a numpy step of _foot costs about as much as sixteen points in floats


@dataclass(frozen=True)
class QuadricShape:
    """Classification of a conic or quadric and its principal frame.

    Attributes
    ----------
    kind : str
        2-D: ``"ellipse"``, ``"hyperbola"``, ``"parabola"``, ``"parallel lines"``,
        ``"line"``, ``"empty"``. 3-D: ``"ellipsoid"``, ``"hyperboloid"``, ``"paraboloid"``,
        ``"cylinder"`` (elliptic), ``"hyperbolic cylinder"``, ``"parabolic cylinder"``,
        ``"parallel planes"``, ``"plane"``, ``"empty"``.
    center : numpy.ndarray
        Centre (m) in the user's frame; along a flat direction, the point nearest the
        internal frame's origin.
    axes : numpy.ndarray
        Principal directions as columns.
    semi_axes : numpy.ndarray
        Semi-axis (m) along each column of ``axes``: positive for a real axis, negative
        (minus the modulus) for an imaginary one, inf along a flat direction.
    """

    kind: str
    center: np.ndarray
    axes: np.ndarray
    semi_axes: np.ndarray


_KINDS = {  # (dim, number of flat directions, parabolic) -> names by the number of real axes
    (2, 0, False): {2: "ellipse", 1: "hyperbola", 0: "empty"},
    (2, 1, False): {1: "parallel lines", 0: "empty"},
    (2, 1, True): "parabola",
    (2, 2, True): "line",
    (3, 0, False): {3: "ellipsoid", 2: "hyperboloid", 1: "hyperboloid", 0: "empty"},
    (3, 1, False): {2: "cylinder", 1: "hyperbolic cylinder", 0: "empty"},
    (3, 1, True): "paraboloid",
    (3, 2, False): {1: "parallel planes", 0: "empty"},
    (3, 2, True): "parabolic cylinder",
    (3, 3, True): "plane",
}


class QuadricEstimate:
    """The estimated surface ``S(r) = r^T Q r + 2 p^T r - 1 = 0`` (eq. 6).

    Built by :class:`~itsense_cosim.estimation.QuadricEstimator` and
    :func:`~itsense_cosim.estimation.fit_quadric`; internally it holds the parameters in the
    estimation frame (see ``_frame``), which stays valid even when the surface passes
    through the origin of the user's frame.

    Attributes
    ----------
    dim : int
        2 or 3.
    excitation : float
        Smallest over largest eigenvalue of the equilibrated information matrix of the
        data (dimensionless; 0 means some parameter is not determined at all).
    determined : bool
        Whether ``excitation`` reached the estimator's ``min_excitation``.
    n_samples : int
        Number of measurements behind the estimate.
    anchor : numpy.ndarray
        A measured point (the last one) where :meth:`equivalent_radius` looks by default (m).
    """

    def __init__(self, layout: Layout, frame: Frame, theta: np.ndarray, orientation: float,
                 *, excitation: float, determined: bool, n_samples: int, anchor: np.ndarray):
        self._layout, self._frame = layout, frame
        self._q, self._p = layout.unpack(theta)
        self._orientation = 1.0 if orientation >= 0 else -1.0
        self.dim = layout.dim
        self.excitation = float(excitation)
        self.determined = bool(determined)
        self.n_samples = int(n_samples)
        self.anchor = np.array(anchor, dtype=float)

    def homogeneous(self) -> tuple[np.ndarray, np.ndarray, float]:
        """``(A, b, c)`` with ``r^T A r + 2 b^T r + c = 0`` (r in m), positive outside.

        Always finite, unlike :attr:`Q` and :attr:`p`.
        """
        a, b, c = self._frame.homogeneous(self._q, self._p)
        s = self._orientation
        return s * a, s * b, s * c

    def _user_form(self) -> tuple[np.ndarray, np.ndarray, float]:
        a, b, c = self._frame.homogeneous(self._q, self._p)
        c0, scale = self._frame.center, self._frame.scale
        size = abs(c0 @ self._q @ c0) / scale**2 + 2.0 * abs(self._p @ c0) / scale + 1.0
        if abs(c) <= 1e-12 * size:
            raise ITSenseError("the estimated surface passes through the origin of the user's "
                               "frame: Q and p are unbounded there; use homogeneous()")
        return a / -c, b / -c, float(np.sign(-c)) * self._orientation

    @property
    def Q(self) -> np.ndarray:  # noqa: N802 (the paper's symbol)
        """``Q`` of eq. 6 in the user's frame (1/m^2)."""
        return self._user_form()[0]

    @property
    def p(self) -> np.ndarray:
        """``p`` of eq. 6 in the user's frame (1/m)."""
        return self._user_form()[1]

    @property
    def sign(self) -> float:
        """+1 or -1: ``sign * S(r) > 0`` on the outward side, as in geometry's Quadric."""
        return self._user_form()[2]

    def as_surface(self):
        """The estimate as an :class:`itsense_cosim.geometry.Quadric` (3-D only)."""
        from ..geometry import Quadric

        if self.dim != 3:
            raise ParameterError("as_surface: only a 3-D estimate is a geometry surface")
        q, p, sign = self._user_form()
        return Quadric(q, p, sign=sign)

    def _internal_point(self, name, point) -> np.ndarray:
        try:
            r = np.asarray(point, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"{name}: expected numbers, got {point!r}") from exc
        if r.shape[-1:] != (self.dim,) or not np.all(np.isfinite(r)):
            raise ParameterError(f"{name}: expected finite points of shape (..., {self.dim}), "
                                 f"got shape {r.shape}")
        return self._frame.to_internal(r)

    def sampson_distance(self, points) -> np.ndarray:
        """First-order distance ``S / |grad S|`` (m) of ``points`` to the estimated surface,
        positive outside."""
        u = self._internal_point("points", points)
        g = u @ self._q + self._p
        s = np.einsum("...i,...i->...", u, g + self._p) - 1.0
        return self._orientation * self._frame.scale * s / (2.0 * np.linalg.norm(g, axis=-1))

    def principal_radii(self, point=None) -> np.ndarray:
        """Principal radii of curvature (m) of the estimated surface near ``point``.

        The point is first moved onto the surface along the gradient. Radii are ordered from
        the most curved direction; positive where the surface bends away from the outward
        normal (a convex object), negative where it is concave, inf along a flat direction.

        Parameters
        ----------
        point : array_like, optional
            A point on or near the surface (m), shape ``(dim,)``; default :attr:`anchor`.

        Returns
        -------
        numpy.ndarray
            One radius in 2-D, two in 3-D.
        """
        u = self._internal_point("point", self.anchor if point is None else point)
        radii, failure = curvature_radii(self._q, self._p, self._orientation,
                                         self._frame.scale, u)
        if np.any(failure > 0):
            raise ParameterError(_FAILURES[int(np.max(failure))])
        return radii

    def equivalent_radius(self, point=None) -> float:
        """Radius (m) of the circle (2-D) or of the most curved direction (3-D) at ``point``:
        the magnitude of the smallest principal radius there, which is the radius of a
        circle, sphere or circular cylinder. Default point: :attr:`anchor`."""
        return float(np.abs(self.principal_radii(point)[0]))

    def shape(self) -> QuadricShape:
        """Classify the estimate and give its centre, principal axes and semi-axes."""
        lam, vec = np.linalg.eigh(self._q)
        flat = np.abs(lam) <= _FLAT * max(np.abs(lam).max(), _FLAT)
        along = vec.T @ self._p
        centre = -vec[:, ~flat] @ (along[~flat] / lam[~flat])
        level = 1.0 - self._p @ centre  # the centred form is sum lam y^2 + 2 p_flat.y = level
        parabolic = bool(np.any(np.abs(along[flat]) > _FLAT))
        semi = np.full(self.dim, np.inf)
        ratio = level / np.where(flat, 1.0, lam)
        semi[~flat] = np.sign(ratio[~flat]) * np.sqrt(np.abs(ratio[~flat])) * self._frame.scale
        names = _KINDS.get((self.dim, int(flat.sum()), parabolic), "empty")
        kind = names if isinstance(names, str) else names.get(int(np.sum(semi[~flat] > 0)),
                                                              "empty")
        return QuadricShape(kind, self._frame.center + self._frame.scale * centre, vec, semi)


_FAILURES = {1: "point: the gradient of the estimate vanishes there (a centre of the quadric), "
                "no surface nearby",
             2: "point: too far from the estimated surface to project on it"}


def curvature_radii(q, p, orientation, scale, u) -> tuple[np.ndarray, np.ndarray]:
    """Principal radii (m) near internal points ``u`` of internal quadrics ``(q, p)``, as
    :meth:`QuadricEstimate.principal_radii`; for stacks (leading axes) of both at once.

    Parameters
    ----------
    q, p : numpy.ndarray
        Shapes ``(..., dim, dim)`` and ``(..., dim)``.
    orientation : float or numpy.ndarray
        +1 or -1 (shape ``(...)``): the sign that makes the quadric positive outside.
    scale : float
        Unit length of the internal frame (m).
    u : numpy.ndarray
        Points near the surfaces, internal coordinates, shape ``(..., dim)``.

    Returns
    -------
    radii : numpy.ndarray
        Shape ``(..., dim - 1)``, NaN where ``failure`` is not 0.
    failure : numpy.ndarray
        0, or the key in :data:`_FAILURES` of why a point has no radii (-1: not finite).
    """
    u, failure = _foot(q, p, u)
    g = np.einsum("...ij,...j->...i", q, u) + p
    norm = np.sqrt(np.einsum("...i,...i->...", g, g))
    # A NaN or inf in q or u makes g so; failed points get a harmless stand-in, since
    # eigvalsh would raise on NaN for the whole stack.
    failure = np.where((failure == 0) & ~(np.isfinite(norm) & (norm > 0)), -1, failure)
    bad = failure != 0
    dim = u.shape[-1]
    if np.any(bad):
        g = np.where(bad[..., None], np.eye(dim)[0], g)
        norm = np.where(bad, 1.0, norm)
        q = np.where(bad[..., None, None], np.eye(dim), q)
    tangents = tangent_bases((g / norm[..., None]).reshape(-1, dim)).reshape(
        g.shape + (dim - 1,))
    # Shape operator: Hessian 2Q over |grad S| = 2|g|, projected on the tangent plane.
    curv = np.linalg.eigvalsh(np.swapaxes(tangents, -1, -2) @ q @ tangents) * (
        orientation / norm)[..., None]
    curv = np.take_along_axis(curv, np.argsort(-np.abs(curv), axis=-1), -1)
    flat = np.abs(curv) <= _FLAT
    radii = np.where(flat, np.inf, scale / np.where(flat, 1.0, curv))
    return np.where(bad[..., None], np.nan, radii), failure


def _foot(q, p, u):
    """Points of the surfaces near ``u``: Newton steps along the gradient (stacks as in
    :func:`curvature_radii`); and the failure codes. Once some points have settled, the
    steps go on with the others only: one that never converges would otherwise cost every
    step for all.

    In 2-D the last :data:`_FEW_POINTS` go on one by one in Python floats (:func:`_settle`):
    a point that never converges (an estimate with no surface near it) would take its thirty
    steps in numpy calls on arrays of one, which cost seventy times its arithmetic. The
    floats' two-term sums round as einsum's do, in whatever order it adds; three terms it
    pairs its own way, so that in 3-D the points stay in numpy to the end.
    """
    lead, dim = u.shape[:-1], u.shape[-1]
    q = np.broadcast_to(q, lead + (dim, dim)).reshape(-1, dim, dim)
    p = np.broadcast_to(p, lead + (dim,)).reshape(-1, dim)
    u = np.array(u, dtype=float).reshape(-1, dim)
    failure = np.zeros(len(u), dtype=int)
    todo, qt, pt, ut = np.arange(len(u)), q, p, u
    few, steps = _FEW_POINTS if dim == 2 else 0, 0
    while len(todo) > few and steps < _PROJECTION_STEPS:
        g = np.einsum("kij,kj->ki", qt, ut) + pt
        gp = g + pt
        s = np.einsum("ki,ki->k", ut, gp) - 1.0
        gg = np.einsum("ki,ki->k", g, g)
        vanish = gg == 0.0
        ut = ut - (s / (2.0 * np.where(vanish, 1.0, gg)))[:, None] * g  # g = 0: stays
        going = ~vanish & ~(np.abs(s) <= 1e-15 * (1.0 + np.abs(np.einsum("ki,ki->k", ut, gp))))
        steps += 1
        if going.all():
            continue
        u[todo] = ut
        failure[todo[vanish]] = 1
        todo, qt, pt, ut, s = todo[going], qt[going], pt[going], ut[going], s[going]
    u[todo] = ut
    if steps == _PROJECTION_STEPS:
        failure[todo[np.abs(s) > 1e-9]] = 2
    elif len(todo):
        feet, codes = zip(*map(functools.partial(_settle, steps=_PROJECTION_STEPS - steps),
                               qt.tolist(), pt.tolist(), ut.tolist()), strict=True)
        u[todo], failure[todo] = feet, codes
    return u.reshape(lead + (dim,)), failure.reshape(lead)


def _settle(q, p, u, steps: int):
    """The Newton steps of :func:`_foot` for one 2-D point in floats (``q`` as rows, ``p`` and
    ``u`` as lists), at most ``steps`` of them (at least one): the point and its failure
    code."""
    (q00, q01), (q10, q11) = q
    (p0, p1), (u0, u1) = p, u
    for _ in range(steps):
        g0, g1 = q00 * u0 + q01 * u1 + p0, q10 * u0 + q11 * u1 + p1
        gp0, gp1 = g0 + p0, g1 + p1
        s = u0 * gp0 + u1 * gp1 - 1.0
        gg = g0 * g0 + g1 * g1
        step = s / (2.0 * (gg or 1.0))  # g = 0: stays
        u0, u1 = u0 - step * g0, u1 - step * g1
        if gg == 0.0:
            return [u0, u1], 1
        if abs(s) <= 1e-15 * (1.0 + abs(u0 * gp0 + u1 * gp1)):
            return [u0, u1], 0
    return [u0, u1], 2 if abs(s) > 1e-9 else 0
