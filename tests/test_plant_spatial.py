"""The spatial three-joint finger: chain, energy, statics, ellipsoid contact on 3-D objects,
IT sensing of the wrench it produces, 3-D bristle and spin friction, FMU export."""

import math

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu
from scipy.integrate import quad
from scipy.optimize import brentq, minimize

from itsense_cosim.errors import ParameterError
from itsense_cosim.fmi.export import export_fmu
from itsense_cosim.fmi.plant_fmu import export_plant_fmu, plant_exportable
from itsense_cosim.geometry import Cylinder, Ellipsoid, rotation_matrix
from itsense_cosim.plant import (
    NOMINAL_Q,
    NOMINAL_Q_SPATIAL,
    Chain,
    Joint,
    Link,
    build_finger,
    spatial_three_joint,
)
from itsense_cosim.plant.contact import object_rotation
from itsense_cosim.plant.integrators import fixed_step, simulate_fixed, simulate_reference
from itsense_cosim.sensing import contact_from_wrench

DT = 1e-4
Q_3D = np.array([0.15, -0.258, -1.257])  # abducted by 0.15 rad: a genuinely 3-D posture
SOFT = {"joint1_stiffness": 5.0, "joint2_stiffness": 5.0, "joint3_stiffness": 2.0}
AWAY = {"object_y": -1.0}
DRIVERLESS = {f"actuator{i}_damping": 0.0 for i in range(1, 4)}
# Tilted objects placed under the abducted fingertip: a plane tilted about two axes and a
# cylinder whose axis points along (0.69, 0.14, -0.71), far from the planar finger's z.
TILTED = {
    "plane": {"object_x": 0.05, "object_roll": 0.3, "object_pitch": -0.2},
    "cylinder": {"object_x": 0.05, "object_z": -0.007, "object_yaw": 0.5,
                 "object_pitch": 0.7, "object_roll": 0.2},
}


@pytest.fixture(scope="module")
def finger():
    return {obj: build_finger(spatial_three_joint(), tip="ellipsoid", obj=obj)
            for obj in ("plane", "cylinder", "sphere", "ellipsoid", "quadric")}


def _out(model, x, u, p, name):
    return np.asarray(model.outputs(x, u, p)[model.output_names.index(name)])


def _placed(model, q, gap=2e-4, **pose):
    """The pose with object_y chosen so that the fingertip clears the object by ``gap``."""
    def clearance(y):
        return float(model.penetration(q, model.param_vector(object_y=y, **pose))) + gap

    y0 = model.parameter_set["object_y"].default
    return {"object_y": brentq(clearance, y0 - 0.01, y0 + 0.005, xtol=1e-15), **pose}


def _tip(model, p):
    """The fingertip in the sensor frame, as the IT-sensing code describes it."""
    d = model.parameter_set.as_dict(p)
    return Ellipsoid([d[f"tip_semi_axis_{a}"] for a in "xyz"], (d["tip_offset"], 0.0, 0.0))


def _press(model, p, q0, force, n_steps, tangential=0.0):
    """Actuator torques that press the tip with ``force`` (N) along the contact normal (and
    ``tangential`` times it along a tangent), held for ``n_steps`` ROS2 steps from rest."""
    x0 = model.initial_state(q0, p)
    # Normal and contact point where the tip will touch: the object raised by 0.3 mm.
    p_touch = p.copy()
    p_touch[model.parameter_set.index("object_y")] += 3e-4
    normal = _out(model, x0, np.zeros(3), p_touch, "contact_normal").ravel()
    rot = _out(model, x0, np.zeros(3), p_touch, "sensor_rotation")
    c_s = rot.T @ (_out(model, x0, np.zeros(3), p_touch, "contact_point").ravel()
                   - _out(model, x0, np.zeros(3), p_touch, "sensor_origin").ravel())
    _, jac = model.point_jacobian(q0, c_s, p)
    t = np.cross(normal, [0.0, 0.0, 1.0])
    push = force * (normal + tangential * t / np.linalg.norm(t))
    u = model.holding_torque(q0, p) - np.asarray(jac).T @ push
    return simulate_fixed(fixed_step(model, "ros2", DT), x0, u, p, n_steps), u


