"""Quadric geometry for numpy stacks: tangent bases, projection, curvature and kind.

Tangent bases, projection onto a quadric, principal curvatures and radii, and the kind of
a quadric, for numpy stacks of points and surfaces, in one place.

A quadric is a form ``r^T A r + 2 b^T r + c = 0`` (the paper's eq. 6 is ``A = Q``,
``b = p``, ``c = -1``), in whatever length unit its coefficients are given; lengths come
out in that unit. Two projections serve different contracts: :func:`closest_point` is the
exact closest point, for numpy or CasADi (the surfaces and the plant), and
:func:`project_on` moves a point onto the surface along the gradient, which is cheap for
stacks and what curvature at a measured point needs.
"""

import functools
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["FLAT_RADIUS", "ROUND_TOLERANCE", "QuadricShape", "classify_radii",
           "closest_point", "curvature_radii", "principal_frame", "project_on",
           "quadric_shape", "row_norms", "tangent_bases"]

FLAT_RADIUS = 0.3
"""A principal radius (m) beyond this counts as flat in :func:`classify_radii`. The goal of
0.5 mm on a 19 mm radius is a curvature error of 0.5e-3 / 0.019^2 = 1.4 1/m, so an
estimated flat direction is expected beyond about 0.7 m; 0.3 m (3.3 1/m) leaves twice that
margin and is still far above the 50 mm radii the finger explores."""

ROUND_TOLERANCE = 0.1
"""Two principal radii within this fraction of the larger count as equal (a sphere) in
:func:`classify_radii`: twice the 5 % that a 0.5 mm error on two 20 mm radii can make, well
under the 30-50 % the ellipsoid scenario's radii differ by."""

_CLOSEST_STEPS = 8
_PROJECTION_STEPS = 30
# Below this many points a 2-D projection goes on in Python floats: a numpy step costs about
# as much as that many points stepped in floats.
_FEW_POINTS = 16
# |curvature| below this, in the form's inverse length unit, counts as flat in
# curvature_radii (whose forms are scaled to unit length).
_FLAT = 1e-8
# principal_frame's forms are in metres: round-off leaves a flat direction a curvature of
# about 1e-16 |A| / |g|, so its flat test is relative to that.
_FLAT_RELATIVE = 1e-9


# -- tangent bases ------------------------------------------------------------------------

def tangent_bases(normals: np.ndarray) -> np.ndarray:
    """Orthonormal bases of the tangent lines or planes of unit vectors ``normals``.

    In 3-D the first tangent is ``n`` crossed with the axis least aligned with it (never
    parallel to it), the second ``n`` crossed with the first.

    Parameters
    ----------
    normals : numpy.ndarray
        Unit vectors, shape ``(N, dim)``.

    Returns
    -------
    numpy.ndarray
        Shape ``(N, dim, dim - 1)``, the tangents as columns.
    """
    if normals.shape[1] == 2:
        return np.stack([-normals[:, 1], normals[:, 0]], 1)[:, :, None]
    k = np.argmin(np.abs(normals), axis=1)
    t1 = _cross(normals, np.eye(3)[k])
    t1 /= row_norms(t1)[:, None]
    return np.stack([t1, _cross(normals, t1)], 2)


def row_norms(a: np.ndarray) -> np.ndarray:
    """The Euclidean norm of each row of ``a``, its squares added in order.

    einsum may fuse the squares; the compiled loop's estimators
    (:mod:`~itsense_cosim.scenarios.loop_estimators`) add them in order, and so does this.
    """
    squares = a[:, 0] * a[:, 0]
    for k in range(1, a.shape[1]):
        squares = squares + a[:, k] * a[:, k]
    return np.sqrt(squares)


def _cross(a, b):
    # Row-wise a x b, spelled out: numpy.cross has a large overhead on the few rows of one
    # update.
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], 1)


# -- projection ---------------------------------------------------------------------------

