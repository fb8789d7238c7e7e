"""Bias-compensated estimation (issue 9): on known surfaces with noise of a stated covariance,
plain least squares is biased and the compensated estimate is not; its recursive sums equal
an independent batch computation; noiseless data, the guard and bad data."""

import numpy as np
import pytest
import scipy.linalg

from itsense_cosim.errors import ITSenseError
from itsense_cosim.estimation import QuadricEstimator, UpdateStatus
from itsense_cosim.geometry import Cylinder, Ellipsoid, Sphere, rotation_matrix

# IT-sensing noise as the Nano17 gives it at the contacts of the spatial scenarios: the contact
# slides along the fingertip (radius of curvature RHO) by SIG_T per tangent axis, which tilts
# the normal by -slide / RHO, plus SIG_PERP along the normal. Its covariance, to first order,
# with P = I - n n^T: point SIG_T^2 P + SIG_PERP^2 n n^T, normal (SIG_T / RHO)^2 P, point and
# normal -(SIG_T^2 / RHO) P. Not the shape of the estimator's model (isotropic, independent),
# of which only the level is fitted.
SIG_T, SIG_PERP, RHO = 7e-5, 7e-6, 8.6e-3
UP = np.array([0.0, 1.0, 0.0])
CENTER = np.array([0.05, -0.1, 0.0])
HALF = 0.006  # m: the scenarios' 12 mm square patch on the top of the object


def _tangents(normals):
    """Orthonormal tangent bases of 3-D unit normals, shape (N, 3, 2)."""
    axis = np.eye(3)[np.argmin(np.abs(normals), axis=1)]
    first = np.cross(normals, axis)
    first /= np.linalg.norm(first, axis=1, keepdims=True)
    return np.stack([first, np.cross(normals, first)], 2)


def _patch(name, n, rng):
    """(points, outward normals, patch centre, analytic principal radii there) on a 12 mm
    patch of a 25 mm sphere, a 19 mm cylinder whose axis is turned 25 degrees about the
    vertical, or a 30 x 25 x 22 mm ellipsoid turned 17 degrees (radii c^2 / b and a^2 / b at
    the end of its b axis); normals from the geometry surfaces."""
    a, b = rng.uniform(-HALF, HALF, (2, n))
    if name == "sphere":
        surface, radii, top = Sphere(0.025, CENTER), [0.025, 0.025], 0.025
        points = CENTER + np.c_[a, np.sqrt(0.025**2 - a**2 - b**2), b]
    elif name == "cylinder":
        rot = rotation_matrix(UP, 0.4363)
        surface, radii, top = Cylinder(0.019, rot[:, 2], CENTER), [0.019, np.inf], 0.019
        angle = (a / 0.019)[:, None]
        points = (CENTER + b[:, None] * rot[:, 2]
                  + 0.019 * (np.cos(angle) * UP + np.sin(angle) * rot[:, 0]))
    else:
        rot, (sa, sb, sc) = rotation_matrix(UP, 0.3), (0.030, 0.025, 0.022)
        surface, radii, top = Ellipsoid((sa, sb, sc), CENTER, rot), [sc**2 / sb, sa**2 / sb], sb
        points = CENTER + np.c_[a, sb * np.sqrt(1 - (a / sa)**2 - (b / sc)**2), b] @ rot.T
    return points, surface.normal(points), CENTER + top * UP, np.array(radii)


def _it_noise(points, normals, rng):
    """Noisy copies of exact contacts: the IT-sensing noise described at SIG_T."""
    slide = np.einsum("nij,nj->ni", _tangents(normals),
                      rng.normal(scale=SIG_T, size=(len(points), 2)))
    noisy = points + slide + rng.normal(scale=SIG_PERP, size=(len(points), 1)) * normals
    tilted = normals - slide / RHO
    return noisy, tilted / np.linalg.norm(tilted, axis=1, keepdims=True)


def _bias(errors):
    """Mean of the replicates' errors and its standard error s / sqrt(replicates)."""
    errors = np.asarray(errors)
    return errors.mean(0), errors.std(0, ddof=1) / np.sqrt(len(errors))


