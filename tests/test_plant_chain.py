"""Serial-chain finger: kinematics, dynamics, energy, equilibrium, elastic mode, bad input."""

import math

import numpy as np
import pytest

from itsense_cosim.errors import ParameterError
from itsense_cosim.plant import Chain, Joint, Link, build_finger, planar_two_link
from itsense_cosim.plant.integrators import fixed_step, simulate_fixed, simulate_reference

# Far below the default finger: no contact, so no contact or friction forces.
AWAY = {"object_y": -1.0}
# Open-loop physics checks run on soft joints (a few N m/rad): there the elastic and contact
# modes settle within the test windows, and the figures in the docstrings were measured.
SOFT_JOINTS = {"joint1_stiffness": 5.0, "joint2_stiffness": 2.0}


@pytest.fixture(scope="module")
def model():
    return build_finger()


def _numbers(model, p):
    d = model.parameter_set.as_dict(p)
    return (d["link1_length"], d["link2_length"], d["link1_mass"], d["link2_mass"],
            d["link1_com"], d["link2_com"], d["link1_inertia_zz"], d["link2_inertia_zz"],
            -d["gravity_y"])


def test_state_and_metadata(model):
    """Compared with the documented layout: 9 states, 2 inputs, named and with units."""
    assert model.state_names == ("q1", "q2", "dq1", "dq2", "theta1", "theta2", "dtheta1",
                                 "dtheta2", "z1")
    assert model.input_names == ("tau_1", "tau_2") and model.input_units == ("N m", "N m")
    assert model.rhs.name_in() == ["x", "u", "p"] and model.rhs.name_out() == ["xdot"]
    assert (model.nx, model.nu, model.np) == (9, 2, len(model.parameters))
    for par in model.parameters:
        assert par.unit and par.description and par.admits(par.default)
    for name in ("force_sensor", "torque_sensor", "sensor_rotation", "contact_point",
                 "slip_velocity", "in_contact", "normal_force", "penetration"):
        assert name in model.output_names
    assert model.outputs.size_out("sensor_rotation") == (3, 3)


def test_point_jacobian_matches_paper_formula(model):
    """Compared with the closed-form planar Jacobian of the paper's Fig. 4 (with the
    sensor x axis along the link and y across it): p = a(C1, S1) + (b + x)(C12, S12)
    + y(-S12, C12)."""
    p = model.p_default()
    a, b = _numbers(model, p)[:2]
    q = np.array([0.4, -0.9])
    point = np.array([0.011, -0.004, 0.0])
    pos, jac = (np.asarray(v) for v in model.point_jacobian(q, point, p))
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s12, c12 = math.sin(q.sum()), math.cos(q.sum())
    x, y = point[:2]
    want_pos = [a * c1 + (b + x) * c12 - y * s12, a * s1 + (b + x) * s12 + y * c12, 0.0]
    j2 = [-(b + x) * s12 - y * c12, (b + x) * c12 - y * s12, 0.0]
    want_jac = np.array([[-a * s1 + j2[0], j2[0]], [a * c1 + j2[1], j2[1]], [0.0, 0.0]])
    np.testing.assert_allclose(pos.ravel(), want_pos, atol=1e-15)
    np.testing.assert_allclose(jac, want_jac, atol=1e-15)


def test_holding_torque_matches_textbook_gravity(model):
    """Compared with the two-link gravity torques of a textbook (Spong, Robot Modeling and
    Control, Sect. 7.4): tau2 = m2 g c2 C12, tau1 = (m1 c1 + m2 a) g C1 + tau2."""
    p = model.param_vector(**AWAY)
    a, _, m1, m2, c1, c2, _, _, g = _numbers(model, p)
    q = np.array([0.3, 0.5])
    tau2 = m2 * g * c2 * math.cos(q.sum())
    tau1 = (m1 * c1 + m2 * a) * g * math.cos(q[0]) + tau2
    np.testing.assert_allclose(model.holding_torque(q, p), [tau1, tau2], rtol=1e-12)


