"""Rolling exploratory paths (issue 9): the fingertip frame's angular-velocity Jacobian, the
weighted pseudo-inverse of the stacked contact-frame Jacobian, and rolls of the spatial
finger on a sphere against the plant's true contact kinematics."""

import math

import casadi as ca
import numpy as np
import pytest

from itsense_cosim import simulate
from itsense_cosim.control.laws import damped_pseudo_inverse
from itsense_cosim.design.robust import NOMINAL
from itsense_cosim.errors import ScenarioError
from itsense_cosim.plant.chain import planar_two_link, spatial_three_joint
from itsense_cosim.plant.finger import build_finger
from itsense_cosim.scenarios import build_loop, load_scenario
from itsense_cosim.scenarios.loop_parameters import controller_tip


def _vee(w):
    """The vector of a skew-symmetric matrix."""
    return np.array([w[2, 1], w[0, 2], w[1, 0]])


@pytest.mark.parametrize("chain", [planar_two_link, spatial_three_joint])
def test_frame_jacobian_against_finite_differences(chain):
    """Against central differences of the rotation (omega^ = dR/dq_i R^T, step 1e-6 rad, error
    O(h^2)) and against the point Jacobian (R e_i = position of e_i less that of the origin):
    the rotation and J_w of frame_jacobian at an arbitrary posture."""
    model = build_finger(chain(), tip="ellipsoid")
    p = model.p_default()
    q = np.array([0.3, -0.4, -0.9][:model.n_joints])

    def rotation(qq):
        return np.asarray(model.frame_jacobian(qq, p)[0])

    rot, jac_w = (np.asarray(v) for v in model.frame_jacobian(q, p))
    origin = np.asarray(model.point_jacobian(q, np.zeros(3), p)[0]).ravel()
    for i in range(3):
        e = np.eye(3)[i]
        point = np.asarray(model.point_jacobian(q, e, p)[0]).ravel()
        np.testing.assert_allclose(rot[:, i], point - origin, atol=1e-14)
    h = 1e-6
    for i in range(model.n_joints):
        dq = h * np.eye(model.n_joints)[i]
        d_rot = (rotation(q + dq) - rotation(q - dq)) / (2 * h)
        np.testing.assert_allclose(jac_w[:, i], _vee(d_rot @ rot.T), atol=1e-9)
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-14)


def test_weighted_pseudo_inverse_is_damped_least_squares():
    """Against numpy's least squares on the stacked system [W J; d I] dq = [W delta; 0]: the
    weighted damped inverse of a 6 x 3 Jacobian; a row of weight 0 takes no part (the 3-row
    inverse of the rest, eq. 3's J^+)."""
    rng = np.random.default_rng(4)
    jac = rng.normal(size=(6, 3)) * np.array([0.05] * 3 + [1.0] * 3)[:, None]
    delta = rng.normal(size=6) * 1e-3
    weights = np.array([1.0, 1.0, 1.0, 0.02, 0.02, 0.02])
    damping = 2e-3
    stacked = np.vstack([weights[:, None] * jac, damping * np.eye(3)])
    want = np.linalg.lstsq(stacked, np.r_[weights * delta, np.zeros(3)], rcond=None)[0]
    got = np.asarray(damped_pseudo_inverse(ca.DM(jac), damping, ca.DM(weights))) @ delta
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-16)
    off = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(
        np.asarray(damped_pseudo_inverse(ca.DM(jac), damping, ca.DM(off))) @ delta,
        np.asarray(damped_pseudo_inverse(ca.DM(jac[:3]), damping)) @ delta[:3], rtol=1e-12)


