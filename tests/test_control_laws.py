"""The control laws of the paper's eqs. 1-5 against values computed by hand."""

import casadi as ca
import numpy as np
import pytest

from itsense_cosim.control.laws import (
    damped_pseudo_inverse,
    friction_compensation_torque,
    normal_force_error_torque,
    normal_force_torque,
    pid_update,
    tangent_projector,
)

# A planar 2-joint Jacobian (m/rad) of a contact point, rows x, y, z.
J = ca.DM([[-0.03, -0.02], [0.05, 0.01], [0.0, 0.0]])
N = ca.DM([0.0, -1.0, 0.0])  # fingertip outward normal: pointing down into the object


def _np(v):
    return np.asarray(v).ravel()


def test_normal_force_law():
    """Eqs. 1-2 with f_d = 1 N, f_n = 0.8 N: e_tau = J^T (0.2 n) = (-0.01, -0.002) N m and
    tau_n = f_d J^T n + PID = (-0.05, -0.01) + PID."""
    e_tau = normal_force_error_torque(J, N, 0.8, 1.0)
    np.testing.assert_allclose(_np(e_tau), [-0.01, -0.002], atol=1e-15)
    tau = normal_force_torque(J, N, 1.0, ca.DM([0.001, 0.002]))
    np.testing.assert_allclose(_np(tau), [-0.049, -0.008], atol=1e-15)


def test_friction_compensation_law():
    """Eq. 5: the sensor reads f_tip = (0.3, 1.0, 0) N on the fingertip (friction +x, the
    object pushing up); the finger applies f_c = -f_tip, whose tangential part is (-0.3, 0, 0),
    so tau_f = J^T (-0.3, 0, 0) = (0.009, 0.006) N m."""
    tau = friction_compensation_torque(J, ca.DM([0.3, 1.0, 0.0]), N)
    np.testing.assert_allclose(_np(tau), [0.009, 0.006], atol=1e-15)


