"""Surfaces: numpy and CasADi paths agree; distances against closed forms and brute force."""

import casadi as ca
import numpy as np
import pytest

from itsense_cosim.geometry import Cylinder, Ellipsoid, Plane, Quadric, Sphere, rotation_matrix

ROT = rotation_matrix([1.0, 2.0, 0.5], 0.7)
QUADRIC_SOURCE = Ellipsoid([0.02, 0.015, 0.01], center=[0.05, 0.0, 0.01])
SURFACES = {
    "plane": Plane(normal=[0.2, -0.3, 1.0], point=[0.01, 0.02, -0.03]),
    "sphere": Sphere(0.01, center=[0.002, -0.001, 0.003]),
    "ellipsoid": Ellipsoid([0.012, 0.008, 0.01], center=[0.001, 0.002, -0.002], rotation=ROT),
    "cylinder": Cylinder(0.019, axis=[0.1, 0.0, 1.0], point=[0.05, 0.01, 0.0]),
    "quadric": QUADRIC_SOURCE.as_quadric(),
}


def _on_surface(surface, rng, n):
    """Random surface points, drawn without the method under test: closed-form projections
    for plane, sphere and cylinder, scaled unit vectors for the ellipsoids."""
    if surface is SURFACES["quadric"]:
        surface = QUADRIC_SOURCE
    if isinstance(surface, Ellipsoid):
        u = rng.normal(size=(n, 3))
        local = np.asarray(surface.semi_axes) * u / np.linalg.norm(u, axis=1, keepdims=True)
        return local @ np.asarray(surface.rotation).T + surface.center
    return surface.closest_point(rng.normal(scale=0.02, size=(n, 3)))


def _near_surface_points(surface, rng, n=40, spread=0.002):
    """Random points within `spread` (m) of the surface, along its normal."""
    foot = _on_surface(surface, rng, n)
    return foot + rng.uniform(-spread, spread, size=(n, 1)) * surface.normal(foot)


@pytest.mark.parametrize("name", sorted(SURFACES))
def test_numpy_and_casadi_agree(name):
    """Every method evaluated through a CasADi Function equals the numpy evaluation."""
    surface = SURFACES[name]
    rng = np.random.default_rng(1)
    pts = _near_surface_points(surface, rng)
    r = ca.SX.sym("r", 3)
    for method in ("implicit", "gradient", "normal", "signed_distance", "closest_point",
                   "closest_normal"):
        fun = ca.Function(method, [r], [getattr(surface, method)(r)])
        numpy_batch = np.atleast_2d(getattr(surface, method)(pts))
        for i, p in enumerate(pts):
            symbolic = np.asarray(fun(p)).ravel()
            expected = np.atleast_1d(numpy_batch[i] if numpy_batch.shape[0] == len(pts)
                                     else numpy_batch[0, i])
            np.testing.assert_allclose(symbolic, expected, rtol=1e-10, atol=1e-14,
                                       err_msg=f"{name}.{method}")


@pytest.mark.parametrize("name", sorted(SURFACES))
def test_closest_point_is_on_surface_and_along_normal(name):
    """Optimality conditions of the closest point: S(x) = 0 and r - x parallel to n(x),
    with |r - x| equal to |signed distance|."""
    surface = SURFACES[name]
    rng = np.random.default_rng(2)
    pts = _near_surface_points(surface, rng)
    foot = surface.closest_point(pts)
    assert np.max(np.abs(surface.signed_distance(foot))) < 1e-12
    n = surface.normal(foot)
    residual = np.cross(pts - foot, n)
    assert np.max(np.linalg.norm(residual, axis=-1)) < 1e-12
    np.testing.assert_allclose(np.linalg.norm(pts - foot, axis=-1),
                               np.abs(surface.signed_distance(pts)), atol=1e-12)


@pytest.mark.parametrize("name", sorted(SURFACES))
def test_closest_normal_is_the_normal_at_the_closest_point(name):
    """Compared with the normal of the level set through the closest point, for points on
    both sides of the surface: the closed forms of sphere, cylinder and plane (the direction
    their distance is measured along) and the general definition agree."""
    surface = SURFACES[name]
    pts = _near_surface_points(surface, np.random.default_rng(4))
    np.testing.assert_allclose(surface.closest_normal(pts),
                               surface.normal(surface.closest_point(pts)), atol=1e-12)


def test_ellipsoid_distance_against_brute_force():
    """Signed distance to an ellipsoid against a dense parametric sampling of its surface."""
    e = Ellipsoid([0.012, 0.008, 0.01], rotation=ROT)
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 1500), np.linspace(0, np.pi, 800))
    local = np.stack([0.012 * np.cos(u) * np.sin(v), 0.008 * np.sin(u) * np.sin(v),
                      0.01 * np.cos(v)], axis=-1).reshape(-1, 3)
    cloud = local @ ROT.T
    for p in np.array([[0.013, 0.001, 0.0], [0.0, -0.0085, 0.003], [0.002, 0.002, 0.0095]]):
        p = ROT @ p
        brute = np.min(np.linalg.norm(cloud - p, axis=1))
        assert abs(abs(e.signed_distance(p)) - brute) < 2e-5  # grid spacing ~ 3e-5 m


