"""Honest statuses and refused readings of the surface estimators (issue 26): statuses
against the batch fit's own verdict on the same contacts, radii at a sphere's centre
against the sphere the data came from, and the length of error messages."""

import numpy as np
import pytest

from itsense_cosim._checks import finite_array
from itsense_cosim.errors import ParameterError
from itsense_cosim.estimation import QuadricEstimator, UpdateStatus, fit_quadric

RADIUS = 0.02
CENTER = np.array([0.01, -0.02, 0.03])


def _sphere(n, seed=0):
    """Points (m) and outward normals of a sphere of RADIUS at CENTER, random directions."""
    d = np.random.default_rng(seed).normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    return CENTER + RADIUS * d, d


def test_collinear_points_are_underdetermined():
    """50 points on a line (normals all +z) cannot fix a quadric: every status is
    UNDERDETERMINED, as the batch lsq fit of the same contacts says (not determined), and
    the radii are refused."""
    t = np.linspace(0.0, 0.01, 50)[:, None]
    pts, nrm = t * [1.0, 0.0, 0.0], np.tile([0.0, 0.0, 1.0], (50, 1))
    est = QuadricEstimator(3, "lsq")
    got = est.update_many(pts, nrm)
    assert not fit_quadric(pts, nrm, "lsq").determined
    assert got == [UpdateStatus.UNDERDETERMINED] * 50
    assert est.counts[UpdateStatus.UNDERDETERMINED] == 50 and not est.determined
    with pytest.raises(ParameterError, match="do not determine"):
        est.principal_radii()


@pytest.mark.parametrize("method", ["lsq", "rls", "bias_compensated"])
def test_statuses_turn_ok_where_the_batch_fit_is_determined(method):
    """20 contacts on one circle of the sphere (a plane section: the quadric's out-of-plane
    terms stay free), then 40 spread ones. The status of each contact, in one batch and one
    at a time, is OK exactly from the first contact whose prefix the batch lsq fit
    (fit_quadric, the independent solver) calls determined."""
    t = np.linspace(0.0, 2 * np.pi, 20, endpoint=False)
    ring = np.c_[np.cos(t), np.sin(t), 0 * t]
    spread = _sphere(40, seed=3)[1]
    nrm = np.r_[ring, spread]
    pts = CENTER + RADIUS * nrm
    determined = [fit_quadric(pts[: k + 1], nrm[: k + 1], "lsq").determined for k in range(60)]
    first = determined.index(True)
    assert 20 <= first < 30 and all(determined[first:])
    want = [UpdateStatus.UNDERDETERMINED] * first + [UpdateStatus.OK] * (60 - first)
    whole = QuadricEstimator(3, method)
    assert whole.update_many(pts, nrm) == want
    one = QuadricEstimator(3, method)
    assert [one.update(c, n) for c, n in zip(pts, nrm, strict=True)] == want
    assert whole.counts == one.counts


def test_two_points_give_no_radii():
    """Two contacts of the sphere (the issue's case: radii 29.9 mm and 130 m were read):
    not determined, so the radii are refused, unless asked for anyway."""
    pts, nrm = _sphere(2)
    est = QuadricEstimator(3, "lsq")
    assert est.update_many(pts, nrm) == [UpdateStatus.UNDERDETERMINED] * 2
    for read in (est.principal_radii, est.estimate().principal_radii, est.equivalent_radius):
        with pytest.raises(ParameterError, match="do not determine"):
            read()
    assert est.principal_radii(require_determined=False).shape == (2,)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("method", ["lsq", "rls"])
def test_radii_at_a_sphere_centre_are_refused(seed, method):
    """At the sphere's centre (known from the data's construction, and the fit's own
    centre) the gradient of the fitted form vanishes: computed here from homogeneous(),
    2 (A r + b) is below 1e-9 of its terms. principal_radii raises instead of the flat
    [inf, inf] it returned; from 1e-6 R to 0.5 R off the centre it gives the sphere's
    radius."""
    pts, nrm = _sphere(100, seed)
    est = QuadricEstimator(3, method)
    est.update_many(pts, nrm)
    fit = est.estimate()
    a, b, _ = fit.homogeneous()
    assert np.linalg.norm(a @ CENTER + b) < 1e-9 * np.linalg.norm(np.abs(a) @ np.abs(CENTER))
    for centre in (CENTER, fit.shape().center):
        with pytest.raises(ParameterError, match="gradient of the estimate vanishes"):
            fit.principal_radii(centre)
    direction = nrm[0]
    for offset in (1e-6, 1e-4, 1e-2, 0.5):
        radii = fit.principal_radii(CENTER + offset * RADIUS * direction)
        np.testing.assert_allclose(radii, [RADIUS, RADIUS], rtol=1e-6)


