"""Stick-slip of the Canudas de Wit benchmark: linear analysis against simulation (the map of
regimes and its prediction are in test_stick_slip_prediction.py)."""

import math

import casadi as ca
import numpy as np
import pytest

from itsense_cosim.design.stick_slip import (
    critical_velocity,
    simulate_drag,
    sliding_poles,
    stable_stiffness,
    sticks_again,
    table_i_coefficients,
)
from itsense_cosim.errors import ParameterError
from itsense_cosim.plant import ideal_stick_slip, mass_spring_lugre
from itsense_cosim.plant.friction import SPEED_EPS

C = table_i_coefficients()


def _steady_sliding(k, v):
    speed = math.hypot(v, SPEED_EPS)
    g = C.mu_c + (C.mu_s - C.mu_c) * math.exp(-((speed / C.v_s) ** 2))
    z = g * v / (C.sigma0 * speed)  # z' = 0 with the smoothed |v| of the plant
    return np.array([(C.sigma0 * z + C.sigma2 * v) / k, v, z])


@pytest.mark.parametrize(("k", "v"), [(2.0, 0.1), (2.0, 1e-3), (1e3, 3e-4), (50.0, 2e-3)])
def test_sliding_poles_match_casadi_jacobian(k, v):
    """The hand-derived cubic against the eigenvalues of ca.jacobian of the benchmark rhs."""
    bench = mass_spring_lugre()
    p = bench.param_vector(spring_stiffness=k, drive_velocity=v)
    x0 = _steady_sliding(k, v)
    assert np.allclose(np.asarray(bench.rhs(x0, 0.0, p)).ravel(), 0.0, atol=1e-9)
    x = ca.SX.sym("x", 3)
    jac = ca.Function("j", [x], [ca.jacobian(bench.rhs(x, 0.0, p), x)])
    eig = np.sort_complex(np.linalg.eigvals(np.asarray(jac(x0))))
    mine = np.sort_complex(sliding_poles(1.0, k, v, C))
    # the plant smooths |v| over SPEED_EPS = 1e-6 m/s, the cubic does not: 1e-4 at 0.3 mm/s
    assert np.allclose(mine, eig, rtol=1e-3, atol=1e-6 * np.abs(eig).max())


def test_stiffness_and_velocity_boundaries_match_the_poles():
    """The Routh-Hurwitz bounds against the sign of the largest real pole on each side."""
    v = 1e-4
    damped = C._replace(sigma2=5.0)  # Table I slides unstably at 0.1 mm/s for any k
    low, high = stable_stiffness(1.0, v, damped)
    assert 1e3 < low < 1e4 and high == math.inf
    assert sliding_poles(1.0, 0.99 * low, v, damped).real.max() > 0
    assert sliding_poles(1.0, 1.01 * low, v, damped).real.max() < 0
    for speed in (1e-4, 1e-3):
        assert stable_stiffness(1.0, speed, C) == (math.inf, math.inf)
        assert all(sliding_poles(1.0, k, speed, C).real.max() > 0 for k in (1.0, 1e2, 1e5))
    vc = critical_velocity(1.0, 2.0, C)
    assert 1e-3 < vc < 1e-2
    assert sliding_poles(1.0, 2.0, 0.99 * vc, C).real.max() > 0
    assert sliding_poles(1.0, 2.0, 1.01 * vc, C).real.max() < 0


def test_period_and_force_range_match_ideal_stick_slip():
    """Nearly ideal LuGre (no viscous friction) against the analytic static/kinetic cycle;
    Table I's viscous friction shortens the cycle (reported, loosely bounded)."""
    for k, v in ((2.0, 0.1), (50.0, 0.01)):
        ideal = ideal_stick_slip(1.0, k, v, C.mu_s, C.mu_c)
        run = simulate_drag(k, v, 8 * ideal["period"], n_samples=20001, friction_sigma2=0.0)
        assert run.sticks
        assert run.period == pytest.approx(ideal["period"], rel=0.05)
        assert run.force_max == pytest.approx(ideal["force_max"], abs=0.03)
        assert run.force_min == pytest.approx(ideal["force_min"], abs=0.05)
    table_i = simulate_drag(2.0, 0.1, 60.0, n_samples=20001)
    assert table_i.period == pytest.approx(7.61, rel=0.2)


def test_table_i_is_bistable():
    """Table I: the sliding poles are stable and a perturbed sliding run stays sliding,
    yet the run from rest sticks and slips (the paper's Fig. 5)."""
    assert sliding_poles(1.0, 2.0, 0.1, C).real.max() < 0
    from_rest = simulate_drag(2.0, 0.1, 40.0)
    x0 = _steady_sliding(2.0, 0.1) * np.array([1.0, 1.05, 1.0])
    near = simulate_drag(2.0, 0.1, 40.0, x0=x0)
    assert from_rest.sticks and not near.sticks
    assert sticks_again(1.0, 2.0, 0.1, C)


def test_sticks_again_limits():
    """Without damping every slip ends in a stick (ideal cycle); overdamped, none does."""
    ideal = C._replace(sigma2=0.0)
    assert all(sticks_again(1.0, k, v, ideal) for k in (1.0, 1e3) for v in (1e-3, 1.0))
    assert not sticks_again(1.0, 1.0, 1e-3, C._replace(sigma2=3.0))


def test_bad_input():
    with pytest.raises(ParameterError, match="velocity"):
        sliding_poles(1.0, 2.0, 0.0, C)
    with pytest.raises(ParameterError, match="horizon"):
        simulate_drag(2.0, 0.1, -1.0)