def test_tangent_projector_and_pseudo_inverse():
    """I - n n^T removes the normal part; with zero damping the pseudo-inverse of a full-rank
    Jacobian inverts it on its range (J^+ J = I); damping bounds it near a singularity."""
    p = _np(tangent_projector(N) @ ca.DM([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(p, [0.1, 0.0, 0.3], atol=1e-15)
    np.testing.assert_allclose(np.asarray(damped_pseudo_inverse(J, 0.0) @ J), np.eye(2),
                               atol=1e-12)
    singular = ca.DM([[0.05, 0.05], [0.0, 0.0], [0.0, 0.0]])
    gain = np.abs(np.asarray(damped_pseudo_inverse(singular, 2e-3))).max()
    assert gain < 1.0 / (2 * 2e-3)  # bounded by 1 / (2 damping), not infinite


def test_pid_step_by_hand():
    """One step from rest with e = 0.5, T = 1 ms, kp 2, ki 10, kd 0.1, tf 4 ms:
    integral 5e-4, derivative (0.5 - 0) / 5 ms = 100, action 1 + 5e-3 + 10 = 11.005."""
    act, integ, prev, der = pid_update(ca.DM(0.5), 0.0, 0.0, 0.0, (2.0, 10.0, 0.1, 0.004),
                                       1e-3, 100.0, 1.0)
    assert float(integ) == pytest.approx(5e-4)
    assert float(der) == pytest.approx(100.0)
    assert float(act) == pytest.approx(11.005)
    assert float(prev) == 0.5


def test_pid_integrates_what_it_is_given_to_integrate():
    """With ``integrated`` the integral accumulates it (a predicted error) while the
    proportional and derivative terms read ``error``: 0.5 read, 0.3 integrated, gains 2, 10,
    0.1 at 1 ms give an integral of 3e-4 and 2 * 0.5 + 10 * 3e-4 + 0.1 * 100 = 11.003."""
    act, integ, prev, der = pid_update(ca.DM(0.5), 0.0, 0.0, 0.0, (2.0, 10.0, 0.1, 0.004),
                                       1e-3, 100.0, 1.0, integrated=ca.DM(0.3))
    assert float(integ) == pytest.approx(3e-4)
    assert float(der) == pytest.approx(100.0)
    assert float(act) == pytest.approx(11.003)
    assert float(prev) == 0.5


def test_pid_anti_windup_and_inactive():
    """The integral term is clamped at `limit` (torque units); an inactive loop outputs 0,
    resets its integral and derivative but keeps the error (no derivative kick later)."""
    _, integ, _, _ = pid_update(ca.DM(1.0), 0.2, 0.0, 0.0, (0.0, 10.0, 0.0, 0.0), 1e-3, 1.0,
                                1.0)
    assert float(integ) * 10.0 == pytest.approx(1.0)  # 0.201 * 10 = 2.01 N m unclamped
    act, integ, prev, der = pid_update(ca.DM(1.0), 0.05, 0.2, 3.0, (1.0, 10.0, 0.1, 0.0),
                                       1e-3, 1.0, 0.0)
    assert float(act) == 0.0 and float(integ) == 0.0 and float(der) == 0.0
    assert float(prev) == 1.0


def test_compensation_fades_out_over_the_hold():
    """Once a slide holds, the friction compensation falls linearly to 0 over hold_fade:
    with a steady measured friction of 0.3 N the k-th period of the hold commands
    (1 - k T / hold_fade) of the explored value 0.9 J^T (-0.3, 0, 0), T = 1 ms, worked out
    by hand from eq. 5; a slide that never holds keeps it whole."""
    from itsense_cosim.scenarios import build_loop, load_scenario

    loop = build_loop(load_scenario("cylinder_38mm"))
    block = loop.controller.block
    names = [q.name for q in block.parameters]
    p = loop.p[-len(names):].copy()
    # 0.2 s of slide (the 14 ms friction filter settles), then 0.1 s of fade.
    for name, value in dict(tare=0.0, press_dwell=0.0, friction_compensation=1.0,
                            compensation_gain=0.9, explore_length=0.002,
                            tangential_speed=0.01, hold_fade=0.1).items():
        p[names.index(name)] = value
    theta = loop.x0[2 * loop.model.n_joints:3 * loop.model.n_joints]
    # The contact at the bottom of the tip: the object pushes up (+y), drags along +x.
    def at(point):
        return np.asarray(loop.model.point_jacobian(theta, point, loop.p_plant)[0]).ravel()

    rot = np.column_stack([at(e) - at(np.zeros(3)) for e in np.eye(3)])
    values = loop.model.parameter_set.as_dict(loop.p_plant)
    c = (np.array([values["tip_offset"], 0.0, 0.0])
         + rot.T @ np.array([0.0, -values["tip_radius"], 0.0]))
    f = rot.T @ np.array([0.3, 1.0, 0.0])
    args = dict(force=f, torque=np.cross(c, f), theta=theta)
    x, phases, torques = loop.x0[-block.nx:], [], []
    for _ in range(450):
        out = block.test_output(x, p, **args)
        phases.append(float(out["phase"]))
        torques.append(np.asarray(out["friction_torque"], dtype=float).ravel())
        x = block.test_update(x, p, **args)
    _, jac = loop.model.point_jacobian(theta, c, loop.p_plant)
    full = 0.9 * np.asarray(jac).T @ np.array([-0.3, 0.0, 0.0])
    first = phases.index(3.0)
    assert 150 < first < 300 and phases[first - 1] == 2.0
    np.testing.assert_allclose(torques[first - 1], full, rtol=1e-6)
    for k in (0, 25, 50, 99):
        np.testing.assert_allclose(torques[first + k], (1 - k * 1e-3 / 0.1) * full,
                                   rtol=1e-6, atol=1e-12)
    assert np.all(np.concatenate(torques[first + 100:]) == 0.0)
