"""DOPRI5 on a fixed step, bisected where its error estimate fails: against analytic
solutions, an independent implementation of the Dormand-Prince tableau, CVODES on the finger,
and itself in CasADi's virtual machine, compiled and in the lanes."""

import casadi as ca
import numpy as np
import pytest
from conditioning import assert_paths_agree

import itsense_cosim.plant.integrators as integrators
from itsense_cosim.compiled.codegen import compiled
from itsense_cosim.compiled.lanes import Lanes
from itsense_cosim.errors import ParameterError
from itsense_cosim.plant import build_finger
from itsense_cosim.plant.integrators import (
    ERROR_SCALES,
    fixed_step,
    integrator_states,
    period_function,
    plant_period,
    simulate_reference,
)

# The finger resting on the default cylinder (as in test_plant_integration).
PRESSED_Q = (-0.30874482, -1.19166852)

# Dormand & Prince (1980) in the Butcher form of Hairer, Norsett & Wanner, Solving ODEs I,
# Table 5.2: written out here again, not taken from the module.
_C = np.array([0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1])
_A = np.array([[0, 0, 0, 0, 0],
               [1 / 5, 0, 0, 0, 0],
               [3 / 40, 9 / 40, 0, 0, 0],
               [44 / 45, -56 / 15, 32 / 9, 0, 0],
               [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0],
               [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656]])
_B5 = np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
# The embedded fourth-order weights, the last one on f(x_next).
_B4 = np.array([5179 / 57600, 0, 7571 / 16695, 393 / 640, -92097 / 339200, 187 / 2100,
                1 / 40])


def _dp5_step(f, x, h):
    ks = []
    for i in range(6):
        ks.append(f(x + h * sum(_A[i, j] * ks[j] for j in range(i))))
    return x + h * sum(b * k for b, k in zip(_B5, ks, strict=True))


def _oscillator(omega):
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    p = ca.SX.sym("p", 1)
    return ca.Function("rhs", [x, u, p], [ca.vertcat(x[1], -omega**2 * x[0] + u + 0 * p)])


def test_fifth_order_on_a_harmonic_oscillator():
    """Against the analytic solution cos(w t): over 0.2 s with steps small enough that no
    step is bisected, the error falls 2^5-fold when the step is halved (fifth order)."""
    omega = 2 * np.pi * 5.0
    rhs = _oscillator(omega)
    errors = []
    for n in (200, 400):
        step = fixed_step(rhs, "dopri5", 0.2 / n)
        x = np.array([1.0, 0.0])
        for _ in range(n):
            x = np.asarray(step(x, 0.0, 0.0)).ravel()
        errors.append(abs(x[0] - np.cos(omega * 0.2)))
    assert errors[0] < 1e-8
    assert 25 < errors[0] / errors[1] < 40


def test_an_accepted_step_is_the_dormand_prince_formula():
    """On the finger pressing the cylinder (a smooth step, accepted as it is): the step is
    the fifth-order Dormand-Prince formula written out independently, to round-off."""
    model = build_finger()
    p = model.p_default()
    x0 = model.initial_state(PRESSED_Q, p)
    u = model.holding_torque(PRESSED_Q, p) + [-0.01, 0.0]
    h = 1e-5
    want = _dp5_step(lambda x: np.asarray(model.rhs(x, u, p)).ravel(), x0, h)
    got = np.asarray(fixed_step(model, "dopri5", h)(x0, u, p)).ravel()
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


def test_a_kink_inside_a_step_is_bisected():
    """y' = sqrt(max(t - t0, 0)), t' = 1, the bend the Hertz force (depth^1.5) puts in the
    right-hand side at first touch: against the analytic y = 2/3 (t - t0)^1.5, one step of
    1 ms across t0 is 30 times closer with bisection than without (measured 4.7e-8 against
    1.7e-6)."""
    x = ca.SX.sym("x", 2)
    u, p = ca.SX.sym("u", 1), ca.SX.sym("p", 1)
    t0 = 3.3e-4
    rhs = ca.Function("rhs", [x, u, p], [ca.vertcat(ca.sqrt(ca.fmax(x[1] - t0, 0)), 1 + 0 * u
                                                    + 0 * p)])
    want = 2 / 3 * (1e-3 - t0) ** 1.5
    bisected = abs(float(fixed_step(rhs, "dopri5", 1e-3)([0.0, 0.0], 0.0, 0.0)[0]) - want)
    assert bisected < 1e-7
    depth = integrators.DOPRI5_DEPTH
    integrators.DOPRI5_DEPTH = 0
    try:
        plain = abs(float(fixed_step(rhs, "dopri5", 1e-3)([0.0, 0.0], 0.0, 0.0)[0]) - want)
    finally:
        integrators.DOPRI5_DEPTH = depth
    assert plain > 30 * bisected


