"""Fingertip contact: geometry against independent formulas, static force, loss and regain."""

import math

import numpy as np
import pytest

from itsense_cosim.geometry import Cylinder, Ellipsoid, rotation_matrix
from itsense_cosim.plant import NOMINAL_Q, build_finger
from itsense_cosim.plant.integrators import fixed_step, simulate_fixed

DT = 1e-4
POSTURES = [NOMINAL_Q, (-0.31, -1.19), (-0.33, -1.05), (-0.28, -1.35)]
# Open-loop pressing runs on soft joints (a few N m/rad), where the lightly damped contact
# settles within the test windows.
SOFT_JOINTS = {"joint1_stiffness": 5.0, "joint2_stiffness": 2.0}


def _out(model, x, p, name):
    return np.asarray(model.outputs(x, np.zeros(model.nu), p)[model.output_names.index(name)])


def _x(model, q):
    x = np.zeros(model.nx)
    x[: model.n_joints] = q
    return x


@pytest.mark.parametrize("obj", ["sphere", "ellipsoid", "quadric"])
def test_objects_agree_with_cylinder(obj):
    """Compared with the cylinder: in the finger's plane a sphere of the same radius, an
    ellipsoid with equal semi-axes and the default quadric (the cylinder's r^T Q r + 2 p^T r
    = 1 form) give the same penetration and normal (to 1e-9 m)."""
    cyl = build_finger(obj="cylinder")
    other = build_finger(obj=obj)
    axes = {f"object_semi_axis_{a}": 0.019 for a in "xyz"} if obj == "ellipsoid" else {}
    p_c, p_o = cyl.p_default(), other.param_vector(**axes)
    for q in POSTURES:
        for name in ("penetration", "contact_normal", "contact_point"):
            np.testing.assert_allclose(_out(other, _x(other, q), p_o, name),
                                       _out(cyl, _x(cyl, q), p_c, name), atol=1e-9)


def test_sphere_tip_on_cylinder_is_exact():
    """Compared with plane geometry: penetration = R_tip + R_obj - |c - axis| and the
    contact point on the line from the tip centre to the axis."""
    model = build_finger()
    p = model.p_default()
    d = model.parameter_set.as_dict(p)
    axis_point = np.array([d["object_x"], d["object_y"], 0.0])
    for q in POSTURES:
        x = _x(model, q)
        center = _out(model, x, p, "tip_center").ravel()
        dist = np.linalg.norm(center - axis_point)
        pen = _out(model, x, p, "penetration").item()
        np.testing.assert_allclose(pen, d["tip_radius"] + d["object_radius"] - dist, atol=1e-15)
        want = center - d["tip_radius"] * (center - axis_point) / dist
        np.testing.assert_allclose(_out(model, x, p, "contact_point").ravel(), want, atol=1e-15)


def test_ellipsoid_tip_matches_brute_force():
    """Compared with a brute-force search over 102 000 points of the ellipsoid tip: the
    deepest point's depth into the cylinder (within 2e-7 m, the sampling resolution)."""
    model = build_finger(tip="ellipsoid")
    p = model.p_default()
    d = model.parameter_set.as_dict(p)
    semi = np.array([d[f"tip_semi_axis_{a}"] for a in "xyz"])
    cyl = Cylinder(d["object_radius"], (0, 0, 1), (d["object_x"], d["object_y"], 0.0))
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 2000), np.linspace(-np.pi / 2, np.pi / 2, 51))
    local = np.stack([np.cos(v) * np.cos(u), np.cos(v) * np.sin(u), np.sin(v)], -1)
    local = local.reshape(-1, 3) * semi
    for q in POSTURES:
        x = _x(model, q)
        rot = _out(model, x, p, "sensor_rotation")
        tip = Ellipsoid(semi, _out(model, x, p, "tip_center").ravel(), rot)
        pts = local @ rot.T + tip.center
        brute = -cyl.signed_distance(pts).min()
        np.testing.assert_allclose(_out(model, x, p, "penetration").item(), brute, atol=2e-7)


