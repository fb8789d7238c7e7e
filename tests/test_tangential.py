"""The reduced tangential loop: equilibrium, sliding poles, stick-slip map and hunting."""

import math

import casadi as ca
import numpy as np
import pytest

from itsense_cosim.design.robust import NOMINAL
from itsense_cosim.design.stick_slip import sliding_poles
from itsense_cosim.design.tangential import (
    finger_tangential_loop,
    hunting_cycle,
    simulate_setpoint,
    simulate_tangential,
    sliding_equilibrium,
    tangential_map,
    tangential_poles,
    tangential_rhs,
    tangential_states,
)
from itsense_cosim.errors import ParameterError
from itsense_cosim.plant.finger import build_finger

MODEL = build_finger()
STICTION = {"friction_mu_s": 1.0, "friction_mu_c": 0.5}  # the stick-slip scenarios' pad


@pytest.fixture(scope="module")
def finger_loop():
    """The stick-slip finger under the nominal design's position loop (design.robust.NOMINAL),
    the compliant servo these closed-loop facts were established on."""
    return finger_tangential_loop(MODEL, p=MODEL.param_vector(**STICTION), controller=NOMINAL)


@pytest.mark.parametrize("changes", [
    {}, {"compensation_gain": 0.9}, {"compensation_gain": 0.9, "compensation_filter": 0.0},
    {"compensation_gain": 0.9, "sensor_delay": 1e-3}, {"feedback": "tip"}, {"ki": 0.0},
    {"friction_model": "lugre"}])
def test_sliding_is_an_equilibrium_and_poles_match_finite_differences(finger_loop, changes):
    """rhs vanishes at the equilibrium; the AD poles equal those of a central-difference
    Jacobian (an independent derivative)."""
    loop = finger_loop.replace(**changes)
    rhs = tangential_rhs(loop)
    x0 = sliding_equilibrium(loop)
    xdot = np.asarray(rhs(x0)).ravel()
    scale = np.abs(np.asarray(rhs(x0 + 1e-6)).ravel()).max()
    assert np.abs(xdot).max() < 1e-9 * scale
    n = x0.size
    steps = 1e-7 * np.maximum(np.abs(x0), 1e-6)
    cols = [(np.asarray(rhs(x0 + h * e)).ravel() - np.asarray(rhs(x0 - h * e)).ravel()) / (2 * h)
            for h, e in zip(steps, np.eye(n), strict=True)]
    fd = np.sort_complex(np.linalg.eigvals(np.column_stack(cols)))
    ad = np.sort_complex(tangential_poles(loop))
    assert np.allclose(ad, fd, rtol=1e-4, atol=1e-4 * np.abs(ad).max())


def test_rigidly_tracking_actuator_gives_the_mass_spring_cubic(finger_loop):
    """With a massless, stiffly position-controlled actuator the tip is the Canudas de Wit
    mass dragged through a spring: its poles are the hand-derived cubic of stick_slip."""
    loop = finger_loop.replace(actuator_mass=1e-7, kp=1e7, kd=2 * math.sqrt(1e7 * 1e-7) * 50,
                               ki=0.0, damping=0.0, tf=0.0, spring_damping=0.0,
                               friction_model="lugre", speed=5e-3)
    cubic = np.sort_complex(sliding_poles(loop.tip_mass, loop.stiffness, loop.speed,
                                          loop.friction, loop.normal_force))
    poles = tangential_poles(loop)
    near = np.array([poles[np.argmin(np.abs(poles - c))] for c in cubic])
    assert np.allclose(near, cubic, rtol=2e-2)


def test_default_finger_stick_slip_and_compensation(finger_loop):
    """The lead's closed-loop facts: uncompensated the default finger sticks and slips at
    2 mm/s (linearly unstable sliding), with 90 % compensation it slides."""
    off, on = finger_loop, finger_loop.replace(compensation_gain=0.9)
    assert tangential_poles(off).real.max() > 0 > tangential_poles(on).real.max()
    assert simulate_tangential(off, 3.0).stick_fraction > 0.1
    assert simulate_tangential(on, 3.0).stick_fraction == 0.0


def test_map_agrees_with_simulation(finger_loop):
    """Linear prediction against simulation on a 3 x 3 (K, g) grid: the local test matches
    every run from perturbed sliding; at g = 0.5 sliding is stable yet the run from rest
    sticks and slips (bistability, as in the mass-spring benchmark)."""
    k = finger_loop.stiffness
    result = tangential_map(finger_loop, [0.1 * k, k, 3 * k], "compensation_gain",
                            [0.0, 0.5, 0.9], horizon=2.0, n_samples=2001)
    assert result.linear_unstable[:, 0].all() and result.from_rest[:, 0].all()
    assert result.local_agreement == 1.0
    assert result.bistable[:, 1].all()
    assert 0.5 <= result.agreement < 1.0


@pytest.mark.parametrize("factor", [1.0, 3.0, 10.0])
def test_hunting_for_every_integral_gain(finger_loop, factor):
    """Armstrong & Amin 1996: with stiction and integral action the regulated tip hunts,
    although sliding linearises to stable poles (a stiff pad, sigma0 = 1e5 1/m)."""
    loop = finger_loop.replace(feedback="tip", sigma0=1e5, ki=factor * finger_loop.ki)
    assert tangential_poles(loop.replace(speed=0.01)).real.max() < 0
    cycle = hunting_cycle(simulate_setpoint(loop, 5e-3, 8.0, n_samples=16001))
    assert cycle.hunts
    assert 1e-4 < cycle.amplitude < 2e-3 and 0.02 < cycle.period < 2.0


def test_compliant_pad_absorbs_hunting(finger_loop):
    """The default pad (0.2 mm presliding) lets the integral converge on the bristle spring:
    no hunting, the final error within the presliding range mu_s / sigma0."""
    cycle = hunting_cycle(simulate_setpoint(finger_loop.replace(feedback="tip"), 5e-3, 8.0))
    assert not cycle.hunts
    assert abs(cycle.final_error) < finger_loop.friction.mu_s / finger_loop.friction.sigma0


def test_states_follow_the_gains(finger_loop):
    names = tangential_states(finger_loop.replace(compensation_gain=0.9, sensor_delay=1e-3))
    assert names[-2:] == ("delay", "compensation")
    assert "integral" not in tangential_states(finger_loop.replace(ki=0.0))


def test_bad_input_raises(finger_loop):
    with pytest.raises(ParameterError, match="stiffness"):
        finger_loop.replace(stiffness=-1.0)
    with pytest.raises(ParameterError, match="feedback"):
        finger_loop.replace(feedback="link")
    with pytest.raises(ParameterError, match="changes"):
        finger_loop.replace(gain=1.0)
    with pytest.raises(ParameterError, match="axis"):
        tangential_map(finger_loop, [1e3], "mass", [1.0])
    with pytest.raises(ParameterError, match="horizon"):
        simulate_tangential(finger_loop, 0.0)
    with pytest.raises(ParameterError, match="controller"):
        finger_tangential_loop(MODEL, controller={"gain": 1.0})
    assert isinstance(tangential_rhs(finger_loop), ca.Function)