def _angular_jacobian(model, q, p):
    """World angular-velocity Jacobian of the sensor frame by central differences of its
    rotation matrix (independent of the chain's own omega)."""
    name = model.output_names.index("sensor_rotation")

    def rot(qq):
        x = np.zeros(model.nx)
        x[:model.n_joints] = qq
        return np.asarray(model.outputs(x, np.zeros(model.nu), p)[name])

    h, r0 = 1e-6, rot(q)
    jac = np.zeros((3, model.n_joints))
    for i in range(model.n_joints):
        dq = np.zeros(model.n_joints)
        dq[i] = h
        w = (rot(q + dq) - rot(q - dq)) / (2 * h) @ r0.T
        jac[:, i] = (w[2, 1], w[0, 2], w[1, 0])
    return jac


def _wrench_residual(model, x, u, p):
    """``J_o^T f + J_w^T m - (g(q) - u)`` (N m): the six-axis reading (rotated to world,
    torque about the sensor origin) against the actuator torques beyond gravity at rest."""
    q = x[:model.n_joints]
    out = model.output_dict(x, u, p)
    rot = out["sensor_rotation"]
    f, m = rot @ out["force_sensor"], rot @ out["torque_sensor"]
    _, j_o = model.point_jacobian(q, np.zeros(3), p)
    away = p.copy()
    away[model.parameter_set.index("object_y")] = -1.0
    gravity = model.holding_torque(q, away)
    return np.asarray(j_o).T @ f + _angular_jacobian(model, q, p).T @ m - (gravity - u)


def test_spatial_description_and_layout(finger):
    """Compared with the stated convention: abduction about base y, two parallel flexion
    axes, 30 N m/rad and 5e-5 kg m^2 joints; 16 states (bristle k = 3 and the spin state);
    the knuckle keeps only its abduction-axis moment, the flexion links all six inertia
    entries; the planar finger keeps its layout (no spin state, no patch radius)."""
    chain = spatial_three_joint()
    assert [j.axis for j in chain.joints] == [(0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, 1.0)]
    assert not chain.is_planar and chain.nominal_q == NOMINAL_Q_SPATIAL
    for joint in chain.joints:
        assert joint.stiffness == 30.0 and joint.actuator_inertia == 5e-5
    model = finger["cylinder"]
    assert model.state_names[12:] == ("z1", "z2", "z3", "z_spin")
    assert model.state_units[-1] == "rad" and model.nx == 16 and model.nu == 3
    inertias = {n for n in model.parameter_names if "_inertia_" in n and n.startswith("link")}
    assert inertias == {"link1_inertia_yy"} | {f"link{i}_inertia_{e}" for i in (2, 3)
                                               for e in ("xx", "yy", "zz", "xy", "yz", "xz")}
    assert {"spin_torque", "spin_rate"} <= set(model.output_names)
    planar = build_finger()
    assert planar.nx == 9 and "friction_patch_radius" not in planar.parameter_names
    assert not any(n.endswith(("_xy", "_yz", "_xz")) for n in planar.parameter_names)
    assert planar.nominal_q == NOMINAL_Q


def test_full_inertia_single_joint_mass_matrix():
    """Compared with the rigid-body formula for one joint about a unit axis a:
    M = a^T I a + m com^2 (1 - a_x^2), with a full (non-diagonal) inertia I."""
    a = np.array([1.0, 2.0, 2.0]) / 3.0
    inertia = np.array([[3e-6, 4e-7, -2e-7], [4e-7, 5e-6, 3e-7], [-2e-7, 3e-7, 4e-6]])
    model = build_finger(Chain((Joint(axis=tuple(a)),), (Link(0.05, 0.03, 0.02, inertia),)))
    p = model.param_vector(gravity_y=0.0, **AWAY)
    x = np.zeros(model.nx)
    x[0], x[2] = 0.4, 0.4 + 0.01  # spring wound by 0.01 rad, link at rest
    k = p[model.parameter_set.index("joint1_stiffness")]
    ddq = float(np.asarray(model.rhs(x, [0.0], p))[1, 0])
    mass = a @ inertia @ a + 0.03 * 0.02**2 * (1 - a[0] ** 2)
    np.testing.assert_allclose(ddq, k * 0.01 / mass, rtol=1e-12)
    with pytest.raises(ParameterError, match="positive definite"):
        Link(0.05, 0.03, 0.02, -inertia)