def test_mass_matrix_and_coriolis_match_the_textbook_two_link(model):
    """Compared with the planar two-link dynamics of a textbook (Spong, Robot Modeling and
    Control, Sect. 7.4): M11 = m1 c1^2 + m2 (a^2 + c2^2 + 2 a c2 C2) + I1 + I2,
    M12 = m2 (c2^2 + a c2 C2) + I2, M22 = m2 c2^2 + I2, and with h = -m2 a c2 S2 the
    Coriolis torques h (2 dq1 dq2 + dq2^2) and -h dq1^2: the Newton-Euler recursion must give
    the accelerations of M ddq = tau - C - G."""
    p = model.param_vector(joint1_damping=0.0, joint2_damping=0.0, **AWAY)
    a, _, m1, m2, c1, c2, i1, i2, g = _numbers(model, p)
    q, dq = np.array([0.4, -0.9]), np.array([1.3, -2.1])
    cos2, sin2 = math.cos(q[1]), math.sin(q[1])
    mass = np.array([[m1 * c1**2 + m2 * (a**2 + c2**2 + 2 * a * c2 * cos2) + i1 + i2,
                      m2 * (c2**2 + a * c2 * cos2) + i2],
                     [m2 * (c2**2 + a * c2 * cos2) + i2, m2 * c2**2 + i2]])
    h = -m2 * a * c2 * sin2
    coriolis = np.array([h * (2 * dq[0] * dq[1] + dq[1] ** 2), -h * dq[0] ** 2])
    tau2 = m2 * g * c2 * math.cos(q.sum())
    gravity = np.array([(m1 * c1 + m2 * a) * g * math.cos(q[0]) + tau2, tau2])
    theta = q + np.array([0.02, -0.01])
    spring = np.array([30.0, 30.0]) * (theta - q)
    x = np.concatenate([q, dq, theta, np.zeros(2), [0.0]])
    xdot = np.asarray(model.rhs(x, [0.0, 0.0], p)).ravel()
    expected = np.linalg.solve(mass, spring - coriolis - gravity)
    np.testing.assert_allclose(xdot[2:4], expected, rtol=1e-12)


def test_spatial_dynamics_match_lagranges_equations():
    """Compared with Lagrange's equations differentiated by CasADi: the kinetic energy of the
    spatial three-joint finger from world-frame centre-of-mass and angular-velocity
    Jacobians, ``M = d2T/ddq2``, ``C + G = d(dT/ddq)/dq dq - dT/dq + dV/dq``; the
    link-frame Newton-Euler recursion must give the same mass matrix and bias torques."""
    import casadi as ca

    from itsense_cosim.geometry import rotation_matrix
    from itsense_cosim.plant.chain import chain_expressions, chain_parameters, spatial_three_joint
    from itsense_cosim.plant.parameters import ParameterSet

    chain = spatial_three_joint()
    params = ParameterSet(chain_parameters(chain))
    sym = params.symbol
    q, dq = ca.SX.sym("q", 3), ca.SX.sym("dq", 3)
    gravity = ca.DM([0.0, -9.81, 0.0])
    ce = chain_expressions(chain, params, q, dq, gravity)
    rot, origin, axes = ca.SX.eye(3), ca.SX.zeros(3, 1), []
    kinetic, potential = 0, 0
    for i, (joint, link) in enumerate(zip(chain.joints, chain.links, strict=True)):
        axes.append(ca.mtimes(rot, ca.DM(joint.axis)))
        rot = ca.mtimes(rot, rotation_matrix(np.array(joint.axis), q[i]))
        com = origin + sym(f"link{i + 1}_com") * rot[:, 0]
        omega_link = ca.mtimes(rot.T, ca.mtimes(ca.horzcat(*axes), dq[:i + 1]))
        v_com = ca.mtimes(ca.jacobian(com, q), dq)
        kinetic += 0.5 * sym(f"link{i + 1}_mass") * ca.dot(v_com, v_com)
        kinetic += 0.5 * ca.dot(omega_link, ca.mtimes(ca.DM(link.inertia), omega_link))
        potential -= sym(f"link{i + 1}_mass") * ca.dot(gravity, com)
        origin = origin + sym(f"link{i + 1}_length") * rot[:, 0]
    mass = ca.hessian(kinetic, dq)[0]
    dt_ddq = ca.gradient(kinetic, dq)
    bias = (ca.mtimes(ca.jacobian(dt_ddq, q), dq) - ca.gradient(kinetic, q)
            + ca.gradient(potential, q))
    check = ca.Function("check", [q, dq, params.symbols()],
                        [ce.mass_matrix - mass, ce.bias - bias, mass, bias])
    rng = np.random.default_rng(3)
    for _ in range(5):
        dm, db, m, b = (np.asarray(v) for v in check(rng.normal(size=3), rng.normal(size=3),
                                                     params.defaults()))
        assert np.abs(dm).max() < 1e-12 * np.abs(m).max()
        assert np.abs(db).max() < 1e-12 * np.abs(b).max()