def test_exact_distances():
    """Closed forms: plane offset, sphere and cylinder radial distances."""
    assert Plane([0, 0, 1], [0, 0, 0.01]).signed_distance(np.array([5.0, 3.0, 0.03])) == \
        pytest.approx(0.02)
    assert Sphere(0.01).signed_distance(np.array([0.0, 0.03, 0.04])) == pytest.approx(0.04)
    cyl = Cylinder(0.019, axis=[0, 0, 1], point=[0.1, 0, 0])
    assert cyl.signed_distance(np.array([0.1, 0.02, 7.0])) == pytest.approx(0.001)


@pytest.mark.parametrize("name", ["sphere", "ellipsoid", "cylinder", "plane"])
def test_quadric_form_is_the_same_surface(name):
    """as_quadric keeps the zero set and the outward side."""
    surface = SURFACES[name]
    quadric = surface.as_quadric()
    pts = _near_surface_points(surface, np.random.default_rng(3), spread=0.0)
    np.testing.assert_allclose(quadric.implicit(pts), 0.0, atol=1e-9)
    np.testing.assert_allclose(quadric.normal(pts), surface.normal(pts), atol=1e-9)


def test_support_point_has_the_requested_normal():
    e = SURFACES["ellipsoid"]
    s = SURFACES["sphere"]
    for d in np.random.default_rng(4).normal(size=(20, 3)):
        d /= np.linalg.norm(d)
        for surf in (e, s):
            x = surf.support_point(d)
            assert abs(surf.implicit(x)) < 1e-12
            np.testing.assert_allclose(surf.normal(x), d, atol=1e-12)


@pytest.mark.parametrize("make, match", [
    (lambda: Sphere(-0.01), "radius"),
    (lambda: Sphere(0.0), "radius"),
    (lambda: Ellipsoid([0.01, 0.0, 0.01]), r"semi_axes\[1\]"),
    (lambda: Cylinder(0.01, axis=[0, 0, 0]), "axis"),
    (lambda: Plane(normal=[0, float("nan"), 1]), "normal"),
    (lambda: Sphere(0.01, center=[0, 0]), "center"),
    (lambda: Quadric(np.array([[1, 2, 0], [0, 1, 0], [0, 0, 1]]), [0, 0, 0]), "symmetric"),
    (lambda: Ellipsoid([1, 1, 1], rotation=np.diag([1, 1, -1])), "rotation"),
])
def test_bad_parameters_name_the_argument(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_bad_point_shape():
    with pytest.raises(ValueError, match="r: expected shape"):
        Sphere(0.01).implicit(np.zeros(4))


def _sphere_form(centre, radius):
    """``u^T q u + 2 p^T u = 1`` of the sphere ``|u - centre| = radius`` (``|centre| < radius``)."""
    k = 1.0 / (radius**2 - centre @ centre)
    return k * np.eye(centre.size), -k * centre


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("together", [False, True])
def test_projection_on_a_sphere_against_the_radial_foot(dim, together):
    """``_foot`` (Newton along the gradient) against the closed form on a sphere: the gradient
    there is radial, so the steps stay on the ray from the centre and end at
    ``c + R (u - c) / |u - c|``. Query points at 1e-18 R to 10 R from the centre: a settled
    point is within the round-off of that direction, ``eps (|c| + R) R / d``, of it; from
    1e-6 R on every point settles; at the centre the gradient vanishes (failure 1). Beside
    the centre Newton is flung far away: it must report a failure there, never a far-away
    point as settled (the convergence test once mixed the new point with the old
    gradient, and a query 1e-16 from a unit sphere's centre settled 3e15 away)."""
    from itsense_cosim.geometry.quadric import _foot, curvature_radii

    rng = np.random.default_rng(dim)
    centre, radius = rng.uniform(-0.4, 0.4, dim), 0.8
    q, p = _sphere_form(centre, radius)
    distance = np.concatenate([[0.0, 1e-16, 1e-15], radius * np.geomspace(1e-18, 10.0, 40)])
    direction = rng.normal(size=(distance.size, dim))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    u = centre + distance[:, None] * direction
    if together:  # one stack: numpy to the end (3-D) or the floats for the last few (2-D)
        foot, failure = _foot(q, p, u)
    else:
        pairs = [_foot(q, p, x[None]) for x in u]
        foot = np.concatenate([f for f, _ in pairs])
        failure = np.concatenate([f for _, f in pairs])
    radii, radius_failure = curvature_radii(q, p, 1.0, 1.0, u)
    settled = failure == 0
    moved = u - centre
    with np.errstate(invalid="ignore", divide="ignore"):
        want = centre + radius * moved / np.linalg.norm(moved, axis=1, keepdims=True)
        tol = 10 * np.finfo(float).eps * (np.abs(centre).sum() + radius) * (1 + radius / distance)
    error = np.linalg.norm(foot - want, axis=1)
    assert np.all(error[settled] <= tol[settled]), (distance[settled], error[settled])
    assert failure[0] == 1 and np.all(settled[distance >= 1e-6 * radius])
    # the curvature at the feet: the sphere's radius where settled, NaN where not
    np.testing.assert_array_equal(radius_failure, failure)
    np.testing.assert_allclose(radii[settled], radius, rtol=1e-9)
    assert np.all(np.isnan(radii[~settled]))