def test_error_message_names_shape_and_first_bad_entry():
    """400 points with a NaN in the last row: the message gives the array's shape and the
    first non-finite entry with its index, not the 6.8 kB of the array."""
    points = np.zeros((401, 3))
    points[400, 1] = np.nan
    points[400, 2] = np.inf
    with pytest.raises(ParameterError) as err:
        finite_array("points", points, (None, 3))
    message = str(err.value)
    assert len(message) < 200
    assert "(401, 3)" in message and "(400, 1)" in message and "2 non-finite" in message
    with pytest.raises(ParameterError, match=r"got nan$"):
        finite_array("tf", float("nan"), ())
    with pytest.raises(ParameterError) as err:
        finite_array("points", [[1.0, "x"]] * 400)
    assert len(str(err.value)) < 200


@pytest.mark.parametrize("dim", [2, 3])
def test_front_end_checks_equal_the_batch_checks(dim):
    """The unit normals and tangent bases FrontEnd.feed_checked hands on against
    checked_contacts of the contacts it hands on, bit for bit (averaged runs of 3 noisy
    sphere contacts, some periods not fed); None when a run's mean normal is zero; and the
    estimators given them (update_together's checked=) against those checking the batch
    themselves: the same statuses, sums, parameters and records."""
    from itsense_cosim.estimation import METHODS, update_together
    from itsense_cosim.estimation.front_end import FrontEnd, checked_contacts

    pts, nrm = _sphere(90, seed=dim)
    pts, nrm = pts[:, :dim] + 1e-4 * nrm[:, :dim], nrm[:, :dim] * 1.3
    fed = np.ones(90)
    fed[[4, 40]] = 0.0
    signals = np.hstack([fed[:, None], np.ones((90, 1)), pts, -nrm, np.zeros((90, 1))])
    at, points, normals, cuts, checked = FrontEnd(dim, 7, 3).feed_checked(signals)
    _, units, bases, finite, directed = checked_contacts(points, normals)
    assert finite.all() and directed.all() and len(at) == 29 and cuts
    np.testing.assert_array_equal(checked[0], units)
    np.testing.assert_array_equal(checked[1], bases)
    signals[13:16, -1 - dim:-1] = 0.0  # the normals of a whole run of 3
    assert FrontEnd(dim, 7, 3).feed_checked(signals)[-1] is None
    given = [QuadricEstimator(dim, m, shape="general") for m in METHODS]
    own = [QuadricEstimator(dim, m, shape="general") for m in METHODS]
    for start, stop in ((0, 12), (12, 29)):
        part = [c for c in cuts if start < c <= stop]
        want = update_together(own, points[start:stop], normals[start:stop],
                               record_at=[c - start for c in part])
        got = update_together(given, points[start:stop], normals[start:stop],
                              record_at=[c - start for c in part],
                              checked=tuple(a[start:stop] for a in checked))
        assert got == want
    for a, b in zip(given, own, strict=True):
        assert a.counts == b.counts
        np.testing.assert_array_equal(a._sums, b._sums)
        np.testing.assert_array_equal(a._theta, b._theta)
        np.testing.assert_array_equal(a.recorded_radii(), b.recorded_radii())


def test_planar_checks_equal_the_compiled_check_bit_for_bit():
    """checked_contacts in 2-D (numpy) against the compiled contact_check folded over the
    same contacts, compared as bits (signs of zeros too): noisy contacts with normals from
    1e-14 to 100 long and entries set to 0, -0, NaN, inf or a tiny value."""
    from itsense_cosim.compiled.folds import fold_states
    from itsense_cosim.estimation.front_end import _check_fold, checked_contacts

    rng = np.random.default_rng(3)
    count = 4000
    points = rng.normal(size=(count, 2)) * 0.02
    normals = rng.normal(size=(count, 2)) * 10.0 ** rng.integers(-14, 3, size=(count, 1))
    special = [0.0, -0.0, np.nan, np.inf, -np.inf, 1e-300, -1e-13, 5e-13]
    for values, share in ((normals, 400), (points, 100)):
        rows = rng.integers(0, count, share)
        values[rows, rng.integers(0, 2, share)] = rng.choice(special, share)
    compiled = fold_states(_check_fold(2), np.zeros(8), np.hstack([points, normals]),
                           np.zeros(0))[:, 1:]
    want = (compiled[0:2].T, compiled[2:4].T, compiled[4:6].T, compiled[6] > 0.5,
            compiled[7] > 0.5)
    got = checked_contacts(points, normals)
    for expected, value in zip(want[:3], got[:3], strict=True):
        np.testing.assert_array_equal(value.view(np.uint64), expected.view(np.uint64))
    for expected, value in zip(want[3:], got[3:], strict=True):
        np.testing.assert_array_equal(value, expected)
    assert not got[3].all() and not got[4].all()