REPLICATES, CONTACTS = 6, 6000


@pytest.mark.parametrize("name", ["sphere", "cylinder", "ellipsoid"])
def test_compensation_removes_the_bias(name):
    """Against the analytic principal radii at the patch centre (a cylinder's finite one),
    over 6 replicates of 6000 contacts with the IT noise above (0.07 mm, 0.47 degree): plain
    least squares on the same rows (fit()) is off by more than 5 mm, over 20 standard errors
    of the replicates' mean; the compensated estimate's mean error is within 0.1 mm and
    within a bound from the sample size: 4 standard errors (s / sqrt(6), s the replicates'
    spread, which shrinks as 1 / sqrt(contacts)) plus 10 / 6000 of the plain bias. The
    estimate is consistent, not unbiased at a finite size: its noise level is the minimum
    of a sum of squares in which 10 parameters are fitted, low by about 10 / contacts, and
    that fraction of the bias stays uncompensated."""
    rng = np.random.default_rng(7)
    plain, compensated = [], []
    for _ in range(REPLICATES):
        points, normals, centre, radii = _patch(name, CONTACTS, rng)
        est = QuadricEstimator(3, "bias_compensated")
        est.update_many(*_it_noise(points, normals, rng))
        curved = np.isfinite(radii)
        plain.append((est.fit().principal_radii(centre) - radii)[curved])
        compensated.append((est.estimate().principal_radii(centre) - radii)[curved])
    plain_bias, se = _bias(plain)
    assert np.all(np.abs(plain_bias) > 5e-3) and np.all(np.abs(plain_bias) > 20 * se)
    bias, se = _bias(compensated)
    assert np.all(np.abs(bias) <= 4 * se + 10 / CONTACTS * np.abs(plain_bias))
    assert np.all(np.abs(bias) < 1e-4)


def test_conic_bias_and_noise_level():
    """2-D, against the true 19 mm radius at the middle of a 40 degree arc (the planar
    finger on the paper's 38 mm cylinder), 8 replicates of 3000 contacts with isotropic
    Gaussian noise twice the estimator's model (0.2 mm per axis, 0.01 rad): plain least
    squares is biased by more than 20 standard errors, the compensated radius is within 4,
    and the estimated noise level, a factor on the model's variances, is 2^2 = 4 within 4
    standard errors."""
    rng = np.random.default_rng(3)
    radius, centre = 0.019, np.array([0.05, -0.09])
    plain, compensated, levels = [], [], []
    for _ in range(8):
        t = np.pi / 2 + np.deg2rad(20.0) * rng.uniform(-1, 1, 3000)
        points = centre + radius * np.c_[np.cos(t), np.sin(t)] + rng.normal(
            scale=2e-4, size=(3000, 2))
        t_meas = t + rng.normal(scale=0.01, size=3000)
        est = QuadricEstimator(2, "bias_compensated", point_noise=1e-4, normal_noise=0.005)
        est.update_many(points, np.c_[np.cos(t_meas), np.sin(t_meas)])
        middle = centre + [0.0, radius]
        plain.append(est.fit().equivalent_radius(middle) - radius)
        compensated.append(est.estimate().equivalent_radius(middle) - radius)
        levels.append(est.noise_scale)
    mean, se = _bias(plain)
    assert abs(mean) > 20 * se
    mean, se = _bias(compensated)
    assert abs(mean) <= 4 * se
    mean, se = _bias(levels)
    assert abs(mean - 4.0) <= 4 * se


# Explicit rows for the recursion test, written out from eq. 6 independently of the
# estimator's layout: the point row phi with phi theta = u^T Q u + 2 p^T u and J with
# J theta = Q u + p, for theta = (q11 q22 q12 p1 p2), (q11 q22 q33 q12 q23 q13 p1 p2 p3) and
# (q p1 p2 p3) for Q = q I.
def _rows_2d(u):
    x, y = u
    return (np.array([x * x, y * y, 2 * x * y, 2 * x, 2 * y]),
            np.array([[x, 0, y, 1, 0], [0, y, x, 0, 1]], dtype=float))


