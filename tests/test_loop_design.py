"""The force loop linearised from the composed closed loop, and the design of the
controller's force PI on it (design/pid_design.ipynb)."""

import math

import control
import numpy as np
import pytest

from itsense_cosim.design import PIDGains, pidtune
from itsense_cosim.design.loop_design import (
    DESIGN_SCENARIO,
    FORCE_GAIN_MARGIN_DB,
    FORCE_PHASE_MARGIN,
    POSITION_GAIN_MARGIN_DB,
    POSITION_PHASE_MARGIN,
    design_loop,
    force_loop_plant,
    force_step_response,
    pidtune_fixed_filter,
    position_loop_plant,
    position_operating_point,
    position_step_response,
    pressed_equilibrium,
)
from itsense_cosim.design.robust import NOMINAL, NOMINAL_DESIGN_OVERRIDES
from itsense_cosim.errors import ParameterError

STEP = 0.01  # N: 1 % of f_d, small enough to stay linear
PERIODS = 300
# Position steps small enough that the tip moves slower than the 1 um/s below which the
# friction model's |v| is smooth (faster, presliding hysteresis adds a few per cent).
U_STEP = 1e-5  # N m^2/rad: the PID's output, about 1.5 um (compensated) of tip motion
TARGET_STEP = 1e-5  # m
GAIN_TOL = 0.005  # relative: the last of 3 significant digits, the coupled loops' fixed point


@pytest.fixture(scope="module")
def design():
    loop = design_loop(DESIGN_SCENARIO, NOMINAL_DESIGN_OVERRIDES)
    eq = pressed_equilibrium(loop)
    plant = force_loop_plant(loop, eq)
    _, info = pidtune(plant, "PI", phase_margin=FORCE_PHASE_MARGIN,
                      min_gain_margin_db=FORCE_GAIN_MARGIN_DB)
    return loop, eq, plant, info


@pytest.fixture(scope="module")
def position(design):
    loop, eq, _, _ = design
    points = {c: position_operating_point(loop, eq, compensation=c) for c in (True, False)}
    plants = {c: position_loop_plant(loop, points[c]) for c in (True, False)}
    _, info = pidtune_fixed_filter(plants[True], NOMINAL["position_tf"], POSITION_PHASE_MARGIN,
                                   POSITION_GAIN_MARGIN_DB)
    return loop, points, plants, info


def _linear_step(system, step=STEP, periods=PERIODS):
    return control.step_response(system * step, T=np.arange(periods) * system.dt).outputs


def _margins(c, plant, dt):
    """Smallest phase margin (deg) and gain margin (dB) of ``c plant`` read from the
    state-space frequency response on a dense grid up to Nyquist."""
    w = np.geomspace(0.1, math.pi / dt, 20000)
    z = np.exp(1j * w * dt)
    loop_fr = np.ravel(c(z)) * np.ravel(plant(z))
    crossing = np.flatnonzero(np.diff(np.sign(np.abs(loop_fr) - 1)))
    pm = 180 + np.degrees(np.angle(loop_fr[crossing]))
    phase = np.unwrap(np.angle(loop_fr))
    w180 = np.flatnonzero(np.diff(np.floor((phase + np.pi) / (2 * np.pi))))
    return pm.min(), (-20 * np.log10(np.abs(loop_fr[w180]))).min()


def test_equilibrium_is_pressing_at_rest(design):
    """The loop with the PI off stays where it is: one period moves no state by more than
    the tolerance, and the sensed force is the desired 1 N."""
    _, eq, _, _ = design
    assert eq.residual < 1e-7
    assert eq.normal_force == pytest.approx(1.0, abs=1e-5)


def test_plant_matches_the_nonlinear_loop(design):
    """Independent reference: the composed nonlinear loop itself (RK4 plant, sensor, IT
    sensing, controller) stepped with f_d + 10 mN from the equilibrium, force PI off. The
    linear model's step response is within 2 % of its peak at every period."""
    loop, eq, plant, _ = design
    assert plant.dt == loop.period and plant.nstates <= 20
    nonlinear = force_step_response(loop, STEP, PERIODS * loop.period, eq)
    linear = _linear_step(plant)
    assert np.max(np.abs(nonlinear - linear)) <= 0.02 * np.max(np.abs(linear))