@pytest.mark.parametrize(("q", "slip_per_radian"), [
    ((0.0, -0.258, -1.257), 0.057),  # sphere_3d's flexed posture
    ((0.0, -0.3, 0.2), 9e-5),  # sphere_3d_rolling's pad posture
])
def test_least_squares_roll_slips_by_the_distance_to_the_flexion_line(q, slip_per_radian):
    """Against plane geometry: the joint motion the roll law asks for (the stacked inverse,
    no damping, rotation rows weighted 0.02 m) turns the tip about the flexion axis with the
    least slip, a rotation about the nearest point of the line through the two flexion joints
    (the only rotation axes two parallel revolute joints combine to); so its slip per radian
    is the distance from the contact to that line, computed here from the link length."""
    model = build_finger(spatial_three_joint(), tip="ellipsoid", obj="sphere")
    p = model.p_default()
    q = np.array(q)
    rot, jac_w = (np.asarray(v) for v in model.frame_jacobian(q, p))
    tip = controller_tip(model, p)
    contact_s = np.asarray(tip.support_point(rot.T @ np.array([0.0, -1.0, 0.0]))).ravel()
    contact, jac = (np.asarray(v) for v in model.point_jacobian(q, contact_s, p))
    inverse = damped_pseudo_inverse(ca.DM(np.vstack([jac, jac_w])), 0.0,
                                    ca.DM([1.0, 1.0, 1.0, 0.02, 0.02, 0.02]))
    dq = np.asarray(inverse) @ np.r_[0.0, 0.0, 0.0, 0.0, 0.0, 1e-3]
    slip = np.linalg.norm(jac @ dq) / np.linalg.norm(jac_w @ dq)
    # Joint 2 sits at the base (zero-length knuckle), joint 3 one proximal link further on.
    axis = np.array([np.cos(q[1]), np.sin(q[1]), 0.0])
    distance = np.linalg.norm(np.cross(axis, contact.ravel()))
    assert slip == pytest.approx(distance, rel=1e-9)
    assert distance == pytest.approx(slip_per_radian, rel=0.05)


def _rolling_controller():
    """sphere_3d's controller block set to roll at once (no press dwell): ``(loop, block,
    p, theta, wrench, start)`` with ``wrench(angles)`` its inputs for a 1 N contact at the
    bottom of the tip, fixed in the world, and ``start`` the first row of ``roll_error`` in
    the block's state."""
    loop = build_loop(load_scenario("sphere_3d", {"control.motion": "roll"}))
    block = loop.controller.block
    names = [par.name for par in block.parameters]
    p = loop.p[-len(names):].copy()
    p[names.index("press_dwell")] = 0.0
    p[names.index("tare")] = 0.0  # the contact is there from the first period
    n = loop.model.n_joints
    tip = controller_tip(loop.model, loop.p_plant)

    def wrench(angles):
        rot = np.asarray(loop.model.frame_jacobian(angles, loop.p_plant)[0])
        down = rot.T @ np.array([0.0, -1.0, 0.0])
        point = np.asarray(tip.support_point(down)).ravel()
        force = rot.T @ np.array([0.0, 1.0, 0.0])
        return dict(force=force, torque=np.cross(point, force), theta=angles)

    layout = [state.name for state in block.states]
    start = sum(state.size for state in block.states[:layout.index("roll_error")])
    return loop, block, p, loop.x0[2 * n:3 * n], wrench, start


def test_roll_error_integrates_the_commanded_turn_less_the_measured_one():
    """The controller block of sphere_3d (motion = roll) fed a contact at the bottom of the
    tip, pushed up by 1 N: against the rotation error worked out by hand, roll_rate * T per
    explored period about t x n = +z (t = axis x n = -x, n = -y), and after the joints move
    by dtheta, that less the tangent part of J_w dtheta (J_w from the plant's
    frame_jacobian); zero before exploring."""
    loop, block, p, theta, wrench, start = _rolling_controller()
    rate = p[[par.name for par in block.parameters].index("roll_rate")]
    x, explored = loop.x0[-block.nx:], 0
    for _ in range(40):
        explored += int(block.test_output(x, p, **wrench(theta))["phase"] == 2)
        x = block.test_update(x, p, **wrench(theta))
        if not explored:
            assert np.all(x[start:start + 3] == 0)
    assert explored > 10
    np.testing.assert_allclose(x[start:start + 3], [0.0, 0.0, explored * rate * loop.period],
                               atol=1e-15)
    moved = theta + np.array([1e-4, -2e-4, 3e-4])
    jac_w = np.asarray(loop.model.frame_jacobian(moved, loop.p_plant)[1])
    want = x[start:start + 3] + [0.0, 0.0, rate * loop.period] - jac_w @ (moved - theta)
    want[1] = 0.0  # the spin about the normal is not demanded back
    x = block.test_update(x, p, **wrench(moved))
    np.testing.assert_allclose(x[start:start + 3], want, atol=1e-12)


def test_roll_error_stops_at_the_lag_limit():
    """The same block with the joints held for 400 periods: the commanded turn, 0.3 rad/s,
    would reach 0.1 rad after 333 explored periods; the rotation error stops at
    roll_lag_limit (0.05 rad) about +z, where the command waits for the finger."""
    loop, block, p, theta, wrench, start = _rolling_controller()
    limit = p[[par.name for par in block.parameters].index("roll_lag_limit")]
    x = loop.x0[-block.nx:]
    for _ in range(400):
        x = block.test_update(x, p, **wrench(theta))
    np.testing.assert_allclose(x[start:start + 3], [0.0, 0.0, limit], atol=1e-15)