def test_static_equilibrium_under_gravity(model):
    """Compared with rest: started by initial_state (spring pre-deflected by gravity) and
    driven by the holding torque, the finger stays still (CVODES, 0.2 s: |q - q0| < 1e-9)."""
    p = model.param_vector(**AWAY, **SOFT_JOINTS)
    q0 = np.array([0.3, 0.5])
    x0 = model.initial_state(q0, p)
    u = model.holding_torque(q0, p)
    assert np.abs(np.asarray(model.rhs(x0, u, p))).max() < 1e-10
    xs = simulate_reference(model, x0, u, p, [0.0, 0.1, 0.2])
    np.testing.assert_allclose(xs[-1], x0, atol=1e-9)


def test_energy_conserved_without_damping_and_friction(model):
    """Compared with conservation of energy: joint and driver damping zero, out of contact, the
    mechanical energy (links, actuators, springs, gravity) of a 0.5 s swing stays constant
    to the CVODES tolerance: with rtol 1e-12 it varies by 1.7e-10 J (8e-9 J at rtol 1e-10,
    so the residue is the integrator's) while the finger swings through 3.3 rad."""
    p = model.param_vector(joint1_damping=0.0, joint2_damping=0.0, actuator1_damping=0.0,
                           actuator2_damping=0.0, **AWAY, **SOFT_JOINTS)
    x0 = model.initial_state((0.2, 0.6), p)
    x0[4:6] += (0.05, -0.08)  # released with the springs wound up
    t = np.linspace(0.0, 0.5, 51)
    xs = simulate_reference(model, x0, [0.0, 0.0], p, t, rtol=1e-12, atol=1e-14)
    out = model.outputs(xs.T, np.zeros((2, t.size)), p)
    energy = np.asarray(out[model.output_names.index("energy")]).ravel()
    kinetic_swing = np.ptp(np.asarray(out[model.output_names.index("q")])[0])
    assert kinetic_swing > 1.0
    assert np.ptp(energy) < 1e-9


def test_the_drivers_dissipate_their_damping_times_the_rotor_rate_squared(model):
    """Compared with the energy balance: joint damping zero and out of contact, the motor
    drivers' rate feedback is the only loss, so the mechanical energy falls by the integral
    of ``sum D_a dtheta^2`` (trapezoid over 2001 CVODES samples of a 0.2 s swing, rtol
    1e-12) to 1e-4 of the energy lost, and by nothing without the drivers."""
    p = model.param_vector(joint1_damping=0.0, joint2_damping=0.0, actuator1_damping=0.02,
                           actuator2_damping=0.01, **AWAY, **SOFT_JOINTS)
    x0 = model.initial_state((0.2, 0.6), p)
    x0[4:6] += (0.05, -0.08)
    t = np.linspace(0.0, 0.2, 2001)
    xs = simulate_reference(model, x0, [0.0, 0.0], p, t, rtol=1e-12, atol=1e-14)
    out = model.outputs(xs.T, np.zeros((2, t.size)), p)
    energy = np.asarray(out[model.output_names.index("energy")]).ravel()
    power = 0.02 * xs[:, 6] ** 2 + 0.01 * xs[:, 7] ** 2
    dissipated = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1])
                                                  * np.diff(t))])
    lost = energy[0] - energy[-1]
    assert lost > 1e-3
    np.testing.assert_allclose(energy[0] - energy, dissipated, atol=1e-4 * lost)