def test_bad_spatial_input(finger):
    """A posture of the wrong length, a chain without a nominal posture asked for one, an
    inertia of the wrong shape, a non-positive contact patch: ParameterError naming it."""
    chain = spatial_three_joint()
    with pytest.raises(ParameterError, match="nominal_q"):
        Chain(chain.joints, chain.links, (0.0, -0.3))
    bare = build_finger(Chain(chain.joints, chain.links), tip="ellipsoid")
    with pytest.raises(ParameterError, match="nominal_q"):
        bare.initial_state()
    with pytest.raises(ParameterError, match="inertia"):
        Link(0.05, 0.03, 0.02, (1e-6, 1e-6))
    with pytest.raises(ParameterError, match=r"friction_patch_radius.*\(0, inf\) m"):
        finger["cylinder"].param_vector(friction_patch_radius=0.0)


def test_reduces_to_planar_finger_without_abduction(finger):
    """Compared with the planar two-link finger (checked against textbook formulas in
    test_plant_chain): at q1 = 0 with the same links, the flexion accelerations agree to
    rounding and the abduction joint feels no torque (gravity lies along its axis)."""
    planar = build_finger()
    spatial = build_finger(spatial_three_joint(), tip="sphere", obj="cylinder")
    pp = planar.param_vector(**AWAY)
    d = planar.parameter_set.as_dict(pp)
    same = {f"link{i + 1}_{key}": d[f"link{i}_{key}"] for i in (1, 2)
            for key in ("length", "mass", "com", "inertia_zz")}
    ps = spatial.param_vector(**AWAY, **same)
    xp = planar.initial_state((0.3, -0.7), pp)
    xp[2:4] = (0.4, -1.1)
    xp[4:6] += (0.02, -0.03)
    xs = np.zeros(spatial.nx)
    for group in range(4):  # q, dq, theta, dtheta: joint 1 at zero, joints 2-3 planar
        xs[3 * group + 1:3 * group + 3] = xp[2 * group:2 * group + 2]
    fp = np.asarray(planar.rhs(xp, [0.01, -0.02], pp)).ravel()
    fs = np.asarray(spatial.rhs(xs, [0.0, 0.01, -0.02], ps)).ravel()
    np.testing.assert_allclose(fs[4:6], fp[2:4], rtol=1e-12)
    assert abs(fs[3]) < 1e-12


def test_energy_conserved_without_damping_and_friction(finger):
    """Compared with conservation of energy: joint and driver damping zero, out of contact, a 0.3 s
    3-D swing (all three joints move) keeps the mechanical energy constant to the CVODES
    tolerance (rtol 1e-12: measured variation 2.3e-10 J while q2 swings through 2 rad)."""
    model = finger["cylinder"]
    p = model.param_vector(**{f"{kind}{i}_damping": 0.0 for kind in ("joint", "actuator")
                              for i in range(1, 4)}, **AWAY, **SOFT)
    x0 = model.initial_state((0.3, 0.2, 0.6), p)
    x0[6:9] += (0.1, 0.05, -0.08)
    t = np.linspace(0.0, 0.3, 31)
    xs = simulate_reference(model, x0, np.zeros(3), p, t, rtol=1e-12, atol=1e-14)
    out = model.outputs(xs.T, np.zeros((3, t.size)), p)
    energy = np.asarray(out[model.output_names.index("energy")]).ravel()
    assert np.ptp(xs[:, :3], axis=0).min() > 0.05
    assert np.ptp(energy) < 1e-9