def test_sensor_wrench_is_the_contact_wrench():
    """Compared with the IT-sensing model m = c x f (hard finger, no spin torque): the
    sensor torque equals the sensor-frame contact point crossed with the sensor force,
    so f . m = 0, and the force is the world contact force rotated into the sensor frame."""
    model = build_finger()
    p = model.p_default()
    x = model.initial_state(POSTURES[1], p)
    x[2:4] = (0.01, -0.02)
    x[-1] = 1e-4  # sliding with a loaded bristle, so friction is present too
    out = model.output_dict(x, np.zeros(2), p)
    rot, origin = out["sensor_rotation"], out["sensor_origin"]
    c_s = rot.T @ (out["contact_point"] - origin)
    f_world = out["normal_force"] * out["contact_normal"] + out["friction_force"]
    assert out["normal_force"] > 0.1 and np.linalg.norm(out["friction_force"]) > 0.01
    np.testing.assert_allclose(out["force_sensor"], rot.T @ f_world, atol=1e-14)
    np.testing.assert_allclose(out["torque_sensor"], np.cross(c_s, out["force_sensor"]),
                               atol=1e-15)
    assert abs(out["force_sensor"] @ out["torque_sensor"]) < 1e-15


def _press(model, p, u_extra, n):
    q0 = np.array(NOMINAL_Q)
    x0 = model.initial_state(q0, p)
    u = model.holding_torque(q0, p)[None, :] + np.asarray(u_extra)
    return simulate_fixed(fixed_step(model, "ros2", DT), x0, np.broadcast_to(u, (n, 2)), p, n), u


def _static_force(model, q, u, p):
    """Contact force on the fingertip from J^T f = g(q) - u at rest (the paper's
    J^T f = tau with tau the torque beyond gravity the actuators apply)."""
    away = p.copy()
    away[model.parameter_set.index("object_y")] = -1.0
    gravity = model.holding_torque(q, away)
    contact = _out(model, _x(model, q), p, "contact_point").ravel()
    rot = _out(model, _x(model, q), p, "sensor_rotation")
    origin = _out(model, _x(model, q), p, "sensor_origin").ravel()
    _, jac = model.point_jacobian(q, rot.T @ (contact - origin), p)
    return np.linalg.solve(np.asarray(jac)[:2].T, gravity - u)


def test_pressing_a_plane_reaches_static_force():
    """Compared with statics: after 0.6 s of a constant extra torque on joint 1, the force
    the sensor reads (rotated to world) satisfies J^T f = tau at the final posture (within
    1e-6 N), and the normal force equals Hertz's k delta^1.5 for the final penetration."""
    model = build_finger(obj="plane")
    p = model.param_vector(**SOFT_JOINTS)
    xs, u = _press(model, p, [-0.03, 0.0], 6000)
    x_end = xs[-1]
    out = model.output_dict(x_end, u[0], p)
    assert np.abs(x_end[2:4]).max() < 1e-6
    f_world = out["sensor_rotation"] @ out["force_sensor"]
    want = _static_force(model, x_end[:2], u[0], p)
    np.testing.assert_allclose(f_world[:2], want, atol=1e-6)
    assert 0.5 < out["normal_force"] < 1.5
    k = p[model.parameter_set.index("contact_stiffness")]
    np.testing.assert_allclose(out["normal_force"], k * out["penetration"] ** 1.5, rtol=1e-6)