def test_elastic_mode_frequency_of_one_joint():
    """Compared with the analytic two-inertia frequency: one joint, no gravity, no damping,
    sqrt(k (1/B + 1/I)) with I = Izz + m c^2, measured from the zero crossings of the spring
    deflection of a free oscillation (ROS2 at 1e-5 s) within 0.1 %."""
    chain = Chain((Joint(stiffness=3.0, damping=0.0, actuator_inertia=4e-5,
                         driver_damping=0.0),),
                  (Link(0.05, 0.03, 0.02, (1e-6, 6e-6, 6e-6)),))
    model = build_finger(chain)
    p = model.param_vector(gravity_y=0.0, **AWAY)
    inertia = 6e-6 + 0.03 * 0.02**2
    omega = math.sqrt(3.0 * (1 / 4e-5 + 1 / inertia))
    x0 = model.initial_state((0.0,), p)
    x0[2] = 0.01
    dt = 1e-5
    n = round(5 * 2 * math.pi / omega / dt)
    xs = simulate_fixed(fixed_step(model, "ros2", dt), x0, [0.0], p, n)
    deflection = xs[:, 2] - xs[:, 0]
    sign = np.signbit(deflection)
    idx = np.nonzero(sign[1:] != sign[:-1])[0]
    t_cross = (idx + deflection[idx] / (deflection[idx] - deflection[idx + 1])) * dt
    period = 2 * np.mean(np.diff(t_cross))
    np.testing.assert_allclose(2 * math.pi / period, omega, rtol=1e-3)


def test_planar_default_description():
    """Compared with the requested ranges: links 40-60 mm, tens of grams, joints of
    1-100 N m/rad (tendon-driven finger joints)."""
    chain = planar_two_link()
    assert chain.is_planar and chain.n_joints == 2
    for link, joint in zip(chain.links, chain.joints, strict=True):
        assert 0.04 <= link.length <= 0.06 and 0.01 <= link.mass <= 0.1
        assert 1.0 <= joint.stiffness <= 100.0


@pytest.mark.parametrize(("overrides", "name", "bound"), [
    ({"link1_mass": -0.01}, "link1_mass", r"\(0, inf\) kg"),
    ({"joint2_stiffness": -2.0}, "joint2_stiffness", r"\(0, inf\) N m/rad"),
    ({"actuator1_inertia": 0.0}, "actuator1_inertia", "kg m"),
    ({"tip_radius": 0.0}, "tip_radius", r"\(0, inf\) m"),
    ({"object_radius": -0.01}, "object_radius", r"\(0, inf\) m"),
    ({"friction_mu_s": 0.3}, "friction_mu_s", "friction_mu_c"),
    ({"no_such_thing": 1.0}, "no_such_thing", "unknown"),
])
def test_bad_parameters(model, overrides, name, bound):
    """Negative mass or stiffness, zero-size tip, Fs < Fc, unknown name: ParameterError
    (a ValueError) naming the parameter and the allowed range."""
    with pytest.raises(ValueError, match=name) as info:
        model.param_vector(**overrides)
    assert isinstance(info.value, ParameterError)
    assert info.match(bound)


def test_bad_descriptions():
    """A negative mass in the description, a non-convex tip or an unknown object kind."""
    with pytest.raises(ParameterError, match="link1_mass"):
        build_finger(Chain((Joint(),), (Link(0.05, -0.01, 0.02, (1e-6, 1e-6, 1e-6)),)))
    with pytest.raises(ParameterError, match="convex"):
        build_finger(tip="torus")
    with pytest.raises(ParameterError, match="obj"):
        build_finger(obj="cube")
    with pytest.raises(ParameterError, match="axis"):
        Joint(axis=(0.0, 0.0, 0.0))


def test_object_intersecting_base_or_tip(model):
    """An object around the finger base, or a tip starting deep inside the object."""
    with pytest.raises(ParameterError, match="base"):
        model.initial_state((-0.3, -1.2), model.param_vector(object_x=0.0, object_y=0.0))
    with pytest.raises(ParameterError, match="q0"):
        model.initial_state((-0.3, -1.2), model.param_vector(object_y=-0.085))
