"""Fixed-step schemes against the tight-tolerance CVODES reference."""

import math

import casadi as ca
import numpy as np
import pytest

from itsense_cosim.errors import ParameterError, SimulationError
from itsense_cosim.plant import NOMINAL_Q, build_finger
from itsense_cosim.plant.integrators import (
    RK4_STEP,
    fixed_step,
    period_function,
    simulate_fixed,
    simulate_reference,
    stiffness_index,
)

# A posture resting on the default cylinder with 0.64 N (found by simulation).
PRESSED_Q = (-0.30874482, -1.19166852)


@pytest.fixture(scope="module")
def model():
    return build_finger()


def _error(model, scheme, dt, x0, u, p, t_end):
    ref = simulate_reference(model, x0, u, p, [0.0, t_end])[-1]
    xs = simulate_fixed(fixed_step(model, scheme, dt), x0, u, p, round(t_end / dt))
    return np.abs(xs[-1, :2] - ref[:2]).max()


def test_ros2_error_against_cvodes_in_contact(model):
    """Compared with CVODES (rtol 1e-10): the finger resting on the cylinder, pushed 0.1 s
    with a torque step while sticking (smooth segment). ROS2 link-angle error at 1e-4 s
    is below 1e-5 rad (measured 1.7e-7; RK4 1.4e-12) and falls about 4x when the step is halved
    (second order). The actuators are without the drivers' damping, which would smooth the
    step's transient to errors of 1e-10 rad, where the reference's own tolerance blurs the
    order."""
    p = model.param_vector(actuator1_damping=0.0, actuator2_damping=0.0)
    x0 = model.initial_state(PRESSED_Q, p)
    u = model.holding_torque(PRESSED_Q, p) + [-0.01, 0.0]
    e1 = _error(model, "ros2", 1e-4, x0, u, p, 0.1)
    e2 = _error(model, "ros2", 5e-5, x0, u, p, 0.1)
    assert e1 < 1e-5
    assert 3.0 < e1 / e2 < 5.0


def test_ros2_error_against_cvodes_free_swing(model):
    """Compared with CVODES: out of contact, 0.2 s after a torque step; ROS2 at 1e-4 s within
    1e-5 rad (measured 2.9e-6), linearly implicit Euler first order (error halves with the
    step; 1.9e-3 rad at 1e-4 s)."""
    p = model.param_vector(object_y=-1.0)
    x0 = model.initial_state(NOMINAL_Q, p)
    u = model.holding_torque(NOMINAL_Q, p) + [0.01, -0.005]
    assert _error(model, "ros2", 1e-4, x0, u, p, 0.2) < 1e-5
    e1 = _error(model, "linearly_implicit_euler", 1e-4, x0, u, p, 0.2)
    e2 = _error(model, "linearly_implicit_euler", 5e-5, x0, u, p, 0.2)
    assert 1.8 < e1 / e2 < 2.2


def test_stiff_parameters_ros2_stable_rk4_not(model):
    """Compared with CVODES and the RK4 stability limit (h |lambda| < 2.8): with a stiff
    contact (1e8 N/m^1.5) and bristles (sigma0 = 1e6 1/m), h max|lambda| is far above the
    limit; RK4 diverges while ROS2 (L-stable) stays within 1e-7 rad of the reference."""
    p = model.param_vector(contact_stiffness=1e8, friction_sigma0=1e6, friction_sigma1=100.0)
    x0 = model.initial_state(PRESSED_Q, p)
    u = model.holding_torque(PRESSED_Q, p) + [-0.01, 0.0]
    assert stiffness_index(model, x0, u, p, 1e-4) > 10.0
    assert stiffness_index(model, model.initial_state(PRESSED_Q), u, model.p_default()) < 1.0
    assert _error(model, "ros2", 1e-4, x0, u, p, 0.05) < 1e-7
    with pytest.raises(SimulationError):
        simulate_fixed(fixed_step(model, "rk4", 1e-4), x0, u, p, 500)


def test_rk4_step_inside_its_stability_bound_at_the_stiff_corner():
    """Compared with RK4's stability limit (h |lambda| < 2.8): over 2 s at the operating
    envelope's stiffest corner (3 N on joints of 100 N m/rad, a 15 mm cylinder, sliding at
    10 mm/s, the loop closed), the stiffness index at the recommended RK4 step stays below
    1 in every sampled state, in contact and sticking or sliding (0.65 measured)."""
    from itsense_cosim.scenarios import load_scenario, simulate
    from itsense_cosim.scenarios.loop import build_loop

    over = {"simulation.scheme": "rk4", "object.placement": "below_fingertip",
            "control.normal_force": 3.0, "plant.joint1_stiffness": 100.0,
            "plant.joint2_stiffness": 100.0, "object.radius": 0.015,
            "control.tangential_speed": 0.01, "duration": 2.0}
    loop = build_loop(load_scenario("cylinder_38mm", over))
    series = simulate("cylinder_38mm", progress=False, **over).timeseries
    states = series[["q_1", "q_2", "dq_1", "dq_2", "theta_1", "theta_2", "dtheta_1",
                     "dtheta_2", "bristle"]].to_numpy()
    torques = series[["tau_1", "tau_2"]].to_numpy()
    pressed = np.flatnonzero(series["true_normal_force"].to_numpy() > 1.0)
    assert pressed.size > 1000
    index = [stiffness_index(loop.model, states[k], torques[k], loop.p_plant, RK4_STEP)
             for k in pressed[::10]]
    assert max(index) < 1.0


def test_period_function_is_repeated_steps(model):
    """Compared with ten explicit calls of the step: one control period by fold."""
    p = model.p_default()
    x0 = model.initial_state(PRESSED_Q, p)
    u = model.holding_torque(PRESSED_Q, p) + [-0.02, 0.01]
    step = fixed_step(model, "ros2", 1e-4)
    x = x0
    for _ in range(10):
        x = step(x, u, p)
    np.testing.assert_allclose(np.asarray(period_function(step, 10)(x0, u, p)).ravel(),
                               np.asarray(x).ravel(), rtol=1e-13, atol=1e-15)


def test_functions_are_plain_sx(model):
    """The Functions the loop and the FMU use are SX (no plugin), with named ports."""
    step = fixed_step(model, "ros2", 1e-4)
    for f in (model.rhs, model.outputs, model.point_jacobian, step):
        assert f.is_a("SXFunction")
    assert step.name_in() == ["x", "u", "p"] and step.name_out() == ["x_next"]
    assert math.isfinite(float(ca.norm_inf(step(np.zeros(model.nx), [0, 0], model.p_default()))))


def test_bad_integrator_arguments(model):
    """Unknown scheme, non-positive step, bad substep count, bad time grid."""
    with pytest.raises(ParameterError, match="scheme"):
        fixed_step(model, "euler")
    with pytest.raises(ParameterError, match="dt"):
        fixed_step(model, "ros2", 0.0)
    with pytest.raises(ParameterError, match="n_substeps"):
        period_function(fixed_step(model), 0)
    with pytest.raises(ParameterError, match="t_grid"):
        simulate_reference(model, np.zeros(model.nx), [0, 0], model.p_default(), [0.0, 0.0])