def test_contact_lost_and_regained():
    """Compared with separation and statics: pressing, lifting, pressing again; while lifted
    the force is exactly zero and the bristle relaxes, the state stays finite, and the
    re-established contact again satisfies J^T f = tau (within 1e-6 N)."""
    model = build_finger()
    p = model.param_vector(**SOFT_JOINTS)
    q0 = np.array(NOMINAL_Q)
    hold = model.holding_torque(q0, p)
    phases = [(-0.03, 3000), (0.003, 600), (-0.03, 6000)]  # the lift raises the tip 4 mm
    u = np.vstack([np.tile(hold + [du, 0.0], (n, 1)) for du, n in phases])
    xs = simulate_fixed(fixed_step(model, "ros2", DT), model.initial_state(q0, p), u, p, len(u))
    outs = model.outputs(xs[:-1].T, u.T, p)
    fn = np.asarray(outs[model.output_names.index("normal_force")]).ravel()
    contact = np.asarray(outs[model.output_names.index("in_contact")]).ravel()
    sensor = np.asarray(outs[model.output_names.index("force_sensor")])
    lift = slice(3000, 3600)
    assert fn[2500:3000].min() > 0.3
    assert (contact[lift] == 0).mean() > 0.5
    assert np.all(sensor[:, lift][:, contact[lift] == 0] == 0.0)
    assert abs(xs[3600, -1]) < 1e-12
    assert np.all(np.isfinite(xs))
    out = model.output_dict(xs[-1], u[-1], p)
    assert out["in_contact"] == 1.0
    f_world = out["sensor_rotation"] @ out["force_sensor"]
    np.testing.assert_allclose(f_world[:2], _static_force(model, xs[-1, :2], u[-1], p),
                               atol=1e-6)


def test_object_pose_is_a_parameter():
    """Compared with geometry: tilting the plane by 0.2 rad about z turns the contact
    normal by 0.2 rad, without rebuilding the model."""
    model = build_finger(obj="plane")
    p = model.param_vector(object_yaw=0.2)
    n = _out(model, _x(model, NOMINAL_Q), p, "contact_normal").ravel()
    np.testing.assert_allclose(n, rotation_matrix((0, 0, 1), 0.2) @ [0, 1, 0], atol=1e-15)
    assert math.isclose(np.linalg.norm(n), 1.0)


@pytest.mark.parametrize("tip, obj", [("sphere", "cylinder"), ("ellipsoid", "cylinder"),
                                      ("sphere", "sphere")])
def test_damping_rate_is_the_time_derivative_of_the_penetration(tip, obj):
    """Against a central difference of the penetration along the motion: the Hunt-Crossley
    force k d^1.5 (1 + c d') uses d' = -n . v_c, the approach speed of the tip's material
    point at the contact, which is the time derivative of d (the deepest point is stationary
    on the tip; the ellipsoid tip's deepest point comes from a fixed number of iterations,
    hence its looser tolerance)."""
    model = build_finger(tip=tip, obj=obj)
    p = model.p_default()
    d = model.parameter_set.as_dict(p)
    for q in POSTURES[1:]:
        x = _x(model, q)
        if _out(model, x, p, "penetration").item() <= 0:
            continue
        dq = np.array([0.3, -0.7])
        x[model.n_joints:2 * model.n_joints] = dq
        h = 1e-6
        pens = [_out(model, _x(model, np.asarray(q) + s * h * dq), p, "penetration").item()
                for s in (1, -1)]
        rate = (pens[0] - pens[1]) / (2 * h)
        depth = _out(model, x, p, "penetration").item()
        want = d["contact_stiffness"] * depth**1.5 * (1 + d["contact_damping"] * rate)
        tolerance = 1e-5 if tip == "ellipsoid" else 1e-7
        assert _out(model, x, p, "normal_force").item() == pytest.approx(want, rel=tolerance)
        break
    else:
        pytest.fail("no posture in contact")


def test_hunt_crossley_force_has_a_finite_derivative_at_first_touch():
    """d f_n / d penetration is 1.5 k sqrt(d) (Hunt & Crossley 1975), zero at d = 0 and finite
    on both sides: the Jacobian CVODES and ROS2 factorise must hold no NaN at first touch.
    At d = 0 it is k sqrt(1e-300 m), the floor that keeps it finite: 1e-145 N/m here."""
    import casadi as ca

    from itsense_cosim.plant.contact import normal_force

    depth = ca.SX.sym("d")
    slope = ca.Function("slope", [depth],
                        [ca.jacobian(normal_force(depth, 0.0, 2.0e5, 0.0), depth)])
    for d in (-1e-4, 0.0, 1e-8, 1e-4):
        expected = 1.5 * 2.0e5 * math.sqrt(max(d, 0.0))
        assert float(slope(d)) == pytest.approx(expected, rel=1e-12, abs=1e-140)