def test_closed_loop_matches_the_nonlinear_loop(design):
    """The designed PI closed around the linear plant against the nonlinear loop with the
    same PI: the step responses agree within 2 % and both settle at the step (integral
    action). A step of f_d enters both the feed-forward and the PI's error, so the linear
    closed loop is G (1 + C) / (1 + C G)."""
    loop, eq, plant, info = design
    gains = PIDGains(info.kp, info.ki, 0.0)
    c = control.ss(gains.transfer_function(loop.period))
    closed = control.feedback(plant, c) * (1 + c)
    nonlinear = force_step_response(loop, STEP, PERIODS * loop.period, eq, gains)
    linear = _linear_step(closed)
    assert np.max(np.abs(nonlinear - linear)) <= 0.02 * STEP
    assert nonlinear[-1] == pytest.approx(STEP, rel=0.02)


def test_design_meets_its_margins(design):
    """pidtune's report against margins read here from the state-space frequency response
    on a dense grid up to Nyquist (no transfer-function polynomials) and the closed-loop
    eigenvalues."""
    loop, _, plant, info = design
    assert info.meets_spec and info.stable
    c = PIDGains(info.kp, info.ki, 0.0).transfer_function(loop.period)
    pm, gm_db = _margins(c, plant, loop.period)
    assert pm >= FORCE_PHASE_MARGIN - 0.5
    assert gm_db >= FORCE_GAIN_MARGIN_DB - 0.1
    closed = control.feedback(control.ss(c) * plant, 1)
    assert np.abs(np.linalg.eigvals(closed.A)).max() < 1


def test_the_siso_design_is_unstable_on_the_real_loop(design):
    """The gains of the continuous SISO model (linearize_contact's normal loop, kp 0.71,
    ki 245 1/s at 60 deg) make the linearised real loop unstable: the run diverged."""
    loop, _, plant, _ = design
    c = control.ss(PIDGains(0.71, 245.0, 0.0).transfer_function(loop.period))
    assert np.abs(np.linalg.eigvals(control.feedback(c * plant, 1).A)).max() > 1


def _assert_traceable(designed):
    """Each loop's plant holds the other loop's gains, so the designed pair is a fixed point
    of designing both; recorded to 3 significant digits (design.robust.NOMINAL), the design
    on the loop with the recorded gains reproduces them within GAIN_TOL. The controller's
    defaults are the robust retune of this nominal design (test_robust)."""
    for name, value in designed:
        assert NOMINAL[name] == pytest.approx(value, rel=GAIN_TOL), (name, value)


def test_designed_gains_are_the_nominal_design(design):
    """The traceability check of the force PI (see _assert_traceable)."""
    _, _, _, info = design
    _assert_traceable((("force_kp", info.kp), ("force_ki", info.ki)))


def test_bad_arguments_name_themselves(design):
    loop, eq, _, _ = design
    with pytest.raises(ParameterError, match="settle"):
        pressed_equilibrium(loop, settle=0.0)
    with pytest.raises(ParameterError, match="hsv_tol"):
        force_loop_plant(loop, eq, hsv_tol=2.0)
    with pytest.raises(ParameterError, match="step"):
        force_step_response(loop, 0.0, 0.1, eq)


def test_position_point_is_at_rest_and_compensation_multiplies_the_gain(position):
    """The opened loop stays where it is, and an analytic check of the stuck plant: with
    compensation the measured friction (the reaction to the applied force while sticking)
    is fed back with gain g = 0.9, so the low-frequency gain is 1 / (1 - g) = 10 times the
    uncompensated one (within 1 %)."""
    loop, points, plants, _ = position
    for point in points.values():
        assert point.residual < 1e-7
        assert np.linalg.norm(point.tangent) == pytest.approx(1.0)
    assert plants[True].dt == loop.period and plants[True].nstates <= 20
    ratio = control.dcgain(plants[True]) / control.dcgain(plants[False])
    assert ratio == pytest.approx(1 / (1 - 0.9), rel=0.01)


