"""Quadric and conic estimation: exact recovery against the geometry surfaces' own quadric
forms and analytic curvatures, the paper's form's failures, guards and bad data."""

import numpy as np
import pytest
from conditioning import assert_paths_agree

from itsense_cosim.errors import ITSenseError, ParameterError
from itsense_cosim.estimation import (
    METHODS,
    QuadricEstimate,
    QuadricEstimator,
    UpdateStatus,
    equivalent_radii,
    fit_quadric,
    fit_quadrics,
    projection_step,
    recorded_radii_together,
    rls_step,
    update_together,
)
from itsense_cosim.geometry import Cylinder, Ellipsoid, Sphere, rotation_matrix

ROT = rotation_matrix([1.0, 2.0, 0.5], 0.7)
ROT_Z = rotation_matrix([0.0, 0.0, 1.0], 0.4)
CENTER = np.array([0.05, -0.02, 0.01])
RTOL = 1e-9


def _ellipsoid_points(surface, n, rng):
    """Points of an ellipsoid from scaled unit vectors (independent of the estimator)."""
    v = rng.normal(size=(n, 3))
    local = np.asarray(surface.semi_axes) * v / np.linalg.norm(v, axis=1, keepdims=True)
    return local @ np.asarray(surface.rotation).T + surface.center