def _potential(chain, d, q):
    """Gravitational potential (J) by forward kinematics written afresh in numpy."""
    rot, origin, energy = np.eye(3), np.zeros(3), 0.0
    g = np.array([d["gravity_x"], d["gravity_y"], d["gravity_z"]])
    for i, joint in enumerate(chain.joints, start=1):
        rot = rot @ rotation_matrix(joint.axis, q[i - 1])
        energy -= d[f"link{i}_mass"] * g @ (origin + d[f"link{i}_com"] * rot[:, 0])
        origin = origin + d[f"link{i}_length"] * rot[:, 0]
    return energy


def test_static_equilibrium_under_gravity(finger):
    """Compared with virtual work: the holding torque equals dV/dq of the gravitational
    potential (numpy forward kinematics, central differences, 1e-9 N m); started at rest
    with it, the finger stays still (CVODES, 0.2 s, |x - x0| < 1e-9)."""
    model = finger["cylinder"]
    p = model.param_vector(**AWAY, **SOFT)
    d = model.parameter_set.as_dict(p)
    q0 = np.array([0.4, 0.3, 0.5])
    h = 1e-6
    grad = [(_potential(model.chain, d, q0 + h * e) - _potential(model.chain, d, q0 - h * e))
            / (2 * h) for e in np.eye(3)]
    np.testing.assert_allclose(model.holding_torque(q0, p), grad, atol=1e-9)
    x0 = model.initial_state(q0, p)
    u = model.holding_torque(q0, p)
    xs = simulate_reference(model, x0, u, p, [0.0, 0.1, 0.2])
    np.testing.assert_allclose(xs[-1], x0, atol=1e-9)


@pytest.mark.parametrize("obj", ["plane", "cylinder"])
def test_pressing_tilted_object_reaches_statics(finger, obj):
    """Compared with statics: pressing a tilted plane or a cylinder with a tilted axis for
    0.8 s from the abducted posture, the six-axis reading satisfies J^T w = tau (J of the
    sensor frame, angular part by finite differences; within 1e-9 N m, measured 4e-13),
    the normal force
    equals Hertz's k delta^1.5, and the force is inside the friction cone."""
    model = finger[obj]
    p = model.param_vector(**_placed(model, Q_3D, **TILTED[obj]), **SOFT)
    xs, u = _press(model, p, Q_3D, 1.0, 8000, tangential=0.2)
    x_end = xs[-1]
    out = model.output_dict(x_end, u, p)
    assert np.abs(x_end[3:6]).max() < 1e-5
    assert 0.5 < out["normal_force"] < 2.0
    np.testing.assert_allclose(_wrench_residual(model, x_end, u, p), 0.0, atol=1e-9)
    k = p[model.parameter_set.index("contact_stiffness")]
    np.testing.assert_allclose(out["normal_force"], k * out["penetration"] ** 1.5, rtol=1e-6)
    assert np.linalg.norm(out["friction_force"]) < 0.9 * out["normal_force"]


def _touching(model, q_start, depth=1e-4):
    """``q_start`` with q2 lowered so that the fingertip penetrates the object by ``depth``."""
    p = model.p_default()

    def excess(q2):
        return float(model.penetration([q_start[0], q2, q_start[2]], p)) - depth

    q2 = brentq(excess, q_start[1] - 0.05, q_start[1], xtol=1e-15)
    return np.array([q_start[0], q2, q_start[2]])