def _rows_3d(u):
    x, y, z = u
    phi = np.array([x * x, y * y, z * z, 2 * x * y, 2 * y * z, 2 * x * z, 2 * x, 2 * y, 2 * z])
    jac = np.array([[x, 0, 0, y, 0, z, 1, 0, 0], [0, y, 0, x, z, 0, 0, 1, 0],
                    [0, 0, z, 0, y, x, 0, 0, 1]], dtype=float)
    return phi, jac


def _rows_sphere(u):
    return np.concatenate([[u @ u], 2 * u]), np.c_[u, np.eye(3)]


def _unpack(theta, dim, shape):
    if shape == "sphere":
        return theta[0] * np.eye(dim), theta[1:]
    q = np.zeros((dim, dim))
    pairs = [(0, 0), (1, 1), (0, 1)] if dim == 2 else [(0, 0), (1, 1), (2, 2), (0, 1), (1, 2),
                                                       (0, 2)]
    for value, (i, j) in zip(theta, pairs, strict=False):
        q[i, j] = q[j, i] = value
    return q, theta[len(pairs):]


def _second_derivative(f, step=1e-3):
    """f''(0) by the five-point stencil (exact for polynomials up to degree 5)."""
    return (-f(2 * step) + 16 * f(step) - 30 * f(0.0) + 16 * f(-step) - f(-2 * step)) / (
        12 * step**2)


@pytest.mark.parametrize(("dim", "shape", "rows"), [(2, "general", _rows_2d),
                                                    (3, "general", _rows_3d),
                                                    (3, "sphere", _rows_sphere)])
def test_recursive_sums_equal_batch_computation(dim, shape, rows):
    """Against a batch computation written independently here: the augmented normal matrix
    M of the weighted rows (point row and tangent rows, target column), its expected noise
    term N as half the second derivative of each contact's contribution along the model's
    noise directions (points along the axes, normals turned on the unit sphere towards each
    tangent; five-point finite differences), the noise level c as the largest value with
    M - c N positive semi-definite (scipy's generalised eigenvalues) and the solution of the
    compensated equations. The online estimator fed one contact at a time gives the same
    level and surface to 1e-7."""
    rng = np.random.default_rng(4)
    semi = [0.03, 0.02, 0.025][:dim] if shape == "general" else [0.02] * dim
    direction = rng.normal(size=(40, dim))
    normals = direction / np.linalg.norm(direction, axis=1, keepdims=True)
    points = semi * normals + rng.normal(scale=2e-4, size=(40, dim))
    normals = normals / np.asarray(semi) + rng.normal(scale=0.5, size=(40, dim))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    scale, point_noise, normal_noise = 0.02, 1e-4, 0.005
    est = QuadricEstimator(dim, "bias_compensated", shape=shape, length_scale=scale,
                           point_noise=point_noise, normal_noise=normal_noise)
    for c, n in zip(points, normals, strict=True):
        assert est.update(c, n).accepted

    origin = points[0] + scale * normals[0]  # the estimation frame of the class docstring
    wp, wn = scale / (2 * point_noise), 1 / normal_noise

    def contribution(u, n):
        phi, jac = rows(u)
        point = wp * np.append(phi, -1.0)
        tangent = wn * (np.eye(dim) - np.outer(n, n)) @ np.c_[jac, np.zeros(dim)]
        return np.outer(point, point) + tangent.T @ tangent

    size = len(rows(np.ones(dim))[0]) + 1
    m_sum, n_sum = np.zeros((size, size)), np.zeros((size, size))
    for c, n in zip(points, normals, strict=True):
        u = (c - origin) / scale
        m_sum += contribution(u, n)
        for e in np.eye(dim):
            n_sum += 0.5 * (point_noise / scale) ** 2 * _second_derivative(
                lambda h, e=e, u=u, n=n: contribution(u + h * e, n))
        for t in scipy.linalg.null_space(n[None]).T:
            n_sum += 0.5 * normal_noise**2 * _second_derivative(
                lambda h, t=t, u=u, n=n: contribution(u, np.cos(h) * n + np.sin(h) * t))
    level = 1.0 / scipy.linalg.eigh(n_sum, m_sum, eigvals_only=True)[-1]
    compensated = m_sum - level * n_sum
    theta = np.linalg.solve(compensated[:-1, :-1], -compensated[:-1, -1])
    q, p = _unpack(theta, dim, shape)
    form = np.concatenate([(q / scale**2).ravel(), p / scale - q @ origin / scale**2,
                           [origin @ q @ origin / scale**2 - 2 * p @ origin / scale - 1]])

    assert est.noise_scale == pytest.approx(level, rel=1e-7)
    a, b, c = est.estimate().homogeneous()
    ours = np.concatenate([a.ravel(), b, [c]])
    ours, form = ours / np.linalg.norm(ours), form / np.linalg.norm(form)
    np.testing.assert_allclose(ours * np.sign(ours @ form), form, rtol=0, atol=1e-7)