def test_finger_in_stick_slip_against_cvodes():
    """Against CVODES (rtol 1e-10): the finger pushed to and fro along the cylinder for
    50 ms, torque steps of 0.04 N m every 5 ms that make the tip slip and reverse. DOPRI5 at
    5e-4 s is within 1e-6 rad of the reference in the link angles (measured 3.7e-7), less
    than half RK4's error at 1e-4 s (1.4e-6)."""
    model = build_finger()
    p = model.p_default()
    x = model.initial_state(PRESSED_Q, p)
    hold = model.holding_torque(PRESSED_Q, p)
    torques = [hold + [-0.04, 0.0], hold + [0.04, 0.0]] * 5
    ref = simulate_reference(model, x, np.array(torques), p, np.linspace(0.0, 0.05, 11))
    assert np.ptp(ref[:, 8]) > 1e-4  # m: the bristle went through sliding both ways
    errors = {}
    for scheme, step in (("dopri5", 5e-4), ("rk4", 1e-4)):
        period = plant_period(model, scheme, step, round(5e-3 / step))
        ours = [np.r_[x, np.zeros(len(integrator_states(scheme)))]]
        for tau in torques:
            ours.append(np.asarray(period(ours[-1], tau, p)).ravel())
        errors[scheme] = np.abs(np.array(ours)[:, :2] - ref[:, :2]).max()
    assert errors["dopri5"] < 1e-6
    assert errors["dopri5"] < 0.5 * errors["rk4"]


def test_period_is_the_same_in_the_virtual_machine_compiled_and_in_lanes():
    """The period with its branches evaluated by CasADi's virtual machine, compiled from
    CasADi's C and written as lanes whose members take different branches (one pressing
    smoothly, others across torque steps, one starting two levels down): the same numbers
    to round-off, each lane its own. The compiled C is the virtual machine's sequence of
    operations (1e-13: the same bits here); the lanes' sin, cos and exp come from libmvec
    (4 ulp, per machine), which the stiff bristle amplifies: a state near zero moves by
    2e-12 when the inputs move by 1e-15 relative, 200 times the former atol of 1e-14, so
    the lanes are compared with the virtual machine within ten times that spread
    (tests/conditioning.py)."""
    model = build_finger()
    p = model.p_default()
    x0 = np.r_[model.initial_state(PRESSED_Q, p), 0.0]
    hold = model.holding_torque(PRESSED_Q, p)
    period = plant_period(model, "dopri5", 5e-4, 2)
    x = ca.MX.sym("x", model.nx + 1)
    u, pp = ca.MX.sym("u", model.nu), ca.MX.sym("p", model.np)
    step = ca.Function("plant_step", [x, u, pp], [period(x, u, pp), x])
    lanes = Lanes(step, 5)
    us = np.stack([hold, hold + [-0.2, 0.1], hold + [0.3, -0.2], hold, hold], axis=-1)
    xs = np.column_stack([x0, x0, x0, x0 + 1e-4, x0])
    xs[-1, 4] = 2.0  # the depth its first step starts at
    depths = xs[-1].copy()  # the depth each lane starts at: an integer, not perturbed

    def on_lanes(states, us, p):
        return lanes(np.vstack([states, depths]), us[None], np.tile(p[:, None], (1, 5)))[0][0]

    def one_by_one(states, us, p):
        xs = np.vstack([states, depths])
        return np.column_stack([np.asarray(step(xs[:, k], us[:, k], p)[0]).ravel()
                                for k in range(5)])

    depth = integrators.DOPRI5_DEPTH
    integrators.DOPRI5_DEPTH = 0
    try:
        plain = plant_period(model, "dopri5", 5e-4, 2)
    finally:
        integrators.DOPRI5_DEPTH = depth
    bisected = [not np.array_equal(np.asarray(plain(xs[:, k], us[:, k], p)).ravel(),
                                   np.asarray(period(xs[:, k], us[:, k], p)).ravel())
                for k in range(5)]
    assert bisected == [False, True, True, True, True]
    native = compiled(step)
    for k in range(5):
        want = np.asarray(step(xs[:, k], us[:, k], p)[0]).ravel()
        np.testing.assert_allclose(np.asarray(native(xs[:, k], us[:, k], p)[0]).ravel(), want,
                                   rtol=1e-13, atol=1e-16)
    assert_paths_agree(on_lanes, one_by_one, (xs[:-1], us, p))