@pytest.mark.parametrize("obj", ["plane", "cylinder", "sphere", "ellipsoid", "quadric"])
def test_it_sensing_recovers_the_true_contact(finger, obj):
    """Compared with the plant's ground truth: the six-axis wrench of a sliding, spinning
    contact on each object kind, fed to itsense_cosim.sensing.contact_from_wrench with the
    ellipsoidal tip, gives back the contact point (1e-9 m; measured 2e-17 m), the normal
    (1e-9), the normal and tangential forces (1e-9 N) and the spin torque (1e-12 N m; here
    -4.9e-4 N m). The closed form is exact because the plant's contact point lies on the tip
    with the tip normal -n; how close that point is to the exact deepest point is the
    contact geometry's tolerance (see the next test)."""
    model = finger[obj]
    p = model.p_default()
    q = _touching(model, np.array(NOMINAL_Q_SPATIAL) + (0.05, 0.0, 0.0))
    x = np.zeros(model.nx)
    x[:3] = q
    x[3:6] = (0.02, -0.03, 0.05)
    normal = _out(model, x, np.zeros(3), p, "contact_normal").ravel()
    x[12:15] = 5e-5 * np.cross(normal, [0.3, 0.4, 0.5])  # a loaded tangent bristle
    x[15] = 0.03  # and a twisted spin bristle
    out = model.output_dict(x, np.zeros(3), p)
    assert out["normal_force"] > 0.5 and abs(out["spin_torque"]) > 1e-4
    assert abs(out["spin_rate"]) > 1e-3 and np.linalg.norm(out["friction_force"]) > 0.05
    rot, origin = out["sensor_rotation"], out["sensor_origin"]
    got = contact_from_wrench(out["force_sensor"], out["torque_sensor"], _tip(model, p))
    assert got.valid
    np.testing.assert_allclose(got.point, rot.T @ (out["contact_point"] - origin), atol=1e-9)
    np.testing.assert_allclose(got.normal, -rot.T @ out["contact_normal"], atol=1e-9)
    np.testing.assert_allclose(got.normal_force, out["normal_force"], atol=1e-9)
    np.testing.assert_allclose(got.tangential_force, rot.T @ out["friction_force"], atol=1e-9)
    np.testing.assert_allclose(got.spin_torque, out["spin_torque"], atol=1e-12)


@pytest.mark.parametrize("obj", ["cylinder", "ellipsoid"])
def test_ellipsoid_tip_contact_on_tilted_objects(finger, obj):
    """Compared with the contact geometry done to convergence in numpy (200 alternations
    "support point, object normal") and with a direct search for the tip's deepest point
    (best of 10 200 samples refined by Nelder-Mead): the plant's fixed ten alternations
    place the contact within 1e-6 m of the converged point (measured 9.7e-8 m on a cylinder
    with a tilted axis, where the alternation contracts by 0.46 per step, 5e-12 m on a
    tilted ellipsoid) and its penetration matches the deepest point's depth within 1e-10 m
    (measured 8e-13 m)."""
    model = finger[obj]
    pose = {"object_yaw": 0.5, "object_pitch": 0.7, "object_roll": 0.2}
    p = model.param_vector(**_placed(model, Q_3D, gap=-2e-4, object_x=0.05, **pose))
    d = model.parameter_set.as_dict(p)
    x = np.zeros(model.nx)
    x[:3] = Q_3D
    out = model.output_dict(x, np.zeros(3), p)
    rot_obj = np.asarray(object_rotation(lambda n: d[n]))
    assert abs(rot_obj[2, 2]) < 0.8  # the axis is far from the planar finger's z
    position = np.array([d["object_x"], d["object_y"], d["object_z"]])
    surface = (Cylinder(d["object_radius"], rot_obj[:, 2], position) if obj == "cylinder"
               else Ellipsoid([d[f"object_semi_axis_{a}"] for a in "xyz"], position, rot_obj))
    semi = np.array([d[f"tip_semi_axis_{a}"] for a in "xyz"])
    rot, center = out["sensor_rotation"], out["tip_center"]
    tip = Ellipsoid(semi, center, rot)
    normal = surface.normal(surface.closest_point(center))
    for _ in range(200):
        normal = surface.normal(surface.closest_point(tip.support_point(-normal)))
    assert np.linalg.norm(out["contact_point"] - tip.support_point(-normal)) < 1e-6

    def height(uv):
        local = np.array([np.cos(uv[1]) * np.cos(uv[0]), np.cos(uv[1]) * np.sin(uv[0]),
                          np.sin(uv[1])]).T * semi
        return surface.signed_distance(local @ rot.T + center)

    grid = np.stack(np.meshgrid(np.linspace(0, 2 * np.pi, 200),
                                np.linspace(-np.pi / 2, np.pi / 2, 51)), -1).reshape(-1, 2)
    best = minimize(height, grid[np.argmin(height(grid.T))], method="Nelder-Mead",
                    options={"xatol": 1e-12, "fatol": 1e-18, "maxiter": 4000})
    np.testing.assert_allclose(out["penetration"], -best.fun, atol=1e-10)