def closest_point(q, p, r, ops):
    """The point of ``r^T Q r + 2 p^T r = 1`` closest to ``r``.

    Newton steps, a fixed number of them, on the Lagrange multiplier ``t`` of
    ``(I + t Q) x = r - t p``.

    Parameters
    ----------
    q, p : numpy.ndarray or casadi.SX or casadi.MX
        ``Q`` (3 x 3, 1/L^2) and ``p`` (3, 1/L) for the length unit L of the form.
    r : numpy.ndarray or casadi.SX or casadi.MX
        Points (L), numpy ``(3,)`` or ``(N, 3)``, or a CasADi ``(3, 1)`` column.
    ops : object
        The array operations of :func:`~._ops.ops_for` for the arguments.

    Returns
    -------
    numpy.ndarray or casadi.SX or casadi.MX
        The closest points (L), shaped as ``r``.
    """
    p = ops.asvec(p)

    def raw(x):
        return ops.dot(x, ops.matvec(q, x)) + 2.0 * ops.dot(p, x) - 1.0

    half_grad = ops.matvec(q, r) + p
    t = raw(r) / (2.0 * ops.dot(half_grad, half_grad))
    for _ in range(_CLOSEST_STEPS):
        m = ops.shifted_identity(t, q)
        x = ops.solve(m, r - ops.scale(t, p))
        h = ops.matvec(q, x) + p
        dx = -ops.solve(m, h)
        t = t - raw(x) / (2.0 * ops.dot(h, dx))
    return ops.solve(ops.shifted_identity(t, q), r - ops.scale(t, p))


def _foot(q, p, u, c=-1.0):
    """Points of ``u^T q u + 2 p^T u + c = 0`` near ``u`` and their failure codes.

    Newton steps along the gradient, for stacks (leading axes) of forms and points. The
    failure code is 0 when the point settled, 1 where the gradient vanishes, 2 when it has
    not settled after the last step.

    Once some points have settled the steps go on with the others only, so that one that
    never converges does not cost every step for all. In 2-D the last :data:`_FEW_POINTS`
    go on one by one in Python floats (:func:`_settle`): on arrays of a few points numpy's
    calls cost more than the arithmetic. The floats' two-term sums round as einsum's do, in
    whatever order it adds; three terms it pairs its own way, so that in 3-D the points
    stay in numpy to the end.
    """
    lead, dim = u.shape[:-1], u.shape[-1]
    q = np.broadcast_to(q, lead + (dim, dim)).reshape(-1, dim, dim)
    p = np.broadcast_to(p, lead + (dim,)).reshape(-1, dim)
    c = np.broadcast_to(np.asarray(c, dtype=float), lead).reshape(-1)
    u = np.array(u, dtype=float).reshape(-1, dim)
    failure = np.zeros(len(u), dtype=int)
    todo, qt, pt, ct, ut = np.arange(len(u)), q, p, c, u
    few, steps = _FEW_POINTS if dim == 2 else 0, 0
    while len(todo) > few and steps < _PROJECTION_STEPS:
        g = np.einsum("kij,kj->ki", qt, ut) + pt
        gp = g + pt
        s = np.einsum("ki,ki->k", ut, gp) + ct
        gg = np.einsum("ki,ki->k", g, g)
        vanish = gg == 0.0
        # settled: the residual is round-off of the terms it sums, at the same point (a
        # point beside a centre is flung far; its own terms there would excuse any residual)
        going = ~vanish & ~(np.abs(s) <= 1e-15 * (1.0 + np.abs(np.einsum("ki,ki->k", ut, gp))))
        ut = ut - (s / (2.0 * np.where(vanish, 1.0, gg)))[:, None] * g  # g = 0: stays
        steps += 1
        if going.all():
            continue
        u[todo] = ut
        failure[todo[vanish]] = 1
        todo, qt, pt, ct, ut, s = (todo[going], qt[going], pt[going], ct[going], ut[going],
                                   s[going])
    u[todo] = ut
    if steps == _PROJECTION_STEPS:
        failure[todo[np.abs(s) > 1e-9]] = 2
    elif len(todo):
        feet, codes = zip(*map(functools.partial(_settle, steps=_PROJECTION_STEPS - steps),
                               qt.tolist(), pt.tolist(), ct.tolist(), ut.tolist()),
                          strict=True)
        u[todo], failure[todo] = feet, codes
    return u.reshape(lead + (dim,)), failure.reshape(lead)


