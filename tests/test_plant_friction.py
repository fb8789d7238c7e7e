"""LuGre / elasto-plastic friction: the Canudas de Wit 1995 benchmark and presliding."""

import casadi as ca
import numpy as np
import pytest
from scipy.signal import find_peaks

from itsense_cosim.errors import ParameterError
from itsense_cosim.plant.friction import FrictionCoefficients, lugre
from itsense_cosim.plant.integrators import fixed_step, simulate_fixed, simulate_reference
from itsense_cosim.plant.mass_spring import ideal_stick_slip, mass_spring_lugre

DT = 1e-4
T_END = 22.0


def _cycles(t, force):
    peaks, _ = find_peaks(force, prominence=0.3)
    troughs, _ = find_peaks(-force, prominence=0.3)
    return np.diff(t[peaks]), force[peaks], force[troughs]


@pytest.fixture(scope="module")
def stick_slip():
    bench = mass_spring_lugre("lugre")
    p = bench.param_vector()
    t = np.arange(0.0, T_END + 1e-9, 1e-3)
    ref = simulate_reference(bench.rhs, np.zeros(3), [0.0], p, t)
    fixed = simulate_fixed(fixed_step(bench.rhs, "ros2", DT), np.zeros(3), [0.0], p,
                           round(T_END / DT))[::10]
    k = p[bench.parameters.index("spring_stiffness")]
    return t, k * ref[:, 0], k * fixed[:, 0], ref, p


def test_stick_slip_appears_from_rest(stick_slip):
    """Compared with the definition of stick-slip: starting at rest, the mass alternates
    between sticking (|v| < 1 mm/s, far below V = 0.1 m/s) and slipping, and the spring force
    cycles by more than 0.5 N (the Fs - Fc gap)."""
    t, f_ref, _, ref, _ = stick_slip
    late = t > 8.0
    sticking = np.abs(ref[late, 1]) < 1e-3
    assert 0.3 < sticking.mean() < 0.9
    assert np.ptp(f_ref[late]) > 0.5
    assert ref[late, 1].max() > 0.2


def test_stick_slip_fixed_step_matches_cvodes(stick_slip):
    """ROS2 at 1e-4 s against CVODES (rtol 1e-10): stick-slip period and spring-force range.
    Measured: periods equal to the 1 ms output grid, force extremes within 3e-6 N."""
    t, f_ref, f_fix, _, _ = stick_slip
    per_ref, max_ref, min_ref = _cycles(t, f_ref)
    per_fix, max_fix, min_fix = _cycles(t, f_fix)
    assert len(per_ref) >= 2 and len(per_fix) == len(per_ref)
    np.testing.assert_allclose(per_fix, per_ref, atol=2e-3)
    np.testing.assert_allclose(max_fix, max_ref, atol=1e-4)
    np.testing.assert_allclose(min_fix, min_ref, atol=1e-4)


def test_stick_slip_near_ideal_formula(stick_slip):
    """Compared with ideal Coulomb stick-slip (ideal_stick_slip): the breakaway force is Fs
    (within 1 %), the slip phase is the half-oscillation of sqrt(k/m) and the stick phase is
    the force range over k V, so the period (Fmax - Fmin)/(kV) + t_slip agrees within 3 %.
    The force minimum lies above the ideal 2 Fc - Fs = 0.5 N (measured 0.74 N), because
    Stribeck and viscous friction make sliding friction exceed Fc and damp the slip swing;
    the whole period (6.36 s) is thus 16 % below the ideal 7.61 s."""
    t, f_ref, _, _, p = stick_slip
    periods, maxima, minima = _cycles(t, f_ref)
    ideal = ideal_stick_slip(1.0, 2.0, 0.1, 1.5, 1.0)
    np.testing.assert_allclose(maxima, ideal["force_max"], rtol=0.01)
    assert np.all(minima > ideal["force_min"]) and np.all(minima < 1.0)
    predicted = (maxima.mean() - minima.mean()) / (2.0 * 0.1) + ideal["slip_time"]
    np.testing.assert_allclose(periods, predicted, rtol=0.03)
    np.testing.assert_allclose(periods, ideal["period"], rtol=0.2)


def _oscillate(model, bias, amplitude, cycles=8, freq=2.0):
    """Mass (no spring, no drive) under force bias + amplitude sin(2 pi f t)."""
    bench = mass_spring_lugre(model)
    p = bench.param_vector(spring_stiffness=0.0, drive_velocity=0.0)
    dt = 1e-4
    t = np.arange(0.0, cycles / freq, dt)
    force = bias + amplitude * np.sin(2 * np.pi * freq * t)
    x = simulate_fixed(fixed_step(bench.rhs, "ros2", dt), np.zeros(3), force[:, None], p, t.size)
    out = bench.outputs(x[:-1].T, force[None, :], p)
    return t, -x[:-1, 0], np.asarray(out[1]).ravel(), p