def _hertz_moments(a):
    """Pressure-weighted means over a Hertz patch of radius a, by quadrature (substituting
    r = a sin t, which removes the square-root edge): (mean of r, mean of r^2), in m, m^2."""
    def moment(k):
        # p(r) dA = cos t * 2 pi r dr with r = a sin t, dr = a cos t dt
        return quad(lambda t: math.cos(t) ** 2 * (a * math.sin(t)) ** (k + 1) * 2 * math.pi * a,
                    0.0, math.pi / 2, epsabs=0.0, epsrel=1e-13)[0]

    return moment(1) / moment(0), moment(2) / moment(0)


@pytest.fixture(scope="module")
def spinner():
    """A roll joint about the link's own axis pressing its ellipsoid tip on a wall
    perpendicular to that axis: the tip spins in place about the contact normal (a
    three-joint finger cannot: with J_c invertible a still contact point means no motion).
    A heavy rotor (1e3 kg m^2) turns at a nearly constant rate and drags the link through
    the joint spring; the normal force is fixed at k delta^1.5 = 1 N by the 0.1 mm overlap."""
    chain = Chain((Joint(axis=(1.0, 0.0, 0.0)),), (Link(0.04, 0.025, 0.02, (2e-6, 5e-6, 5e-6)),))
    model = build_finger(chain, tip="ellipsoid", obj="plane")
    d = model.parameter_set.as_dict(model.p_default())
    wall = 0.04 + d["tip_offset"] + d["tip_semi_axis_x"] - 1e-4
    p = model.param_vector(object_x=wall, object_y=0.0, object_yaw=math.pi / 2, gravity_y=0.0,
                           actuator1_inertia=1e3)
    return model, p


def _spin_run(model, p, rate, t_end):
    x0 = model.initial_state((0.0,), p)
    x0[3] = rate
    t = np.linspace(0.0, t_end, 2001)
    xs = simulate_reference(model, x0, [0.0], p, t, rtol=1e-9, atol=1e-12)
    out = model.outputs(xs.T, np.zeros((1, t.size)), p)
    return xs, {n: np.asarray(out[i]) for i, n in enumerate(model.output_names)}


def test_spin_friction_presliding_then_coulomb(spinner):
    """Compared with the torsion of a Hertz contact, integrals over its pressure computed
    here by quadrature: spun in place slowly (0.02 rad/s), the spin torque first grows
    elastically with the stiffness sigma0 fn integral(p r^2) (fit within 1e-6 relative,
    measured 4e-8);
    spun fast (20 rad/s) it saturates at fn (mu_c integral(p r) + sigma2 integral(p r^2) w),
    the Coulomb value mu_c fn (3 pi / 16) a plus the small viscous part, within 1e-9
    relative (measured 4e-14). The sensor torque is that spin torque about the tip normal (+x)."""
    model, p = spinner
    d = model.parameter_set.as_dict(p)
    arm, gyration = _hertz_moments(d["friction_patch_radius"])
    xs, out = _spin_run(model, p, 0.02, 3.0)
    fn = out["normal_force"].ravel()
    np.testing.assert_allclose(fn, 1.0, rtol=1e-12)
    torque, angle = -out["spin_torque"].ravel(), xs[:, 0]
    np.testing.assert_allclose(out["spin_rate"].ravel(), xs[:, 1], atol=1e-12)
    elastic = (angle > 0.005) & (angle < 0.04)
    assert elastic.sum() > 100
    slope = np.polyfit(angle[elastic], torque[elastic], 1)[0]
    np.testing.assert_allclose(slope, d["friction_sigma0"] * gyration, rtol=1e-6)
    np.testing.assert_allclose(out["torque_sensor"][0], out["spin_torque"].ravel(),
                               atol=1e-15)
    assert np.abs(out["torque_sensor"][1:]).max() < 1e-15
    xs, out = _spin_run(model, p, 20.0, 0.5)
    rate = out["spin_rate"].ravel()[-1]
    coulomb = d["friction_mu_c"] * arm + d["friction_sigma2"] * gyration * rate
    np.testing.assert_allclose(-out["spin_torque"].ravel()[-1], coulomb, rtol=1e-9)
    np.testing.assert_allclose(arm, 3 * math.pi / 16 * d["friction_patch_radius"], rtol=1e-9)