def _reference_periods(f, x, torques, h, n, scales, memory):
    """DOPRI5 bisected where it fails, each step starting at the depth the one before ended
    at (down to ``memory``), written out from the module's description with the tableau
    above: the states after each period and the depth each period's first step started
    at."""
    relax, deepest = integrators.DOPRI5_RELAX, integrators.DOPRI5_DEPTH

    def attempt(x, u, length):
        ks = [f(x, u)]
        for i in range(1, 6):
            ks.append(f(x + length * sum(_A[i, j] * ks[j] for j in range(i)), u))
        x5 = x + length * sum(b * k for b, k in zip(_B5, ks, strict=True))
        ks.append(f(x5, u))
        x4 = x + length * sum(b * k for b, k in zip(_B4, ks, strict=True))
        return x5, np.max(np.abs(x5 - x4) / scales)

    def level(x, u, depth, start):
        if depth < start:
            x, _ = level(x, u, depth + 1, start)
            return level(x, u, depth + 1, start)
        tried, ratio = attempt(x, u, h / 2**depth)
        if ratio > 1 and depth < deepest:
            x, _ = level(x, u, depth + 1, start)
            return level(x, u, depth + 1, start)
        return tried, (depth, ratio)

    start, states, starts = 0, [], []
    for u in torques:
        starts.append(start)
        for _ in range(n):
            x, (depth, ratio) = level(x, u, 0, start)
            start = min(max(depth - 1, 0) if ratio < relax else depth, memory)
        states.append(x)
    return np.array(states), starts


@pytest.mark.parametrize("memory", [True, False])
def test_each_step_starts_at_the_depth_the_last_one_ended_at(memory):
    """Against DOPRI5 with bisection and the remembered start depth written out in numpy:
    the finger pushed to and fro for 20 ms, so that steps bisect and later steps start split
    (both seen), period after period with the depth carried in the state. A negative depth
    (the lanes' start) keeps every step at the top level: the reference without memory."""
    model = build_finger()
    p = model.p_default()
    x0 = model.initial_state(PRESSED_Q, p)
    hold = model.holding_torque(PRESSED_Q, p)
    torques = [hold + [-0.04, 0.0]] * 10 + [hold + [0.04, 0.0]] * 10
    scales = np.array([ERROR_SCALES[unit] for unit in model.state_units])
    want, starts = _reference_periods(lambda x, u: np.asarray(model.rhs(x, u, p)).ravel(),
                                      x0, torques, 5e-4, 2, scales,
                                      integrators.DOPRI5_MEMORY if memory else 0)
    assert (max(starts) > 0 and starts.count(0) > 0) if memory else max(starts) == 0
    (start,) = integrator_states("dopri5")
    period = plant_period(model, "dopri5", 5e-4, 2)
    state = np.r_[x0, start.start if memory else start.lane_start]
    for k, tau in enumerate(torques):
        assert state[-1] == (starts[k] if memory else -1.0)
        state = np.asarray(period(state, tau, p)).ravel()
        np.testing.assert_allclose(state[:-1], want[k], rtol=1e-10, atol=1e-15)


def test_period_of_steps_equals_the_plant_period():
    """``period_function`` folds the DOPRI5 step (an MX Function) as it does any step: two
    steps of 1e-4 s that need no bisection (so that the plant period's remembered depth stays
    0) equal ``plant_period``, which hands each step's last stage to the next instead of
    evaluating it again, to round-off."""
    model = build_finger()
    p = model.p_default()
    x0 = model.initial_state(PRESSED_Q, p)
    u = model.holding_torque(PRESSED_Q, p) + [-0.02, 0.01]
    folded = period_function(fixed_step(model, "dopri5", 1e-4), 2)
    whole = np.asarray(plant_period(model, "dopri5", 1e-4, 2)(np.r_[x0, 0.0], u, p)).ravel()
    assert whole[-1] == 0.0
    np.testing.assert_allclose(np.asarray(folded(x0, u, p)).ravel(), whole[:-1], rtol=1e-12,
                               atol=1e-15)


def test_a_model_state_without_an_error_scale_is_refused():
    """A model whose states have a unit DOPRI5 has no tolerance for: the error names it."""

    class Model:
        rhs = _oscillator(1.0)
        state_units = ("rad", "kg")

    with pytest.raises(ParameterError, match="kg"):
        fixed_step(Model(), "dopri5", 1e-3)