def _cylinder_points(surface, n, rng):
    axis = np.asarray(surface.axis)
    e1 = np.cross(axis, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    t, h = rng.uniform(0, 2 * np.pi, n), rng.uniform(-0.03, 0.03, n)
    return (surface.point + h[:, None] * axis
            + surface.radius * (np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2))


def _case(name, n=150, seed=0):
    """(surface, points, outward normals, dim) for a named ground truth. The 2-D cases are
    the z = 0 sections of a z-axis cylinder (circle) and of a rotated ellipsoid (ellipse)."""
    rng = np.random.default_rng(seed)
    if name in ("circle", "ellipse"):
        t = np.linspace(0, 2 * np.pi, n, endpoint=False)
        if name == "circle":
            surface = Cylinder(0.03, axis=[0, 0, 1], point=[CENTER[0], CENTER[1], 0.0])
            pts = surface.point + 0.03 * np.c_[np.cos(t), np.sin(t), 0 * t]
        else:
            surface = Ellipsoid([0.04, 0.02, 1.0], center=[CENTER[0], CENTER[1], 0.0],
                                rotation=ROT_Z)
            pts = surface.center + np.c_[0.04 * np.cos(t), 0.02 * np.sin(t), 0 * t] @ ROT_Z.T
        return surface, pts[:, :2], surface.normal(pts)[:, :2], 2
    if name == "sphere":
        surface = Sphere(0.03, center=CENTER)
        pts = surface.support_point(rng.normal(size=(n, 3)))
    elif name == "cylinder":
        surface = Cylinder(0.025, axis=[0.1, 0.3, 1.0], point=CENTER)
        pts = _cylinder_points(surface, n, rng)
    else:
        surface = Ellipsoid([0.04, 0.03, 0.02], center=CENTER, rotation=ROT)
        pts = _ellipsoid_points(surface, n, rng)
    return surface, pts, surface.normal(pts), 3


def _truth(surface, dim):
    q = surface.as_quadric()
    return q.Q[:dim, :dim], q.p[:dim], q.sign


def _assert_recovered(estimate, surface, dim, rtol=RTOL):
    q, p, sign = _truth(surface, dim)
    scale = max(np.abs(q).max(), np.abs(p).max())
    np.testing.assert_allclose(estimate.Q, q, rtol=0, atol=rtol * scale)
    np.testing.assert_allclose(estimate.p, p, rtol=0, atol=rtol * scale)
    assert estimate.sign == sign


def _analytic_radii(name, surface):
    """(point, principal radii): circle R; sphere (R, R); cylinder (R, inf); at the end of
    an ellipse's major axis b^2 / a; at an ellipsoid's vertex on its a-axis c^2/a, b^2/a
    (most curved first)."""
    if name in ("circle", "sphere"):
        r = surface.radius
        point = np.asarray(surface.point if name == "circle" else surface.center)
        point = point + r * np.eye(3)[1]
        return (point[:2], [r]) if name == "circle" else (point, [r, r])
    if name == "cylinder":
        axis = np.asarray(surface.axis)
        radial = np.cross(axis, [1.0, 0, 0])
        radial /= np.linalg.norm(radial)
        return surface.point + surface.radius * radial, [surface.radius, np.inf]
    if name == "ellipse":
        return (surface.center + 0.04 * ROT_Z[:, 0])[:2], [0.02**2 / 0.04]
    return surface.center + 0.04 * ROT[:, 0], [0.02**2 / 0.04, 0.03**2 / 0.04]


ALL = ["circle", "ellipse", "sphere", "cylinder", "ellipsoid"]
ROUND = ["circle", "sphere", "cylinder"]  # |grad S| constant on the surface


@pytest.mark.parametrize("method", ["lsq", "geometric"])
@pytest.mark.parametrize("name", ALL)
def test_batch_fit_recovers_noiseless_surface(name, method):
    """Batch fits of exact samples give the geometry's as_quadric() Q, p and sign to 1e-9
    relative, and the principal radii of the analytic curvature formulas."""
    surface, pts, nrm, dim = _case(name)
    est = fit_quadric(pts, nrm, method)
    assert est.determined
    _assert_recovered(est, surface, dim)
    point, radii = _analytic_radii(name, surface)
    np.testing.assert_allclose(est.principal_radii(point), radii, rtol=1e-9)


@pytest.mark.parametrize("name", ALL)
def test_online_least_squares_forms_recover_noiseless_surface(name):
    """"lsq" and "rls" after one pass over exact samples equal the geometry's quadric."""
    surface, pts, nrm, dim = _case(name)
    for method in ("lsq", "rls"):
        est = QuadricEstimator(dim, method)
        statuses = [est.update(c, n) for c, n in zip(pts, nrm, strict=True)]
        assert statuses[-1] is UpdateStatus.OK
        _assert_recovered(est.estimate(), surface, dim)
        point, radii = _analytic_radii(name, surface)
        np.testing.assert_allclose(est.principal_radii(point), radii, rtol=1e-9)


def _run(est, pts, nrm, passes):
    for _ in range(passes):
        est.update_many(pts, nrm)
    return est


@pytest.mark.parametrize("name", ALL)
def test_gradient_form_converges_to_noiseless_surface(name):
    """The corrected gradient form, one measurement per step, cycling over exact samples,
    converges to the geometry's quadric (ellipses and ellipsoids included)."""
    surface, pts, nrm, dim = _case(name, n=100)
    est = _run(QuadricEstimator(dim, "gradient", length_scale=0.01, mu=0.8), pts, nrm, 400)
    _assert_recovered(est.estimate(), surface, dim)


@pytest.mark.parametrize("name", ROUND)
def test_paper_form_converges_where_gradient_magnitude_is_constant(name):
    """Eqs. 10-15 as written converge on circles, spheres and circular cylinders, where the
    constant k of eq. 8 exists (compared with the geometry's quadric)."""
    surface, pts, nrm, dim = _case(name, n=100)
    est = _run(QuadricEstimator(dim, "paper", length_scale=0.01), pts, nrm, 150)
    _assert_recovered(est.estimate(), surface, dim)


@pytest.mark.parametrize("name", ["ellipse", "ellipsoid"])
def test_paper_form_fails_where_gradient_magnitude_varies(name):
    """Failure 1 of the paper's form: k (the gradient magnitude) is one unknown, but on an
    ellipse or ellipsoid |grad S| varies along the surface, so no parameter vector satisfies
    every row of eq. 9. Its least-squares solution and the online form both settle on a
    wrong surface even on exact data, while "lsq" on the same data is exact."""
    surface, pts, nrm, dim = _case(name, n=100)
    q_true = _truth(surface, dim)[0]
    batch = fit_quadric(pts, nrm, "paper")
    online = _run(QuadricEstimator(dim, "paper", length_scale=0.01), pts, nrm, 150).estimate()
    for est in (batch, online):
        assert np.abs(est.Q - q_true).max() > 1e-2 * np.abs(q_true).max()
        assert np.abs(est.sampson_distance(pts)).max() > 1e-5  # m: off its own data
    _assert_recovered(fit_quadric(pts, nrm, "lsq"), surface, dim)


def test_paper_gain_with_one_row_is_a_reflection():
    """Failure 2: with one row per step, c = 2 / trace(W W^T) = 2 / |w|^2 makes
    I - c w w^T a reflection, so the parameter error norm is exactly preserved (compared
    with the starting error) whatever the rows; mu = 1 with the same rows shrinks it."""
    rng = np.random.default_rng(3)
    truth = rng.normal(size=6)
    start = np.zeros(6)
    paper, half = start.copy(), start.copy()
    for _ in range(200):
        w = rng.normal(size=(1, 6))
        y = w @ truth
        paper = projection_step(paper, w, y, 2.0)
        half = projection_step(half, w, y, 1.0)
        assert np.linalg.norm(paper - truth) == pytest.approx(np.linalg.norm(truth), 1e-12)
    assert np.linalg.norm(half - truth) < 1e-3 * np.linalg.norm(truth)


def test_paper_rows_in_metres_are_ill_scaled():
    """Failure 3: in metres the point row of eq. 9 (x^2 ... ~ 1e-3) is swamped by the normal
    rows (~1) inside trace(W W^T), so its gain is tiny and the fit barely moves; the same
    rows in the estimator's order-one frame converge (compared with the exact circle)."""
    surface, pts, nrm, _ = _case("circle", n=100)
    q_true, p_true, _ = _truth(surface, 2)
    truth = np.array([q_true[0, 0], q_true[1, 1], q_true[0, 1], *p_true])
    raw = np.zeros(6)
    raw[3:5] = -0.5 * nrm[0] / (nrm[0] @ pts[0])  # tangent line at the first point
    start_error = np.linalg.norm(raw[:5] - truth) / np.linalg.norm(truth)
    for _ in range(150):
        for (x, y), (nx, ny) in zip(pts, nrm, strict=True):
            w = np.array([[x * x, y * y, 2 * x * y, 2 * x, 2 * y, 0.0],
                          [x, 0.0, y, 1.0, 0.0, nx], [0.0, y, x, 0.0, 1.0, ny]])
            raw = projection_step(raw, w, np.array([1.0, 0.0, 0.0]), 2.0)
    raw_error = np.linalg.norm(raw[:5] - truth) / np.linalg.norm(truth)
    assert raw_error > 0.1 * start_error
    scaled = _run(QuadricEstimator(2, "paper", length_scale=0.01), pts, nrm, 150)
    assert np.abs(scaled.Q - q_true).max() < 1e-9 * np.abs(q_true).max()


def test_surface_through_user_origin():
    """The '= 1' form of eq. 6 cannot hold a circle through the origin: the estimator still
    fits it in its own frame, Q and p raise, while homogeneous() and the radii (compared
    with the true radius) stay exact."""
    r = 0.03
    t = np.linspace(0.2, 2.0, 60)
    nrm = np.c_[np.cos(t), np.sin(t)]
    pts = r * nrm - [r * np.cos(0.2), r * np.sin(0.2)] * np.array([1.0, 1.0])
    est = fit_quadric(pts, nrm, "lsq")
    with pytest.raises(ITSenseError, match="origin"):
        _ = est.Q
    a, b, c = est.homogeneous()
    assert abs(c) < 1e-12 * np.abs(a).max() * r**2
    np.testing.assert_allclose(est.principal_radii(pts[10]), [r], rtol=1e-9)


def test_clustered_points_are_guarded():
    """The paper's worry: points close to each other leave the normal equations nearly
    singular. 30 samples on 0.2 mm of a 30 mm circle (1 um point noise, 1 mrad normal noise):
    with the guard off (every direction solved), the radius is wrong by more than 100 % and
    the fit misses its own data by tens of um; the guarded estimate reports that it is not
    determined (principal_radii refuses it), and read anyway keeps the radius within the
    noise (compared with the true 30 mm) and passes within a few um of the samples."""
    rng = np.random.default_rng(5)
    t = np.pi / 2 + np.linspace(-1, 1, 30) * 0.1e-3 / 0.03
    pts = 0.03 * np.c_[np.cos(t), np.sin(t)] + rng.normal(scale=1e-6, size=(30, 2))
    t_meas = t + rng.normal(scale=1e-3, size=30)
    nrm = np.c_[np.cos(t_meas), np.sin(t_meas)]
    fits = {}
    for guard in (1e-8, 1e-300):
        est = QuadricEstimator(2, "lsq", point_noise=1e-6, normal_noise=1e-3,
                               min_excitation=guard)
        _run(est, pts, nrm, 1)
        fits[guard] = est.estimate()
    guarded, plain = fits[1e-8], fits[1e-300]
    assert not guarded.determined and guarded.excitation < 1e-8
    with pytest.raises(ParameterError, match="do not determine"):
        guarded.principal_radii()
    assert guarded.principal_radii(require_determined=False)[0] == pytest.approx(0.03, rel=0.25)
    assert abs(plain.principal_radii()[0] - 0.03) > 0.03
    assert np.abs(guarded.sampson_distance(pts)).max() < 5e-6
    assert np.abs(plain.sampson_distance(pts)).max() > 5 * np.abs(
        guarded.sampson_distance(pts)).max()


def test_bad_data_flagged_and_estimate_kept():
    """NaN, inf, wrong shape, zero normal, repeated point: each flagged, nothing raised, the
    estimate unchanged (compared with the estimate before the bad sample)."""
    surface, pts, nrm, _ = _case("circle", n=40)
    est = QuadricEstimator(2, "gradient")
    assert est.update(pts[0], nrm[0]) is UpdateStatus.UNDERDETERMINED
    assert est.update(pts[1], nrm[1]) is UpdateStatus.UNDERDETERMINED
    for c, n in zip(pts[2:], nrm[2:], strict=True):
        est.update(c, n)
    before = est.Q.copy(), est.p.copy()
    bad = {
        UpdateStatus.NOT_FINITE: [([np.nan, 0.0], nrm[0]), (pts[0], [np.inf, 0.0]),
                                  ("abc", nrm[0])],
        UpdateStatus.BAD_SHAPE: [([0.0, 0.0, 0.0], nrm[0]), (pts[0], [[1.0, 0.0]])],
        UpdateStatus.ZERO_NORMAL: [(pts[5], [0.0, 0.0])],
        UpdateStatus.REPEATED: [(pts[-1], nrm[-1])],
    }
    for status, samples in bad.items():
        for c, n in samples:
            assert est.update(c, n) is status
            assert not status.accepted and est.last_status is status
        assert est.counts[status] == len(samples)
    np.testing.assert_array_equal(est.Q, before[0])
    np.testing.assert_array_equal(est.p, before[1])


def test_too_few_points_flagged_and_readable():
    """One sample cannot fix a conic: flagged, not determined, and the estimate is the
    tangent plane (line) at that point, whose Sampson distance there is zero."""
    est = QuadricEstimator(2, "lsq")
    with pytest.raises(ITSenseError):
        est.estimate()
    assert est.excitation == 0.0
    assert est.update([0.01, 0.05], [0.0, 1.0]) is UpdateStatus.UNDERDETERMINED
    fit = est.estimate()
    assert not fit.determined
    assert fit.sampson_distance([0.03, 0.05]) == pytest.approx(0.0, abs=1e-15)
    with pytest.raises(ParameterError, match="do not determine"):
        fit.principal_radii()
    assert np.all(np.isinf(fit.principal_radii(require_determined=False)))
    est.reset()
    assert est.n_samples == 0


def test_online_lsq_equals_batch_lsq():
    """QuadricEstimator("lsq") and fit_quadric("lsq") solve the same weighted rows: with the
    same frame they agree to rounding."""
    _, pts, nrm, _ = _case("ellipsoid")
    est = _run(QuadricEstimator(3, "lsq", length_scale=0.03), pts, nrm, 1)
    batch = fit_quadric(pts, nrm, "lsq", length_scale=0.03)
    np.testing.assert_allclose(est.Q, batch.Q, rtol=1e-10)
    np.testing.assert_allclose(est.fit().p, batch.p, rtol=1e-10)


@pytest.mark.parametrize("name, kind", [("circle", "ellipse"), ("ellipse", "ellipse"),
                                        ("sphere", "ellipsoid"), ("cylinder", "cylinder"),
                                        ("ellipsoid", "ellipsoid")])
def test_shape_and_equivalent_radius(name, kind):
    """Classification, centre and semi-axes against the surfaces' definitions, and
    equivalent_radius against the radius of the circle, sphere or cylinder."""
    surface, pts, nrm, dim = _case(name)
    est = fit_quadric(pts, nrm, "lsq")
    shape = est.shape()
    assert shape.kind == kind
    if name == "cylinder":
        np.testing.assert_allclose(sorted(shape.semi_axes), [0.025, 0.025, np.inf], rtol=1e-9)
        axis = shape.axes[:, np.isinf(shape.semi_axes)][:, 0]
        assert abs(axis @ surface.axis) == pytest.approx(1.0, abs=1e-9)
    else:
        semi = {"circle": [0.03] * 2, "ellipse": [0.02, 0.04], "sphere": [0.03] * 3,
                "ellipsoid": [0.02, 0.03, 0.04]}[name]
        np.testing.assert_allclose(sorted(shape.semi_axes), semi, rtol=1e-9)
        np.testing.assert_allclose(shape.center, CENTER[:dim], atol=1e-12)
    if name in ROUND:
        assert est.equivalent_radius() == pytest.approx(surface.radius, rel=1e-9)


def test_as_surface_matches_data():
    """A 3-D estimate as a geometry Quadric vanishes on the samples and has their normals."""
    _, pts, nrm, _ = _case("ellipsoid")
    surf = fit_quadric(pts, nrm, "geometric").as_surface()
    np.testing.assert_allclose(surf.implicit(pts), 0.0, atol=1e-10)
    np.testing.assert_allclose(surf.normal(pts), nrm, atol=1e-9)


@pytest.mark.parametrize("kwargs, name", [
    ({"dim": 4}, "dim"), ({"method": "kalman"}, "method"), ({"shape": "cube"}, "shape"),
    ({"length_scale": -1.0}, "length_scale"), ({"mu": 2.0}, "mu"),
    ({"forgetting": 1.5}, "forgetting"), ({"point_noise": 0.0}, "point_noise"),
    ({"normal_noise": np.nan}, "normal_noise"), ({"min_spacing": -1.0}, "min_spacing"),
])
def test_constructor_errors_name_the_argument(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        QuadricEstimator(**kwargs)


def test_fits_of_several_methods_equal_each_fit_alone():
    """fit_quadrics() against fit_quadric() called for each method on its own (each checked
    against the geometry's surfaces above): the same Q, p, excitation and radius, whatever
    else shares the rows; a bad method named as fit_quadric names it."""
    _, pts, nrm, _ = _case("ellipsoid")
    pts = pts + np.random.default_rng(6).normal(scale=1e-4, size=pts.shape)
    fits = fit_quadrics(pts, nrm, ("geometric", "paper", "lsq"), length_scale=0.03)
    assert list(fits) == ["geometric", "paper", "lsq"]
    for method, fit in fits.items():
        alone = fit_quadric(pts, nrm, method, length_scale=0.03)
        np.testing.assert_array_equal(fit.Q, alone.Q)
        np.testing.assert_array_equal(fit.p, alone.p)
        assert fit.excitation == alone.excitation
        assert fit.equivalent_radius() == alone.equivalent_radius()
    for methods, name in ((("lsq", "rls"), "method: expected one of"), ((), "methods")):
        with pytest.raises(ParameterError, match=name):
            fit_quadrics(pts, nrm, methods)


@pytest.mark.parametrize("args, kwargs, name", [
    (([[0.0, 1.0]], [[0.0]]), {}, "normals"),
    (([[np.nan, 1.0]], [[0.0, 1.0]]), {}, "points"),
    (([[0.0, 1.0]], [[0.0, 0.0]]), {}, "normals"),
    (([[0.0, 1.0, 0.0, 2.0]], [[0.0, 1.0, 0.0, 0.0]]), {}, "dim"),
    (([[0.0, 1.0]], [[0.0, 1.0]]), {"method": "rls"}, "method"),
])
def test_fit_quadric_errors_name_the_argument(args, kwargs, name):
    with pytest.raises(ParameterError, match=name):
        fit_quadric(*args, **kwargs)


@pytest.mark.parametrize("method", METHODS)
def test_batch_update_equals_one_measurement_at_a_time(method):
    """Against the same measurements given to update() one by one: update_many() returns the
    same statuses (bad shapes, NaN, a zero normal and a repeated point among them, and the
    determined count reached mid-batch) and leaves the same estimate, rls's start from the
    batch solution included."""
    _, pts, nrm, dim = _case("sphere")
    pts, nrm = pts[:40].copy(), nrm[:40].copy()
    pts[5] = np.nan
    nrm[9] = 0.0
    pts[12] = pts[11] + 1e-9  # within min_spacing of its predecessor
    one = QuadricEstimator(dim, method)
    want = [one.update(c, n) for c, n in zip(pts, nrm, strict=True)]
    many = QuadricEstimator(dim, method)
    got = many.update_many(pts[:17], nrm[:17]) + many.update_many(pts[17:], nrm[17:])
    assert got == want
    assert UpdateStatus.UNDERDETERMINED in got and UpdateStatus.REPEATED in got
    assert many.counts == one.counts and many.n_samples == one.n_samples
    np.testing.assert_allclose(many.estimate().Q, one.estimate().Q, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(many.estimate().p, one.estimate().p, rtol=1e-9, atol=1e-9)
    with pytest.raises(ParameterError, match="points, normals"):
        many.update_many(np.zeros((3, dim + 1)), np.zeros((3, dim + 1)))


@pytest.mark.parametrize("name,shape", [("circle", "sphere"), ("ellipsoid", "general")])
def test_estimators_updated_together_equal_each_updated_alone(name, shape):
    """Against each method given the same batches by update_many() alone, bit for bit: the
    five methods fed by update_together() (NaN, a zero normal and a repeated point among
    the measurements, records within the batches, rls started within one) return the same
    statuses and leave the same counts, estimates and records; estimators of two
    dimensions are refused, and rows of states without states or of another length."""
    _, pts, nrm, dim = _case(name, n=120)
    pts = pts + np.random.default_rng(5).normal(scale=1e-4, size=pts.shape)
    pts[5] = np.nan
    nrm[9] = 0.0
    pts[12] = pts[11] + 1e-9
    # rls first: its start changes the blocks it folds, which the others must not see.
    order = ["rls", *(m for m in METHODS if m != "rls")]
    alone = {m: QuadricEstimator(dim, m, shape=shape) for m in order}
    together = {m: QuadricEstimator(dim, m, shape=shape) for m in order}
    for start, stop, cuts in ((0, 17, [0, 3, 17]), (17, 120, [40, 41, 103])):
        want = [est.update_many(pts[start:stop], nrm[start:stop], record_at=cuts)
                for est in alone.values()]
        got = update_together(together.values(), pts[start:stop], nrm[start:stop],
                              record_at=cuts)
        assert got == want
    for method in METHODS:
        a, b = alone[method], together[method]
        assert a.counts == b.counts and a.n_samples == b.n_samples
        np.testing.assert_array_equal(a.estimate().Q, b.estimate().Q)
        np.testing.assert_array_equal(a.estimate().p, b.estimate().p)
        np.testing.assert_array_equal(a.recorded_radii(), b.recorded_radii())
    with pytest.raises(ParameterError, match="estimators: expected one dimension"):
        update_together([QuadricEstimator(2), QuadricEstimator(3)], pts, nrm)
    with pytest.raises(ParameterError, match="rows: given without states"):
        update_together([QuadricEstimator(dim)], pts, nrm, rows=np.arange(len(pts)))
    with pytest.raises(ParameterError, match="rows: expected one row per measurement"):
        update_together([QuadricEstimator(dim)], pts[:3], nrm[:3],
                        states=[np.zeros((3, 1))], rows=[0, 1])


def test_repeated_points_settled_as_one_at_a_time():
    """Compared with update() one measurement at a time, which applies the definition
    (within min_spacing of the previous accepted point): a random walk on a grid of 0.6
    min_spacing, where a point far from its predecessor may still be near the last accepted
    one and a point near its predecessor far from it, with NaN among the points."""
    rng = np.random.default_rng(2)
    spacing = 1e-3
    pts = 0.05 + np.cumsum(rng.integers(-2, 3, size=(400, 2)) * 0.6 * spacing, axis=0)
    pts[rng.choice(400, 20, replace=False)] = np.nan
    nrm = np.tile([0.0, 1.0], (400, 1))
    one = QuadricEstimator(2, "lsq", min_spacing=spacing)
    want = [one.update(c, n) for c, n in zip(pts, nrm, strict=True)]
    many = QuadricEstimator(2, "lsq", min_spacing=spacing)
    got = many.update_many(pts[:150], nrm[:150]) + many.update_many(pts[150:], nrm[150:])
    assert got == want
    assert 50 < want.count(UpdateStatus.REPEATED) < 300
    np.testing.assert_allclose(many.estimate().p, one.estimate().p, rtol=1e-9)
    # The definition in plain Python: both paths above run the same compiled rule.
    last, repeated = None, []
    for c in pts:
        if np.isfinite(c).all():
            near = last is not None and float(np.sum((c - last) ** 2)) <= spacing**2
            repeated.append(near)
            last = last if near else c
        else:
            repeated.append(False)
    assert [s == UpdateStatus.REPEATED for s in want] == repeated


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("name,shape", [("circle", "sphere"), ("ellipse", "general"),
                                        ("ellipsoid", "general")])
def test_recorded_radii_equal_the_radius_read_at_each_record(method, name, shape):
    """Compared with equivalent_radius(require_determined=False) read one record at a time
    when each was made (NaN where it raises or is not finite): the records solved together,
    one before the first measurement, some while the data are too few (rls before its
    start), a repeated record with no measurement in between, and a reset; and the same
    records made by one update_many(record_at=...) over the whole batch, to the last bit
    (its runs between records are summed as the batches of the first way are).

    Solved together (stacks) and one at a time are two rounding paths: while the data are
    too few for a general conic or quadric, the radius moves by up to 5 times itself when
    the contacts move by 1e-15 relative (1e-8 for the ellipse), so the two are compared
    within ten times that spread, and at least 1e-12 of the largest radius
    (tests/conditioning.py), not at the former 1e-9 relative."""
    _, pts, nrm, dim = _case(name, n=120)
    rng = np.random.default_rng(4)
    pts = pts + rng.normal(scale=1e-4, size=pts.shape)
    bounds = [0, 1, 2, 3, 5, 8, 8, 13, 30, 60, 120]

    def read_one_at_a_time(pts, nrm):
        est = QuadricEstimator(dim, method, shape=shape)
        est.record()
        want = [np.nan]
        for start, stop in zip(bounds[:-1], bounds[1:], strict=True):
            est.update_many(pts[start:stop], nrm[start:stop])
            est.record()
            try:
                radius = est.equivalent_radius(require_determined=False)
            except (ITSenseError, ArithmeticError, ValueError, np.linalg.LinAlgError):
                radius = np.nan
            want.append(radius if np.isfinite(radius) else np.nan)
        return est, np.array(want)

    def solved_together(pts, nrm):
        return read_one_at_a_time(pts, nrm)[0].recorded_radii()

    assert_paths_agree(solved_together, lambda pts, nrm: read_one_at_a_time(pts, nrm)[1],
                       (pts, nrm))
    est, _ = read_one_at_a_time(pts, nrm)
    got = est.recorded_radii()
    assert np.isnan(got[0]) and np.isfinite(got[-1])
    np.testing.assert_array_equal(est.recorded_radii(), got)  # solved once, kept
    # The same records made by one update_many over the whole batch.
    whole = QuadricEstimator(dim, method, shape=shape)
    whole.update_many(pts, nrm, record_at=bounds)
    np.testing.assert_array_equal(whole.recorded_radii(), got)
    assert whole.counts == est.counts
    est.reset()
    assert est.recorded_radii().size == 0
    for bad in ([3, 2], [-1], [len(pts) + 1]):
        with pytest.raises(ParameterError, match="record_at"):
            est.update_many(pts, nrm, record_at=bad)


def _fed_methods(name, shape, stop, cuts, noise_seed=6):
    """The five methods of the case ``name`` fed its first ``stop`` noisy contacts in two
    batches with records at ``cuts`` of each (and one before any measurement)."""
    _, pts, nrm, dim = _case(name, n=120)
    pts = pts + np.random.default_rng(noise_seed).normal(scale=1e-4, size=pts.shape)
    estimators = [QuadricEstimator(dim, m, shape=shape) for m in METHODS]
    for est in estimators:
        est.record()
    for start, end in ((0, stop // 2), (stop // 2, stop)):
        update_together(estimators, pts[start:end], nrm[start:end], record_at=cuts)
    return estimators, (pts, nrm)


def test_recorded_radii_read_together_equal_each_estimators_own():
    """Against each estimator's recorded_radii() read alone, bit for bit (a point's
    projection and curvatures do not depend on the others of its stack): the five methods
    of a circle and of an ellipsoid read in one call (two dimensions, so two stacks), with
    a record before any measurement and records while the data are too few, read twice
    (the second time only the new records are solved), and an estimator never fed."""
    cases = [("circle", "sphere"), ("ellipsoid", "general")]
    together = [_fed_methods(name, shape, 40, [0, 2, 7, 20])[0] for name, shape in cases]
    alone = [_fed_methods(name, shape, 40, [0, 2, 7, 20])[0] for name, shape in cases]
    idle = QuadricEstimator(3)
    idle.record()
    got = recorded_radii_together([*together[0], idle, *together[1]])
    want = [est.recorded_radii() for est in [*alone[0], idle, *alone[1]]]
    assert len(got) == 11 and np.isnan(got[5]).all() and got[5].size == 1
    assert all(np.isfinite(radii[-1]) for radii in got[:5] + got[6:])
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    for est in [*together[0], *alone[0]]:
        est.update_many(*(a[40:60] for a in _case("circle", n=120)[1:3]), record_at=[10, 20])
    got = recorded_radii_together(together[0])
    for g, est in zip(got, alone[0], strict=True):
        assert g.size == 2 + 1 + 4 * 2
        np.testing.assert_array_equal(g, est.recorded_radii())


def test_equivalent_radii_equal_each_estimates_own():
    """Against equivalent_radius() of each estimate alone, NaN where it raises or is not
    finite, bit for bit: in one call the five methods of a circle and an ellipsoid (two
    dimensions), their batch fits (another frame scale), estimates the data do not
    determine yet, one whose point is the centre of its quadric and one whose point has
    no surface near it (Newton's steps wander)."""
    from itsense_cosim.estimation._frame import Frame
    from itsense_cosim.estimation._layout import Layout

    estimates = []
    for name, shape in (("circle", "sphere"), ("ellipsoid", "general")):
        for stop in (2, 60):
            estimators, (pts, nrm) = _fed_methods(name, shape, stop, [stop // 2])
            estimates += [est.estimate() for est in estimators]
        estimates += list(fit_quadrics(pts[:60], nrm[:60], shape=shape).values())
    layout, frame = Layout(2, "general"), Frame(np.array([0.01, 0.02]), 0.02)
    centre = QuadricEstimate(layout, frame, layout.pack(np.eye(2), np.zeros(2)), 1.0,
                             excitation=1.0, determined=True, n_samples=9,
                             anchor=frame.center)
    # -1.0103 I: the 2-D estimate that wandered in a cylinder run (see the geometry tests).
    wander = QuadricEstimate(layout, frame, layout.pack(-1.01030757 * np.eye(2),
                                                        np.array([0.09204853, -1.00085016])),
                             1.0, excitation=1.0, determined=True, n_samples=9,
                             anchor=frame.center + 0.02 * np.array([0.09176328, -0.99124839]))
    estimates += [centre, wander]

    def alone(estimate):
        try:
            radius = estimate.equivalent_radius()
        except (ITSenseError, ArithmeticError, ValueError):
            return np.nan
        return radius if np.isfinite(radius) else np.nan

    want = np.array([alone(est) for est in estimates])
    got = equivalent_radii(estimates)
    undetermined = [not est.determined for est in estimates]
    assert any(undetermined) and np.isnan(want[undetermined]).all()
    assert np.isnan(want[-2:]).all() and np.isfinite(want).sum() >= 20
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("name,shape", [("ellipse", "general"), ("circle", "sphere"),
                                        ("ellipsoid", "general"), ("sphere", "sphere")])
def test_geometric_fit_jacobian_matches_finite_differences(name, shape):
    """Compared with central finite differences (scipy's approx_derivative) of the residuals:
    the geometric fit's exact Jacobian, at a random parameter vector."""
    from scipy.optimize._numdiff import approx_derivative

    from itsense_cosim.estimation._frame import Frame
    from itsense_cosim.estimation._layout import Layout
    from itsense_cosim.estimation.batch import contact_rows, geometric_residuals

    _, pts, nrm, dim = _case(name, n=40)
    rng = np.random.default_rng(5)
    pts = pts + rng.normal(scale=2e-4, size=pts.shape)
    frame = Frame.from_contact(pts[0], nrm[0], 0.03)
    layout = Layout(dim, shape)
    evaluate = geometric_residuals(layout, contact_rows(layout, frame.to_internal(pts), nrm),
                                   1e-4 / 0.03, 0.005)
    theta = layout.pack(np.eye(dim) + 0.1 * rng.normal(size=(dim, dim)) * (shape == "general"),
                        rng.normal(size=dim))
    numeric = approx_derivative(lambda th: evaluate(th)[0], theta, method="3-point")
    np.testing.assert_allclose(evaluate(theta)[1], numeric, rtol=1e-5,
                               atol=1e-6 * np.abs(numeric).max())


@pytest.mark.parametrize("name,shape", [("circle", "sphere"), ("ellipse", "general"),
                                        ("ellipse", "sphere"), ("sphere", "general"),
                                        ("cylinder", "general"), ("ellipsoid", "general")])
def test_geometric_fit_equals_scipy_least_squares(name, shape):
    """Compared with scipy's MINPACK Levenberg-Marquardt (least_squares, method "lm", the
    fit's previous implementation, with its tolerances of 1e-14) on the same residuals from
    the same least-squares start: noisy samples (0.1 mm, 5 mrad), a circle fitted to an
    ellipse among them (large residuals: Gauss-Newton converges slowly there). The
    parameters agree to 1e-9 of the largest, within what the two stopping rules leave, or
    to ten times what perturbing the contacts by 1e-15 relative moves them if that is more
    (tests/conditioning.py): a general quadric on a cylinder, nearly degenerate along its
    axis, moves by 5e-10 of the largest parameter, half the fixed 1e-9. The costs agree to
    1e-12."""
    from scipy.optimize import least_squares

    from itsense_cosim.estimation._frame import Frame
    from itsense_cosim.estimation._layout import Layout
    from itsense_cosim.estimation.batch import contact_rows, geometric_residuals

    _, pts, nrm, dim = _case(name, n=300)
    rng = np.random.default_rng(8)
    pts = pts + rng.normal(scale=1e-4, size=pts.shape)
    nrm = nrm + rng.normal(scale=0.005, size=nrm.shape)
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    layout = Layout(dim, shape)

    def residuals(pts, nrm):
        u = Frame.from_contact(pts[0], nrm[0], 0.02).to_internal(pts)
        return geometric_residuals(layout, contact_rows(layout, u, nrm), 1e-4 / 0.02, 0.005)

    def ours(pts, nrm):
        got = fit_quadric(pts, nrm, "geometric", shape=shape, length_scale=0.02)
        return layout.pack(got._q, got._p)

    def minpack(pts, nrm):
        start = fit_quadric(pts, nrm, "lsq", shape=shape, length_scale=0.02)
        evaluate = residuals(pts, nrm)
        return least_squares(lambda th: evaluate(th)[0], layout.pack(start._q, start._p),
                             jac=lambda th: evaluate(th)[1], method="lm", x_scale="jac",
                             xtol=1e-14, ftol=1e-14, gtol=1e-14).x

    assert_paths_agree(ours, minpack, (pts, nrm), floor=1e-9)
    theta, want, evaluate = ours(pts, nrm), minpack(pts, nrm), residuals(pts, nrm)
    cost = [np.sum(evaluate(th)[0] ** 2) for th in (theta, want)]
    assert cost[0] == pytest.approx(cost[1], rel=1e-12)


def test_folded_steps_equal_the_textbook_formulas_one_block_at_a_time():
    """Compared with eq. 11 and recursive least squares written out in numpy, applied to one
    block after another: the compiled fold over 700 blocks (more than one compiled call, a
    padded last piece, a block of zeros, forgetting suspended once the covariance's trace
    passes its bound)."""
    rng = np.random.default_rng(11)
    rows = rng.normal(size=(700, 2, 5))
    rows[7] = 0.0
    targets = np.array([1.0, 0.0])
    theta0 = rng.normal(size=5)

    theta = theta0.copy()
    for w in rows:
        power = float(np.sum(w**2))
        if power > 0:
            theta = theta - 0.8 / power * (w.T @ (w @ theta - targets))
    np.testing.assert_allclose(projection_step(theta0, rows, targets, 0.8), theta,
                               rtol=1e-12, atol=1e-14)

    theta, cov = theta0.copy(), 10.0 * np.eye(5)
    traces = []
    for w in rows:
        lam = 0.9 if np.trace(cov) < 20.0 else 1.0
        traces.append(np.trace(cov))
        pw = cov @ w.T
        gain = np.linalg.solve(lam * np.eye(2) + w @ pw, pw.T).T
        theta = theta + gain @ (targets - w @ theta)
        cov = (cov - gain @ pw.T) / lam
        cov = 0.5 * (cov + cov.T)
    assert min(traces) < 20.0 < max(traces)  # both regimes of the forgetting are used
    got_theta, got_cov = rls_step(theta0, 10.0 * np.eye(5), rows, targets, 0.9, 20.0)
    np.testing.assert_allclose(got_theta, theta, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(got_cov, cov, rtol=1e-10, atol=1e-12)
    with pytest.raises(ParameterError, match="rows"):
        projection_step(theta0, rows[0, 0], targets, 0.8)


@pytest.mark.parametrize("count", [1, 20, 520, 600])
def test_fold_states_equal_the_steps_to_each_block(count):
    """Compared with projection_step and rls_step over the first k blocks, for every k: the
    states after each block of one fold_states (one block, short stacks, a long stack's
    pieces at the boundary of the compiled calls, their padded last piece short or not)."""
    from itsense_cosim.estimation.steps import compiled_fold, fold_states, step_function

    rng = np.random.default_rng(12)
    rows = rng.normal(size=(count, 2, 4))
    targets = np.array([1.0, 0.0])
    theta0, cov0 = rng.normal(size=4), 5.0 * np.eye(4)
    blocks = np.concatenate([rows.reshape(count, 8), np.ones((count, 1))], axis=1)
    for kind, state, options in [("projection", theta0, [0.7]),
                                 ("rls", np.r_[theta0, cov0.ravel()], [0.95, 50.0])]:
        fold = compiled_fold(step_function(kind, 2, 4), 2)
        states = fold_states(fold, state, blocks, np.r_[targets, options])
        assert states.shape == (len(state), count + 1)
        np.testing.assert_array_equal(states[:, 0], state)
        for k in sorted({1, 2, count // 2, count - 1, count} & set(range(1, count + 1))):
            if kind == "projection":
                want = projection_step(theta0, rows[:k], targets, *options)
            else:
                theta, cov = rls_step(theta0, cov0, rows[:k], targets, *options)
                want = np.r_[theta, cov.ravel(order="F")]
            np.testing.assert_array_equal(states[:, k], want)


@pytest.mark.parametrize("dim,shape", [(2, "sphere"), (2, "general"), (3, "sphere"),
                                       (3, "general")])
def test_running_sums_equal_the_normal_equations_summed_here(dim, shape):
    """Against the sums written out in numpy here, contact by contact, from the layout's J(u)
    and point row, with the tangent rows' Gram matrix as J^T (I - n n^T) J (whatever the
    tangent basis): the information matrix, right-hand side, orientation sum and the noise
    terms' sums of "bias_compensated" after batches with records inside them, a NaN and a
    repeated point (neither summed) among them."""
    from itsense_cosim.estimation._frame import Frame
    from itsense_cosim.estimation._layout import Layout

    _, pts, nrm, _ = _case("circle" if dim == 2 else "ellipsoid", n=60)
    pts = pts + np.random.default_rng(9).normal(scale=1e-4, size=pts.shape)
    pts[10] = np.nan
    pts[25] = pts[24]
    scale, point_noise, normal_noise = 0.02, 1e-4, 0.005
    est = QuadricEstimator(dim, "bias_compensated", shape=shape, length_scale=scale,
                           point_noise=point_noise, normal_noise=normal_noise)
    est.update_many(pts[:40], nrm[:40], record_at=[0, 7, 7, 26])
    est.update_many(pts[40:], nrm[40:], record_at=[20])
    used = np.ones(len(pts), dtype=bool)
    used[[10, 25]] = False
    layout = Layout(dim, shape)
    u = Frame.from_contact(pts[0], nrm[0], scale).to_internal(pts)
    wp, wn = scale / (2 * point_noise), 1 / normal_noise
    p = layout.n_params
    info, rhs, orient = np.zeros((p, p)), np.zeros(p), np.zeros(p)
    normal_gram, gram_q = np.zeros((p, p)), np.zeros((p, p))
    zero = layout.gradient_map(np.zeros(dim))
    for k in np.flatnonzero(used):
        jac = layout.gradient_map(u[k])
        phi, along = layout.point_row(u[k], jac), nrm[k] @ jac
        info += wp**2 * np.outer(phi, phi) + wn**2 * jac.T @ (
            np.eye(dim) - np.outer(nrm[k], nrm[k])) @ jac
        rhs += wp**2 * phi
        orient += along
        normal_gram += np.outer(along, along)
        jq = layout.gradient_map(nrm[k]) - zero
        gram_q += jq.T @ jq
    assert est.n_samples == used.sum()
    got_info, got_rhs, got_orient, (got_normal, got_q, count) = est._split(est._sums,
                                                                           est.n_samples)
    for got, want in [(got_info, info), (got_rhs, rhs), (got_orient, orient),
                      (got_normal, normal_gram), (got_q, gram_q)]:
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    assert count == used.sum()


@pytest.mark.parametrize("dim,excitation", [(2, 1e-6), (3, 1e-3)])
def test_rls_start_inside_a_run_as_in_batches_of_the_runs(dim, excitation):
    """Compared with the same contacts given batch by batch, one batch per run between
    records, to the last bit, and with update() one at a time (the statuses and counts
    exactly, the estimate within its conditioning): "rls" started from the batch solution at
    a contact inside a run of one update_many(record_at=...), with repeated points before
    and after it, and its records before and after the start.

    One at a time and in runs are two rounding paths through the start, a solve of nearly
    singular normal equations in 3-D (Q moves by 1e-4 relative between BLAS kernels), so
    their estimates are compared within ten times what perturbing the contacts by a few
    ulps moves them (tests/conditioning.py)."""
    rng = np.random.default_rng(7)
    if dim == 2:
        t = np.pi / 2 + np.linspace(0, 1.0, 80)
        nrm = np.c_[np.cos(t), np.sin(t)]
        pts = 0.03 * nrm
    else:
        v = rng.normal(size=(80, 3)) + [0.0, 3.0, 0.0]  # a cap, swept along x
        v = v[np.argsort(v[:, 0])]
        v /= np.linalg.norm(v, axis=1)[:, None]
        semi = np.array([0.04, 0.03, 0.02])
        pts, nrm = semi * v, v / semi**2
        nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    pts = pts + rng.normal(scale=1e-5, size=pts.shape)
    pts[[8, 39, 41]] = pts[[7, 38, 40]]
    bounds = [0, 5, 20, 30, 50, 80]

    def estimator():
        return QuadricEstimator(dim, "rls", shape="general", min_excitation=excitation)

    one = estimator()
    want, started = [], None
    for k, (c, n) in enumerate(zip(pts, nrm, strict=True)):
        want.append(one.update(c, n))
        started = k if started is None and one._cov is not None else started
    assert any(a < started < b - 1 for a, b in zip(bounds[:-1], bounds[1:], strict=True))
    whole = estimator()
    got = whole.update_many(pts, nrm, record_at=bounds)
    pieces = estimator()
    pieces.record()
    for start, stop in zip(bounds[:-1], bounds[1:], strict=True):
        pieces.update_many(pts[start:stop], nrm[start:stop])
        pieces.record()
    assert got == want and whole.counts == one.counts == pieces.counts
    assert UpdateStatus.REPEATED in got
    np.testing.assert_array_equal(whole.recorded_radii(), pieces.recorded_radii())
    np.testing.assert_array_equal(whole.estimate().Q, pieces.estimate().Q)
    np.testing.assert_array_equal(whole.estimate().p, pieces.estimate().p)

    def in_runs(pts, nrm):
        est = estimator()
        est.update_many(pts, nrm, record_at=bounds)
        return est.estimate().Q, est.estimate().p

    def one_at_a_time(pts, nrm):
        est = estimator()
        for c, n in zip(pts, nrm, strict=True):
            est.update(c, n)
        return est.estimate().Q, est.estimate().p

    assert_paths_agree(in_runs, one_at_a_time, (pts, nrm))


def _foot_in_numpy(q, p, u):
    """Projection of points on quadrics as first written: every step in numpy, all points
    still moving together, up to 30 steps."""
    lead, dim = u.shape[:-1], u.shape[-1]
    q = np.broadcast_to(q, lead + (dim, dim)).reshape(-1, dim, dim)
    p = np.broadcast_to(p, lead + (dim,)).reshape(-1, dim)
    u = np.array(u, dtype=float).reshape(-1, dim)
    failure = np.zeros(len(u), dtype=int)
    todo, qt, pt, ut = np.arange(len(u)), q, p, u
    for _ in range(30):
        g = np.einsum("kij,kj->ki", qt, ut) + pt
        gp = g + pt
        s = np.einsum("ki,ki->k", ut, gp) - 1.0
        gg = np.einsum("ki,ki->k", g, g)
        vanish = gg == 0.0
        ut = ut - (s / (2.0 * np.where(vanish, 1.0, gg)))[:, None] * g
        going = ~vanish & ~(np.abs(s) <= 1e-15 * (1.0 + np.abs(np.einsum("ki,ki->k", ut, gp))))
        if going.all():
            continue
        u[todo] = ut
        failure[todo[vanish]] = 1
        todo, qt, pt, ut, s = todo[going], qt[going], pt[going], ut[going], s[going]
        if not todo.size:
            break
    else:
        u[todo] = ut
        failure[todo[np.abs(s) > 1e-9]] = 2
    return u.reshape(lead + (dim,)), failure.reshape(lead)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("count", [1, 3, 9, 40])
def test_curvature_radii_equal_every_step_in_numpy(dim, count, monkeypatch):
    """Compared with the projection stepping every point in numpy to the end (the 2-D one
    finishes its last few points in floats): the same radii and failure codes, bit for bit,
    for random quadrics and points near them, a quadric with no surface near its point
    (Newton wanders for all thirty steps: failure 2), a point at a centre (failure 1) and a
    non-finite one; each point alone and all in one stack."""
    from itsense_cosim.geometry import quadric as estimate

    rng = np.random.default_rng(12 + count)
    q = np.eye(dim) + 0.3 * rng.normal(size=(count, dim, dim))
    q = 0.5 * (q + np.swapaxes(q, 1, 2))
    p = 0.3 * rng.normal(size=(count, dim))
    u = rng.normal(size=(count, dim))
    # No surface near: the 2-D estimate that wandered in a cylinder run, q = -1.0103 I.
    q[0], p[0], u[0] = -1.01030757 * np.eye(dim), 0.0, 0.0
    p[0, :2], u[0, :2] = [0.09204853, -1.00085016], [0.09176328, -0.99124839]
    if count > 2:
        q[1], p[1], u[1] = np.eye(dim), 0.0, 0.0  # the centre of a sphere: g = 0
        u[2, 0] = np.nan
    orientation = np.where(rng.random(count) < 0.5, -1.0, 1.0)
    got = estimate.curvature_radii(q, p, orientation, 0.02, u)
    alone = [estimate.curvature_radii(q[k], p[k], orientation[k], 0.02, u[k])
             for k in range(count)]
    monkeypatch.setattr(estimate, "_foot", _foot_in_numpy)
    want = estimate.curvature_radii(q, p, orientation, 0.02, u)
    assert want[1][0] == 2 and (count < 3 or list(want[1][1:3]) == [1, -1])
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    for k, (radii, failure) in enumerate(alone):
        np.testing.assert_array_equal(radii, want[0][k])
        assert failure == want[1][k]



def _refine_holding_the_jacobian(evaluate, theta):
    """The geometric fit's Levenberg-Marquardt as first written: it keeps the accepted
    step's residuals and Jacobian and forms their sums at every iteration."""
    res, jac = evaluate(theta)
    cost, damping = res @ res, 0.0
    for _ in range(100 * len(theta)):
        hess, grad = jac.T @ jac, jac.T @ res
        weight = np.diag(hess)
        step = np.linalg.solve(hess + damping * np.diag(weight), -grad)
        predicted = -step @ (2.0 * grad + hess @ step)
        if predicted <= 1e-14 * cost or weight @ step**2 <= 1e-28 * (weight @ theta**2):
            return theta + step
        new_res, new_jac = evaluate(theta + step)
        if new_res @ new_res < cost:
            theta, res, jac, cost = theta + step, new_res, new_jac, new_res @ new_res
            damping = 0.0 if damping <= 1e-3 else damping / 10.0
            continue
        damping = max(10.0 * damping, 1e-3)
    return theta


@pytest.mark.parametrize("name,shape,spread", [("circle", "sphere", 0.0),
                                               ("ellipse", "sphere", 0.0),
                                               ("ellipse", "general", 0.3),
                                               ("ellipsoid", "general", 1.0)])
def test_geometric_refinement_equals_the_one_holding_the_jacobian(name, shape, spread):
    """Compared with the refinement that kept each accepted Jacobian: the same parameters,
    bit for bit, with as many evaluations, on noisy contacts, from the least-squares start
    and from starts that many steps away that steps are rejected; and a circle fitted to an
    ellipse (large residuals)."""
    from itsense_cosim.estimation._frame import Frame
    from itsense_cosim.estimation._layout import Layout
    from itsense_cosim.estimation.batch import _refine, contact_rows, geometric_residuals

    _, pts, nrm, dim = _case(name, n=300)
    rng = np.random.default_rng(9)
    pts = pts + rng.normal(scale=1e-4, size=pts.shape)
    start = fit_quadric(pts, nrm, "lsq", shape=shape, length_scale=0.02)
    layout = Layout(dim, shape)
    u = Frame.from_contact(pts[0], nrm[0], 0.02).to_internal(pts)
    evaluate = geometric_residuals(layout, contact_rows(layout, u, nrm), 1e-4 / 0.02, 0.005)
    costs = {"new": [], "old": []}

    def counted(key):
        def run(theta):
            res, jac = evaluate(theta)
            costs[key].append(res @ res)
            return res, jac
        return run

    theta = layout.pack(start._q, start._p)
    theta = theta * (1.0 + spread * np.random.default_rng(1).normal(size=theta.shape))
    got = _refine(counted("new"), theta)
    want = _refine_holding_the_jacobian(counted("old"), theta)
    np.testing.assert_array_equal(got, want)
    assert costs["new"] == costs["old"]
    rejected = sum(c >= min(costs["old"][:k]) for k, c in enumerate(costs["old"]) if k)
    assert rejected > 0 if spread else len(costs["old"]) > 2


def _concatenated_residuals(layout, rows, rel_point, normal_noise, theta):
    """The geometric fit's residuals and Jacobian as first written: each part computed on
    its own, then concatenated."""
    jac_h, phi, bases, along_by = rows
    n, m = len(phi), layout.n_params
    unit_q = layout.unpack(np.eye(m))[0]
    moved_by = np.tensordot(bases, unit_q, axes=([1], [1])).transpose(0, 1, 3, 2).copy()
    half_grad = (jac_h.reshape(-1, m) @ theta).reshape(n, -1)
    grad2 = np.einsum("ni,ni->n", half_grad, half_grad)
    norm = np.sqrt(grad2)
    level = phi @ theta - 1.0
    d_half2 = np.einsum("ni,nim->nm", half_grad, jac_h)
    point = level / (2.0 * rel_point * norm)
    d_point = (phi - (level / grad2)[:, None] * d_half2) * (0.5 / (rel_point * norm))[:, None]
    moved = (moved_by.reshape(-1, m) @ theta).reshape(moved_by.shape[:3])
    spread2 = (normal_noise**2 * grad2[:, None]
               + rel_point**2 * np.einsum("nkj,nkj->nk", moved, moved))
    spread = np.sqrt(spread2)
    along = (along_by.reshape(-1, m) @ theta).reshape(n, -1)
    d_half_spread2 = (normal_noise**2 * d_half2[:, None, :]
                      + rel_point**2 * np.einsum("nkj,nkjm->nkm", moved, moved_by))
    d_tangent = (along_by - (along / spread2)[..., None] * d_half_spread2) / spread[..., None]
    return (np.concatenate([point, (along / spread).ravel()]),
            np.concatenate([d_point, d_tangent.reshape(-1, m)]))


@pytest.mark.parametrize("name,shape", [("circle", "sphere"), ("ellipse", "general"),
                                        ("sphere", "general"), ("ellipsoid", "sphere")])
def test_geometric_residuals_equal_the_concatenated_ones(name, shape):
    """Compared with the residuals and Jacobian computed part by part and concatenated (as
    they were before being computed into their places): the same numbers, bit for bit."""
    from itsense_cosim.estimation._frame import Frame
    from itsense_cosim.estimation._layout import Layout
    from itsense_cosim.estimation.batch import contact_rows, geometric_residuals

    _, pts, nrm, dim = _case(name, n=50)
    rng = np.random.default_rng(11)
    pts = pts + rng.normal(scale=2e-4, size=pts.shape)
    layout = Layout(dim, shape)
    rows = contact_rows(layout, Frame.from_contact(pts[0], nrm[0], 0.03).to_internal(pts), nrm)
    theta = layout.pack(np.eye(dim) + 0.1 * rng.normal(size=(dim, dim)) * (shape == "general"),
                        rng.normal(size=dim))
    got = geometric_residuals(layout, rows, 1e-4 / 0.03, 0.005)(theta)
    want = _concatenated_residuals(layout, rows, 1e-4 / 0.03, 0.005, theta)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("shape", ["sphere", "general"])
def test_planar_rows_and_residuals_equal_the_einsum_forms_as_bits(shape):
    """The planar contact rows and geometric residuals, computed a parameter at a time,
    against the einsum forms of any dimension (Layout.point_row, the tangent rows' einsum,
    the concatenated residuals) compared as bits: noisy contacts with coordinates and
    normal entries of 0.0 and -0.0 among them, at a random parameter vector and at one
    with zeros of both signs."""
    from itsense_cosim.estimation._layout import Layout
    from itsense_cosim.estimation.batch import contact_rows, geometric_residuals

    rng = np.random.default_rng(12)
    layout, count = Layout(2, shape), 300
    u, nrm = rng.normal(size=(count, 2)), rng.normal(size=(count, 2))
    u[rng.integers(0, count, 60), rng.integers(0, 2, 60)] = rng.choice([0.0, -0.0], 60)
    nrm[rng.integers(0, count, 60), 1] = rng.choice([0.0, -0.0], 60)  # a normal keeps one
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    rows = contact_rows(layout, u, nrm)
    jac, bases = rows[0], rows[2]
    want = (layout.point_row(u, jac), np.einsum("nik,nij->nkj", bases, jac))
    for got, expected in zip((rows[1], rows[3]), want, strict=True):
        np.testing.assert_array_equal(got.view(np.uint64), expected.view(np.uint64))
    for theta in (rng.normal(size=layout.n_params),
                  np.array([0.0, -0.0, 1.0, -0.0, 0.5])[-layout.n_params:]):
        got = geometric_residuals(layout, rows, 1e-4 / 0.03, 0.005)(theta)
        expected = _concatenated_residuals(layout, rows, 1e-4 / 0.03, 0.005, theta)
        for g, w in zip(got, expected, strict=True):
            np.testing.assert_array_equal(g.view(np.uint64), w.view(np.uint64))