def test_noiseless_data_need_no_compensation():
    """Against the geometry's as_quadric(): exact samples of an ellipsoid show no noise
    (level 0 to rounding) and give its Q and p to 1e-9 relative, like "lsq"."""
    surface = Ellipsoid([0.04, 0.03, 0.02], CENTER, rotation_matrix([1.0, 2.0, 0.5], 0.7))
    points = surface.support_point(np.random.default_rng(0).normal(size=(150, 3)))
    est = QuadricEstimator(3, "bias_compensated")
    for c, n in zip(points, surface.normal(points), strict=True):
        est.update(c, n)
    assert est.noise_scale < 1e-9
    truth = surface.as_quadric()
    size = max(np.abs(truth.Q).max(), np.abs(truth.p).max())
    np.testing.assert_allclose(est.Q, truth.Q, rtol=0, atol=1e-9 * size)
    np.testing.assert_allclose(est.p, truth.p, rtol=0, atol=1e-9 * size)


def test_guard_and_bad_data():
    """As for the other methods: 30 samples on 0.2 mm of a 30 mm circle are reported
    undetermined and the guarded estimate still passes within 5 um of them; NaN, a wrong
    shape, a zero normal and a repeated point are flagged and leave the estimate unchanged;
    noise_scale is refused for a method that estimates none."""
    rng = np.random.default_rng(5)
    t = np.pi / 2 + np.linspace(-1, 1, 30) * 0.1e-3 / 0.03
    points = 0.03 * np.c_[np.cos(t), np.sin(t)] + rng.normal(scale=1e-6, size=(30, 2))
    t_meas = t + rng.normal(scale=1e-3, size=30)
    est = QuadricEstimator(2, "bias_compensated", point_noise=1e-6, normal_noise=1e-3,
                           min_excitation=1e-8)
    for c, n in zip(points, np.c_[np.cos(t_meas), np.sin(t_meas)], strict=True):
        est.update(c, n)
    fit = est.estimate()
    assert not fit.determined and not est.determined
    assert np.abs(fit.sampson_distance(points)).max() < 5e-6
    before = est.Q.copy(), est.p.copy()
    for (c, n), status in [(([np.nan, 0.0], [0.0, 1.0]), UpdateStatus.NOT_FINITE),
                           (([0.0, 0.0, 0.0], [0.0, 1.0]), UpdateStatus.BAD_SHAPE),
                           ((points[3], [0.0, 0.0]), UpdateStatus.ZERO_NORMAL),
                           ((points[-1], [0.0, 1.0]), UpdateStatus.REPEATED)]:
        assert est.update(c, n) is status
    np.testing.assert_array_equal(est.Q, before[0])
    np.testing.assert_array_equal(est.p, before[1])
    with pytest.raises(ITSenseError, match="noise_scale"):
        _ = QuadricEstimator(2, "lsq").noise_scale