def test_bristle_friction_opposes_3d_slip(finger):
    """Compared with Coulomb's law in 3-D: pressed on the tilted plane, then pushed along
    a tangent with x, y and z components beyond the static friction, the tip slides; while
    it slides faster than 50 Stribeck velocities the 3-vector bristle's friction is
    antiparallel to the slip velocity (cosine below -0.999, once the tip has slid five
    presliding displacements mu_s / sigma0 and the bristle has forgotten the direction it
    was loaded in) and its magnitude is fn (mu_c + sigma2 |v|), the sliding LuGre force,
    within 1 %."""
    model = finger["plane"]
    p = model.param_vector(**_placed(model, Q_3D, **TILTED["plane"]), **SOFT)
    d = model.parameter_set.as_dict(p)
    xs, u = _press(model, p, Q_3D, 1.0, 5000, tangential=0.2)
    start = model.output_dict(xs[-1], u, p)
    t = np.cross(start["contact_normal"], [1.0, 0.0, 1.0])
    t /= np.linalg.norm(t)
    assert np.abs(t).min() > 0.2
    rot = start["sensor_rotation"]
    _, jac = model.point_jacobian(xs[-1, :3], rot.T @ (start["contact_point"]
                                                       - start["sensor_origin"]), p)
    push = u - np.asarray(jac).T @ (1.2 * t)
    slide = simulate_fixed(fixed_step(model, "ros2", DT), xs[-1], push, p, 400)
    out = model.outputs(slide.T, np.tile(push, (401, 1)).T, p)
    v, f, fn = (np.asarray(out[model.output_names.index(n)])
                for n in ("slip_velocity", "friction_force", "normal_force"))
    speed, fn = np.linalg.norm(v, axis=0), fn.ravel()
    path = np.cumsum(speed) * DT
    sliding = ((speed > 50 * d["friction_v_s"]) & (fn > 0.1)
               & (path > 5 * d["friction_mu_s"] / d["friction_sigma0"]))
    assert sliding.sum() > 100
    cosine = np.sum(v * f, axis=0)[sliding] / (speed * np.linalg.norm(f, axis=0))[sliding]
    assert cosine.max() < -0.999
    sliding_law = fn * (d["friction_mu_c"] + d["friction_sigma2"] * speed)
    np.testing.assert_allclose(np.linalg.norm(f, axis=0)[sliding], sliding_law[sliding],
                               rtol=1e-2)