def _settle(q, p, c, u, steps: int):
    """The Newton steps of :func:`_foot` for one 2-D point in Python floats.

    ``q`` is given as rows, ``p`` and ``u`` as lists, ``c`` as a float; at most ``steps``
    steps are taken (at least one). Returns the point and its failure code.
    """
    (q00, q01), (q10, q11) = q
    (p0, p1), (u0, u1) = p, u
    for _ in range(steps):
        g0, g1 = q00 * u0 + q01 * u1 + p0, q10 * u0 + q11 * u1 + p1
        gp0, gp1 = g0 + p0, g1 + p1
        terms = u0 * gp0 + u1 * gp1
        s = terms + c
        gg = g0 * g0 + g1 * g1
        step = s / (2.0 * (gg or 1.0))  # g = 0: stays
        u0, u1 = u0 - step * g0, u1 - step * g1
        if gg == 0.0:
            return [u0, u1], 1
        if abs(s) <= 1e-15 * (1.0 + abs(terms)):
            return [u0, u1], 0
    return [u0, u1], 2 if abs(s) > 1e-9 else 0


def project_on(form, points, max_move=math.inf):
    """``points`` moved onto ``r^T A r + 2 b^T r + c = 0`` by Newton steps along the gradient.

    Parameters
    ----------
    form : tuple
        ``(A, b, c)``: shapes ``(dim, dim)``, ``(dim,)`` and a float (units 1/L^2, 1/L, 1
        for a length unit L, m for the scenarios' forms).
    points : numpy.ndarray
        Points (L), shape ``(dim,)`` or ``(N, dim)``.
    max_move : float
        Largest accepted distance (L) from a point to its projection.

    Returns
    -------
    numpy.ndarray or None
        For one point, its projection, or None when the projection fails or would move it
        more than ``max_move``. For ``N`` points, shape ``(N, dim)``, NaN in those rows.
    """
    a, b, c = form
    r = np.asarray(points, dtype=float)
    foot, failure = _foot(a, b, r, c)
    moved = np.linalg.norm(foot - r, axis=-1)
    good = (failure == 0) & (moved <= max_move)
    if r.ndim == 1:
        return foot if good else None
    return np.where(good[:, None], foot, np.nan)


# -- curvature ----------------------------------------------------------------------------

def _curvatures(a, g, norm, sign, directions=False):
    """Principal curvatures of forms ``a`` at points of half gradient ``g``, most curved first.

    For stacks: the shape operator, the Hessian ``2 a`` over ``|grad| = 2 |g|`` (``norm``
    is ``|g|``), on the tangent plane (:func:`tangent_bases`), times ``sign``; with
    ``directions``, also the principal directions as columns.
    """
    dim = g.shape[-1]
    tangents = tangent_bases((g / norm[..., None]).reshape(-1, dim)).reshape(
        g.shape + (dim - 1,))
    operator = np.swapaxes(tangents, -1, -2) @ a @ tangents
    if directions:
        curv, vec = np.linalg.eigh(operator)
    else:
        curv, vec = np.linalg.eigvalsh(operator), None
    curv = curv * (sign / norm)[..., None]
    order = np.argsort(-np.abs(curv), axis=-1)
    curv = np.take_along_axis(curv, order, -1)
    if directions:
        vec = tangents @ np.take_along_axis(vec, order[..., None, :], -1)
    return curv, vec


