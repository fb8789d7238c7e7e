"""The test helper that measures a comparison's tolerance from its conditioning
(tests/conditioning.py), checked on a problem whose conditioning is known analytically."""

import numpy as np
import pytest
import scipy.linalg as sla
from conditioning import ULPS, assert_paths_agree, perturb, spread


def test_perturb_moves_floats_by_ulps_and_keeps_equal_values_equal():
    x = np.array([1.0, 1.0, -3.5, 0.0, 1e-300, 2.0])
    y = perturb((x, 3, "a", 2.0), seed=0)
    assert y[1:3] == (3, "a") and isinstance(y[3], float)
    assert y[0][0] == y[0][1] and y[0][3] == 0.0
    rel = np.abs(y[0][[0, 2, 4, 5]] / x[[0, 2, 4, 5]] - 1)
    assert np.all(rel <= ULPS * (1 + 1e-6)) and np.all(rel > 0)
    assert not np.array_equal(perturb(x, seed=1), y[0])


def test_spread_follows_the_condition_number():
    """A solve with the Hilbert matrix of order n: the relative change of its solution under
    relative input perturbations eps is bounded by about cond(H) eps (cond(H_8) = 1.5e10),
    and is far above round-off."""
    h, b = sla.hilbert(8), np.ones(8)
    x = np.linalg.solve(h, b)
    moved = spread(np.linalg.solve, (h, b))["result"]
    rel = np.abs(moved).max() / np.abs(x).max()
    assert 1e-9 < rel < np.linalg.cond(h) * ULPS * 10


def test_a_round_off_tolerance_on_an_ill_conditioned_comparison_fails():
    """Two paths to one ill-conditioned solution (LU solve, explicit inverse): a 1e-12
    tolerance is below their conditioning and fails, as it would on another machine, while
    the measured tolerance holds on the inputs and on perturbed ones."""
    h, b = sla.hilbert(10), np.ones(10)

    def by_inverse(h, b):
        return np.linalg.inv(h) @ b

    tol = assert_paths_agree(np.linalg.solve, by_inverse, (h, b))["result"]
    assert tol.max() > 1e-12 * np.abs(np.linalg.solve(h, b)).max()
    with pytest.raises(AssertionError):
        assert_paths_agree(np.linalg.solve, by_inverse, (h, b), margin=0.0)


def test_paths_that_really_differ_fail():
    with pytest.raises(AssertionError, match="result"):
        assert_paths_agree(np.sin, lambda x: np.sin(x) + 1e-9, (np.linspace(0, 1, 5),))


def test_entries_nan_in_both_paths_agree():
    """A result undefined (NaN) at the same entries of both paths agrees there; NaN in one
    path only does not."""
    x = np.array([1.0, np.nan, 2.0])
    assert_paths_agree(lambda x: 2.0 * x, lambda x: x + x, (x,))
    with pytest.raises(AssertionError, match="result"):
        assert_paths_agree(lambda x: 2.0 * x, lambda x: np.where(np.isnan(x), 0.0, x + x),
                           (x,))