def test_contact_lost_and_regained(finger):
    """Compared with separation and statics: pressing the tilted cylinder, pulling away,
    pressing again. While lifted (13 ms) the sensor reads exactly zero and both bristles
    (3-vector and spin) relax (time constant 1 ms) below 1e-4 of their loaded values; the
    state stays finite, and the re-established contact
    again satisfies J^T w = tau within 1e-9 N m. The actuators are without the drivers'
    damping: this open-loop pull was sized for them, and the damped ones lift the tip for
    4.5 ms only."""
    model = finger["cylinder"]
    p = model.param_vector(**_placed(model, Q_3D, **TILTED["cylinder"]), **SOFT, **DRIVERLESS)
    xs, u = _press(model, p, Q_3D, 1.0, 4000, tangential=0.2)
    pressed = model.output_dict(xs[-1], u, p)
    assert pressed["normal_force"] > 0.5 and abs(pressed["spin_torque"]) > 0.0
    rot = pressed["sensor_rotation"]
    _, jac = model.point_jacobian(xs[-1, :3], rot.T @ (pressed["contact_point"]
                                                       - pressed["sensor_origin"]), p)
    # A short pull (net 0.1 N for 20 ms): open loop, a longer one flings the free finger.
    lift = u + np.asarray(jac).T @ (1.1 * pressed["contact_normal"])
    torques = np.vstack([np.tile(lift, (200, 1)), np.tile(u, (8000, 1))])
    run = simulate_fixed(fixed_step(model, "ros2", DT), xs[-1], torques, p, len(torques))
    assert np.all(np.isfinite(run))
    outs = model.outputs(run[:-1].T, torques.T, p)
    contact = np.asarray(outs[model.output_names.index("in_contact")]).ravel()
    wrench = np.vstack([np.asarray(outs[model.output_names.index(n)])
                        for n in ("force_sensor", "torque_sensor")])
    off = np.nonzero(contact[:400] == 0)[0]
    assert off.size > 100  # 10 bristle release times
    assert np.all(wrench[:, off] == 0.0)
    loaded = np.abs(run[off[0], 12:])
    assert loaded.min() > 0.0
    assert np.all(np.abs(run[off[-1], 12:]) < 1e-4 * loaded)
    end = model.output_dict(run[-1], u, p)
    assert end["in_contact"] == 1.0 and end["normal_force"] > 0.5
    np.testing.assert_allclose(_wrench_residual(model, run[-1], u, p), 0.0, atol=1e-9)


@pytest.fixture(scope="module")
def spatial_fmus(tmp_path_factory):
    """The spatial plant (ellipsoid tip, cylinder) as FMI 2 and FMI 3 FMUs: the pipeline of
    export_plant_fmu(chain=spatial_three_joint()) with the ROS2 scheme the native comparison
    steps, compiled at -O0 (faster to build than export_plant_fmu's -O2)."""
    folder = tmp_path_factory.mktemp("spatial_fmus")
    exportable = plant_exportable(build_finger(spatial_three_joint(), tip="ellipsoid",
                                               obj="cylinder"), scheme="ros2")
    return {v: export_fmu(exportable, folder / f"spatial{v}.fmu", fmi_version=v,
                          compiler_flags=("-O0",)) for v in (2, 3)}


@pytest.mark.parametrize("version", [2, 3])
def test_spatial_fmu_validates(spatial_fmus, version):
    """fmpy's validator finds no problem in either FMI version of the spatial plant."""
    assert validate_fmu(str(spatial_fmus[version])) == []


def test_spatial_fmu_co_simulation_matches_native(spatial_fmus, finger):
    """Compared with the native ROS2 step iterated in Python: 30 ms of FMI 3 Co-Simulation
    (1 ms communication step) from the nominal posture pressing down, to 1e-9 relative."""
    model = finger["cylinder"]
    p = model.p_default()
    x = model.initial_state(None, p)
    push = model.holding_torque(NOMINAL_Q_SPATIAL, p) + np.array([0.0, -0.02, -0.01])
    result = simulate_fmu(str(spatial_fmus[3]), fmi_type="CoSimulation", stop_time=0.03,
                          output_interval=1e-3, output=list(model.state_names),
                          start_values={f"tau[{i + 1}]": v for i, v in enumerate(push)})
    step = fixed_step(model, "ros2", DT)
    expected = [x]
    for k in range(1, 301):
        x = np.asarray(step(x, push, p)).ravel()
        if k % 10 == 0:
            expected.append(x)
    got = np.column_stack([result[n] for n in model.state_names])
    scale = np.abs(np.array(expected)).max(axis=0) + 1e-30
    assert np.max(np.abs(got - np.array(expected)) / scale) < 1e-9


def test_export_plant_fmu_takes_the_chain():
    """export_plant_fmu passes chain= to the plant: a two-angle posture is rejected for the
    three-joint finger before anything is compiled."""
    with pytest.raises(ParameterError, match=r"q0: expected shape \(3\)"):
        export_plant_fmu("unused.fmu", tip="ellipsoid", chain=spatial_three_joint(),
                         q0=NOMINAL_Q)