def curvature_radii(q, p, orientation, scale, u) -> tuple[np.ndarray, np.ndarray]:
    """Principal radii near points ``u`` of quadrics ``u^T q u + 2 p^T u = 1``.

    Forms and points are given in units of ``scale``, for stacks (leading axes) of both at
    once. The points are first moved onto the surfaces along the gradient. Radii are ordered
    from the most curved direction; positive where the surface bends away from the outward
    normal (a convex object), negative where it is concave, inf along a flat direction.

    Parameters
    ----------
    q, p : numpy.ndarray
        Shapes ``(..., dim, dim)`` and ``(..., dim)``.
    orientation : float or numpy.ndarray
        +1 or -1 (shape ``(...)``): the sign that makes the quadric positive outside.
    scale : float
        Unit length of ``u`` (m).
    u : numpy.ndarray
        Points near the surfaces, in units of ``scale``, shape ``(..., dim)``.

    Returns
    -------
    radii : numpy.ndarray
        Radii (m), shape ``(..., dim - 1)``, NaN where ``failure`` is not 0.
    failure : numpy.ndarray
        0, or why a point has no radii: 1, the gradient vanishes at its projection (a
        centre of the quadric); 2, it is too far from the surface to project on it; -1,
        not finite.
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
    curv = _curvatures(q, g, norm, orientation)[0]
    flat = np.abs(curv) <= _FLAT
    radii = np.where(flat, np.inf, scale / np.where(flat, 1.0, curv))
    return np.where(bad[..., None], np.nan, radii), failure


def principal_frame(form, point):
    """Principal radii, directions and outward normal of a quadric at a point on it.

    Parameters
    ----------
    form : tuple
        ``(A, b, c)`` of ``r^T A r + 2 b^T r + c = 0`` in metres, positive outside.
    point : numpy.ndarray
        A point of the surface (m), shape ``(3,)``.

    Returns
    -------
    radii : numpy.ndarray
        The two principal radii (m), most curved first; positive where the surface bends
        away from the outward normal (convex), inf along a flat direction.
    directions : numpy.ndarray
        The principal directions as the columns of a 3 x 2 matrix.
    normal : numpy.ndarray
        The outward unit normal.
    """
    a, b, _ = form
    g = a @ point + b
    norm = np.linalg.norm(g)
    curv, directions = _curvatures(a, g, np.asarray(norm), 1.0, directions=True)
    radii = np.full(curv.shape, np.inf)
    curved = np.abs(curv) > _FLAT_RELATIVE * np.linalg.norm(a) / norm
    radii[curved] = 1.0 / curv[curved]
    return radii, directions, g / norm


# -- kinds --------------------------------------------------------------------------------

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
        Centre (length unit of the form; m from an estimate); along a flat direction, the
        point nearest the origin of the form.
    axes : numpy.ndarray
        Principal directions as columns.
    semi_axes : numpy.ndarray
        Semi-axis (length unit of the form) along each column of ``axes``: positive for a
        real axis, negative (minus the modulus) for an imaginary one, inf along a flat
        direction.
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


def quadric_shape(q: np.ndarray, p: np.ndarray) -> QuadricShape:
    """The kind, centre, principal axes and semi-axes of ``u^T q u + 2 p^T u = 1``.

    This is the whole quadric's kind, from the eigenvalues of ``q``;
    :func:`classify_radii` is the local kind at a point, from its principal radii.

    Parameters
    ----------
    q : numpy.ndarray
        The form's matrix, shape ``(dim, dim)`` (1/L^2 for the length unit L of ``u``).
    p : numpy.ndarray
        The form's linear term, shape ``(dim,)`` (1/L).

    Returns
    -------
    QuadricShape
        The kind, centre (L), principal axes and semi-axes (L).
    """
    dim = len(p)
    lam, vec = np.linalg.eigh(q)
    flat = np.abs(lam) <= _FLAT * max(np.abs(lam).max(), _FLAT)
    along = vec.T @ p
    centre = -vec[:, ~flat] @ (along[~flat] / lam[~flat])
    level = 1.0 - p @ centre  # the centred form is sum lam y^2 + 2 p_flat.y = level
    parabolic = bool(np.any(np.abs(along[flat]) > _FLAT))
    semi = np.full(dim, np.inf)
    ratio = level / np.where(flat, 1.0, lam)
    semi[~flat] = np.sign(ratio[~flat]) * np.sqrt(np.abs(ratio[~flat]))
    names = _KINDS.get((dim, int(flat.sum()), parabolic), "empty")
    kind = names if isinstance(names, str) else names.get(int(np.sum(semi[~flat] > 0)),
                                                          "empty")
    return QuadricShape(kind, centre, vec, semi)


def classify_radii(radii) -> str:
    """The surface kind at a point from its two principal radii (m).

    ``radii`` are the two principal radii (m), as from :func:`curvature_radii`:
    ``"plane"`` (both beyond :data:`FLAT_RADIUS`), ``"cylinder"`` (one), ``"sphere"``
    (equal within :data:`ROUND_TOLERANCE`), ``"ellipsoid"`` (both bending the same way),
    else ``"hyperboloid"`` (a saddle); ``"unknown"`` while a radius is NaN.

    The test is local on purpose: from a patch a few millimetres wide the two tangent
    curvatures are determined first, the extent along the normal (the third semi-axis of
    :func:`quadric_shape`) only through how the curvature varies over the patch, much
    later.
    """
    r = np.asarray(radii, dtype=float)
    if np.any(np.isnan(r)):
        return "unknown"
    flat = np.abs(r) > FLAT_RADIUS
    if flat.all():
        return "plane"
    if flat.any():
        return "cylinder"
    if np.sign(r[0]) != np.sign(r[1]):
        return "hyperboloid"
    if abs(abs(r[0]) - abs(r[1])) <= ROUND_TOLERANCE * max(abs(r[0]), abs(r[1])):
        return "sphere"
    return "ellipsoid"