def _contact_on_tip(result):
    """Per explored period: the true contact point in the sensor frame (m), the rotation of
    the fingertip since the start of the exploration (rad) and the slip distance so far (m)."""
    loop = build_loop(result.scenario)
    ts = result.timeseries
    ex = ts[ts["phase"] >= 2]
    q = ex[["q_x", "q_y", "q_z"]].to_numpy()
    rot_flat = np.asarray(loop.model.frame_jacobian.map(len(ex))(q.T, loop.p_plant)[0])
    rot = rot_flat.reshape(3, len(ex), 3).transpose(1, 0, 2)
    contact = ex[[f"true_contact_point_{a}" for a in "xyz"]].to_numpy()
    origin = ex[[f"sensor_origin_{a}" for a in "xyz"]].to_numpy()
    on_tip = np.einsum("nji,nj->ni", rot, contact - origin)
    turn = np.einsum("nij,jk->nik", rot, rot[0].T)
    angle = np.arccos(np.clip((np.trace(turn, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0))
    slip = np.cumsum(ex["true_slip_speed"].to_numpy()) * loop.period
    return on_tip, angle, slip, loop


def _ellipse_curvature(point, a, b):
    """Curvature (1/m) of x^2/a^2 + y^2/b^2 = 1 at ``point`` (x, y) on it."""
    x, y = point
    return 1.0 / (a**2 * b**2 * (x**2 / a**4 + y**2 / b**4) ** 1.5)


@pytest.mark.parametrize("axis", [1.0, -1.0])
def test_roll_moves_the_contact_over_the_fingertip(axis):
    """Against the plant's true contact kinematics, the roll of sphere_3d_rolling in both
    directions: the fingertip turns at roll_rate (within 10 %); the contact travels over the
    fingertip about as far as pure rolling would take it (the arc theta / (k_tip + k_sphere)
    of two curves rolling on each other, the curvatures in closed form; within a factor 2,
    since the slip that grows as the posture leaves the flexion line adds to the travel on
    one side of it and takes from it on the other); and per millimetre of travel over the
    fingertip it slips less than a third of what sphere_3d's slide does from its flexed
    posture with the same loops (the roll's, the nominal design's)."""
    result = simulate("scenarios/sphere_3d_rolling.toml",
                      **{"control.explore_axis": [0.0, 0.0, axis]})
    on_tip, angle, slip, loop = _contact_on_tip(result)
    values = loop.model.parameter_set.as_dict(loop.p_plant)
    explored = len(angle) * loop.period
    assert angle[-1] == pytest.approx(result.scenario.get("control.roll_rate") * explored,
                                      rel=0.1)
    chord = np.linalg.norm(on_tip[-1] - on_tip[0])
    centre = np.array([values["tip_offset"], 0.0])
    middle = on_tip[len(on_tip) // 2, :2] - centre
    k_tip = _ellipse_curvature(middle, values["tip_semi_axis_x"], values["tip_semi_axis_y"])
    rolling_arc = angle[-1] / (k_tip + 1.0 / values["object_radius"])
    assert 0.5 * rolling_arc < chord < 2.0 * rolling_arc
    same_loops = {f"control.{k}": v for k, v in NOMINAL.items() if k != "compensation_filter"}
    same_loops |= {f"plant.actuator{i}_damping": 0.0 for i in range(1, 4)}
    slide = simulate("scenarios/sphere_3d.toml",
                     **{"duration": 2.0, "control.strategy": "fixed", **same_loops})
    slide_on_tip, _, slide_slip, _ = _contact_on_tip(slide)
    slide_ratio = slide_slip[-1] / np.linalg.norm(slide_on_tip[-1] - slide_on_tip[0])
    assert slip[-1] / chord < slide_ratio / 3
    # A roll commands no slip: the stick metrics, relative to a sliding speed, are undefined.
    assert math.isnan(result.summary["stick_fraction"])
    assert 0.0 <= slide.summary["stick_fraction"] <= 1.0


def test_roll_needs_the_spatial_finger():
    """A planar finger in contact has one degree of freedom left, so its roll is its slide:
    the scenario is refused, naming the key."""
    with pytest.raises(ScenarioError, match="control.motion"):
        simulate("cylinder_38mm", **{"duration": 0.01, "control.motion": "roll"})


def test_motion_is_validated():
    """The schema takes only the two motions."""
    with pytest.raises(ScenarioError, match="control.motion"):
        load_scenario("sphere_3d", {"control.motion": "spin"})