@pytest.mark.parametrize("compensation", [True, False])
def test_position_plant_matches_the_nonlinear_loop(position, compensation):
    """Independent reference: the composed nonlinear loop with the position PID taken out,
    ``phi u`` added to the torque, stepped by u = 1e-5 N m^2/rad: the linear model's step
    response is within 1 % of its peak at every period."""
    loop, points, plants, _ = position
    nonlinear = position_step_response(loop, U_STEP, PERIODS * loop.period,
                                       points[compensation])
    linear = _linear_step(plants[compensation], U_STEP)
    assert np.max(np.abs(nonlinear - linear)) <= 0.01 * np.max(np.abs(linear))


@pytest.mark.parametrize("compensation", [True, False])
def test_position_closed_loop_matches_the_nonlinear_loop(position, compensation):
    """The designed PIDF closed around the linear plant, C G / (1 + C G), against the real
    loop (the scenario's controller with these gains) after a 10 um step of the target
    along t: within 1 % of the step over 1 s; with compensation the step is reached."""
    loop, points, plants, info = position
    c = control.ss(info.gains.transfer_function(loop.period))
    closed = control.feedback(c * plants[compensation], 1)
    nonlinear = position_step_response(loop, TARGET_STEP, 1.0, points[compensation],
                                       info.gains)
    linear = _linear_step(closed, TARGET_STEP, 1000)
    assert np.max(np.abs(nonlinear - linear)) <= 0.01 * TARGET_STEP
    if compensation:
        assert nonlinear[-1] == pytest.approx(TARGET_STEP, rel=0.02)


def test_position_design_meets_its_margins(position):
    """pidtune's report against margins read from the dense frequency response, on the
    compensated stuck plant it was designed on; on the uncompensated one (10x lower gain)
    the same gains are stable with a phase margin above the target and at most 3 dB less
    gain margin. The filter is the nominal design's position_tf."""
    loop, _, plants, info = position
    assert info.meets_spec and info.stable
    assert info.tf == pytest.approx(NOMINAL["position_tf"], rel=1e-9)
    c = info.gains.transfer_function(loop.period)
    pm, gm = _margins(c, plants[True], loop.period)
    assert pm >= POSITION_PHASE_MARGIN - 0.5 and gm >= POSITION_GAIN_MARGIN_DB - 0.1
    pm, gm = _margins(c, plants[False], loop.period)
    assert pm >= POSITION_PHASE_MARGIN and gm >= POSITION_GAIN_MARGIN_DB - 3
    for plant in plants.values():
        closed = control.feedback(control.ss(c) * plant, 1)
        assert np.abs(np.linalg.eigvals(closed.A)).max() < 1


def test_designed_position_gains_are_the_nominal_design(position):
    """The traceability check of the position PIDF (see _assert_traceable)."""
    _, _, _, info = position
    _assert_traceable((("position_kp", info.kp), ("position_ki", info.ki),
                       ("position_kd", info.kd), ("position_tf", info.tf)))


def test_position_bad_arguments_name_themselves(position):
    loop, points, plants, info = position
    with pytest.raises(ParameterError, match="tf"):
        pidtune_fixed_filter(plants[True], 0.0, 60.0, 6.0)
    with pytest.raises(ParameterError, match="step"):
        position_step_response(loop, 0.0, 0.1, points[True])
    with pytest.raises(ParameterError, match="gains"):
        position_step_response(loop, 1e-5, 0.1, points[True], PIDGains(1.0, 0.0, 0.0))
    with pytest.raises(ParameterError, match="hsv_tol"):
        position_loop_plant(loop, points[True], hsv_tol=0.0)