def test_presliding_hysteresis():
    """Compared with the elastic presliding limit: under an oscillating force of half the
    Coulomb level the displacement stays within the presliding range Fs / sigma0 = 15 um,
    its amplitude is close to the bristle's elastic F / sigma0 (within 30 %), and the
    friction-displacement loop encloses a positive area (hysteresis, energy dissipated)."""
    t, pos, friction, _ = _oscillate("lugre", 0.0, 0.5)
    last = t >= t[-1] - 0.5
    assert np.abs(pos).max() < 1.5 / 1e5
    np.testing.assert_allclose(np.ptp(pos[last]) / 2, 0.5 / 1e5, rtol=0.3)
    area = np.trapezoid(friction[last], pos[last])
    assert abs(area) > 1e-3 * 0.5 * np.ptp(pos[last])


def test_elastoplastic_removes_drift():
    """Compared with Dupont et al. 2002: a biased oscillating load below breakaway
    (0.3 + 0.3 sin) makes plain LuGre creep a little every cycle, while the elasto-plastic
    variant stays elastic: its position at the end of each cycle does not change."""
    t, pos_l, _, _ = _oscillate("lugre", 0.3, 0.3)
    _, pos_e, _, _ = _oscillate("elastoplastic", 0.3, 0.3)
    ends = np.searchsorted(t, np.arange(1, 8) / 2.0) - 1
    drift_l = np.diff(pos_l[ends])
    drift_e = np.diff(pos_e[ends])
    assert np.all(drift_l > 1e-8)
    assert np.abs(drift_e[1:]).max() < 1e-3 * drift_l.min()


def test_vector_form_matches_scalar():
    """Compared with the scalar model: a 3-D tangent slip along one axis gives the scalar
    force along that axis and none across it (isotropy of the vector form)."""
    c = FrictionCoefficients(0.7, 0.9, 1e-3, 4500.0, 10.0, 0.1, 1e-3, 0.7)
    z3, v3 = ca.SX.sym("z", 3), ca.SX.sym("v", 3)
    z1, v1 = ca.SX.sym("z1"), ca.SX.sym("v1")
    f3 = ca.Function("f3", [z3, v3], list(lugre(z3, v3, 2.0, c)))
    f1 = ca.Function("f1", [z1, v1], list(lugre(z1, v1, 2.0, c)))
    for zv, vv in [(5e-5, 2e-3), (-1e-4, 0.05), (1e-4, -3e-4)]:
        zd3, force3 = f3([0, zv, 0], [0, vv, 0])
        zd1, force1 = f1(zv, vv)
        np.testing.assert_allclose(np.asarray(force3).ravel(), [0, float(force1), 0],
                                   rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(float(zd3[1]), float(zd1), rtol=1e-9)


@pytest.mark.parametrize(("overrides", "name"), [
    ({"friction_mu_s": 0.5}, "friction_mu_s"),
    ({"friction_sigma0": -1.0}, "friction_sigma0"),
    ({"friction_sigma1": -1.0}, "friction_sigma1"),
    ({"friction_v_s": 0.0}, "friction_v_s"),
])
def test_bad_friction_parameters(overrides, name):
    """Fs < Fc, negative stiffness or damping, zero Stribeck velocity: ParameterError that
    names the parameter and the allowed range."""
    bench = mass_spring_lugre()
    with pytest.raises(ParameterError, match=name):
        bench.param_vector(**overrides)


def test_elastoplastic_blend_is_duponts_half_sine():
    """Compared with numpy's sine: the blend of alpha between z_ba and z_ss, written out from
    Dupont et al. (2002) as 0.5 sin(pi (|z| - (z_ss + z_ba) / 2) / (z_ss - z_ba)) + 0.5,
    0 below z_ba and 1 above z_ss, for a bristle loaded along the slip (z . v > 0)."""
    c = FrictionCoefficients(0.7, 0.9, 1e-3, 4500.0, 10.0, 0.1, 1e-3, 0.7)
    v = 2e-3
    g = c.mu_c + (c.mu_s - c.mu_c) * np.exp(-((np.hypot(v, 1e-6) / c.v_s) ** 2))
    z_ss, z_ba = g / c.sigma0, c.breakaway_ratio * c.mu_c / c.sigma0
    zs = np.concatenate([np.linspace(0.0, 1.2 * z_ss, 4001), [z_ba, z_ss]])
    z = ca.SX.sym("z")
    zdot, _ = lugre(z, ca.DM(v), ca.DM(1.0), c)
    rate = ca.Function("rate", [z], [zdot])
    # zdot = v - alpha sigma0 |v| z / g, so alpha follows from the rate.
    speed = np.hypot(v, 1e-6)
    alpha = (v - np.asarray(rate(zs)).ravel()) * g / (c.sigma0 * speed * np.maximum(zs, 1e-300))
    z_abs = np.sqrt(zs**2 + 1e-24)
    want = np.where(z_abs <= z_ba, 0.0, np.where(
        z_abs >= z_ss, 1.0,
        0.5 * np.sin(np.pi * (z_abs - 0.5 * (z_ss + z_ba)) / (z_ss - z_ba)) + 0.5))
    np.testing.assert_allclose(alpha[1:], want[1:], rtol=0, atol=1e-12)
    assert 0.0 < want[(zs > z_ba) & (zs < z_ss)].min() and want.max() == 1.0
