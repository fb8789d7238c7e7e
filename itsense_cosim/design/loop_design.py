"""The force loop as the controller really closes it: the composed closed loop linearised.

The SISO design model of :mod:`~itsense_cosim.design.linearize` (the continuous finger with an
ideal actuator damping, discretised with one period of delay) misses parts of the real loop:
the controller's damping acts through a filtered difference of the measured angles, the
position loop and the Jacobian coupling are closed around the force loop, the sensor has its
low-pass and its latency, and the constraint frame is low-passed. Gains designed on it can
diverge in the real loop. Here the model *is* the real loop: the Jacobian of the composed
period map ``loop.block.info["step"]`` (plant, sensor and controller, exact derivatives by
CasADi) at the pressed equilibrium.

The loop the force PI closes. The controller's normal-force law is (eqs. 1-2)
``tau_n = f_d J^T n + PI(J^T (f_d - f_n) n)``. About an equilibrium where ``f_n = f_d`` the
error torque is ``J^T n e`` with ``e = f_d - f_n``, so the PI's output is ``J^T n PI(e)``: a
change of ``f_d`` along ``J^T n`` (the integral state, two joint torques, is only ever fed
along ``J^T n`` and its other direction is uncontrollable). With the force PI switched off
(``force_kp = force_ki = force_kd = 0``) the law is ``tau_n = f_d J^T n``, so the response
of the sensed normal force to ``f_d`` is exactly the plant the PI closes: input ``u`` (N),
``tau += J^T n u``, output the normal force the PI reads (``controller_sensed_normal_force``,
through the sensor's filter and latency and the IT sensing). ``f_d`` enters nowhere else
with a derivative: the press-phase test compares it, and the PI error is multiplied by the
zero gains.

The equilibrium. The loop is run noise-free through approach and press into exploration,
the tangential speed is then set to 0 so that the exploring loop comes to rest, and it is
run until it settles. The force PI's integral torque ``force_ki * force_int`` is moved into
the position integral (both are joint torques ``ki * integral``), so the state stays an
equilibrium of the loop with the force PI off.

The model. Of the composed state (plant, the sensor's filter and delay line, controller),
the states the input cannot reach or the output cannot see in the Jacobian's sparsity are
dropped (the unread delay slots, the phase logic), then the modes at ``z = 1`` the input
cannot reach (the tangential target, the position integral across ``J^+ t``, the bristle's
neutral mode at rest, see :meth:`~itsense_cosim.design.ContactLinearization.design_model`)
and the balanced states of negligible Hankel singular value. The frequency response of the
result is checked against the unreduced Jacobian model (:mod:`~itsense_cosim.design.reduction`).

The position loop. The controller's position PID acts in joint space on
``delta_q = J^+ P (target - position)`` with a scalar gain per term (``kp I``, ...). For the
planar finger in contact, ``P`` leaves the tangent ``t`` (the exploration direction, axis x n)
and the out-of-plane ``z``, which ``J^+`` maps to zero, so about the equilibrium
``delta_q = phi e`` with ``phi = J^+ t`` (rad/m) and ``e`` the scalar error along ``t`` (m):
the PID's output is ``phi C(e)``, and the scalar loop along ``t`` is exactly what the scalar
gains see. :func:`position_operating_point` opens it: the position gains are set to 0, the
torque the position integral held (and whatever else the opened controller no longer
commands there) is supplied as a constant, and an input ``u`` is added to the controller's
torque as ``phi u`` by a stateless block composed between controller and plant. The output is
the position the PID reads, ``t . position`` of the controlled point at the measured
(actuator) angles, not the true contact point: the loop closes on what the controller
measures, and the joint springs' deflection and the bristle lie between the two. The force PI
stays closed at the scenario's gains (the position loop is closed around it).

At rest the tip sticks: it sits on the LuGre presliding bristle (a stiff spring), so the
plant linearised there is the stuck plant, the one the PID sees while sticking and whose
integral windup drives stick-slip hunting. While sliding the bristle saturates and the PID
sees a mass with friction damping instead; the loop has no equilibrium there. With friction
compensation on, the measured friction while sticking is the reaction to the applied force,
fed back positively with ``compensation_gain``: the stuck plant's low-frequency gain grows by
``1 / (1 - compensation_gain)`` (10), the worst case for the position loop; the design is
made on it and checked on the uncompensated one (``compensation=False``). The ``|v|`` of the
friction model is smoothed below 1 um/s (:data:`~itsense_cosim.plant.friction.SPEED_EPS`):
the linear model is the limit of slower motions, larger ones add presliding hysteresis.
"""

import math
from dataclasses import dataclass

import casadi as ca
import control
import numpy as np

from .._checks import finite_array
from ..cosim import compose
from ..errors import ParameterError, SimulationError
from ..scenarios.loop import build_loop
from ..scenarios.scenario import load_scenario
from ..scenarios.stepping import CHUNK_PERIODS
from .composed_loop import (
    INJECTED,
    controller_frame,
    injection_block,
    noise_free,
    parameter_index,
    port_offsets,
)
from .pidtune import pidtune
from .reduction import hsv_tolerance, reduced_model

__all__ = ["DESIGN_SCENARIO", "FORCE_PHASE_MARGIN", "FORCE_GAIN_MARGIN_DB", "FORCE_INPUT",
           "FORCE_OUTPUT", "POSITION_PHASE_MARGIN", "POSITION_GAIN_MARGIN_DB",
           "PressedEquilibrium", "design_loop", "step_at", "pressed_equilibrium",
           "force_loop_plant", "force_step_response", "PositionLoopPoint",
           "position_operating_point", "position_loop_plant", "position_step_response",
           "pidtune_fixed_filter"]

DESIGN_SCENARIO = "stick_slip_compensated"
"""The scenario whose loop the force PI is designed on. With friction compensation the
exploring finger stopped on the cylinder comes to an exact rest; without it the position
integral keeps the tip creeping (LuGre presliding drift) for seconds, and a creeping LuGre
contact is linearised on the other side of the ``|v|`` kink, not at rest."""
FORCE_PHASE_MARGIN = 87.0
"""Phase margin target (deg) of the force PI design (see design/pid_design.ipynb)."""
FORCE_GAIN_MARGIN_DB = 11.0
"""Gain margin floor (dB) of the force PI design (see design/pid_design.ipynb)."""

POSITION_PHASE_MARGIN = 75.0
"""Phase margin target (deg) of the position PIDF design (see design/pid_design.ipynb)."""
POSITION_GAIN_MARGIN_DB = 22.0
"""Gain margin floor (dB) of the position PIDF design: it sets how compliant the servo is
(see design/pid_design.ipynb)."""

FORCE_INPUT = "controller.normal_force"
"""The loop parameter the force loop's input perturbs (``f_d``, N)."""
FORCE_OUTPUT = "controller_sensed_normal_force"
"""The loop output the force PI reads (N)."""

_PI_GAINS = ("controller.force_kp", "controller.force_ki", "controller.force_kd")
_POSITION_GAINS = ("controller.position_kp", "controller.position_ki",
                   "controller.position_kd")


@dataclass(frozen=True)
class PressedEquilibrium:
    """The composed loop at rest pressing the object, with the force PI off.

    Attributes
    ----------
    x : numpy.ndarray
        The loop's state (``loop.block.states``).
    p : numpy.ndarray
        The loop's parameters with the force PI gains 0, the tangential speed 0 and the
        sensor's noise and quantisation 0.
    normal_force : float
        The sensed normal force there (N).
    residual : float
        ``max |step(x) - x|`` (in the states' units): how far from an exact equilibrium.
    explore_time : float
        Simulated time (s) at which the loop entered exploration.
    """

    x: np.ndarray
    p: np.ndarray
    normal_force: float
    residual: float
    explore_time: float


def design_loop(scenario: str = DESIGN_SCENARIO, overrides: dict | None = None):
    """The composed loop of a scenario with a noise-free sensor, for the design tools.

    The sensor keeps its filter and latency; the loop is ready for
    :func:`pressed_equilibrium` and :func:`force_loop_plant`.

    Parameters
    ----------
    scenario : str
        A built-in scenario's name or a scenario file's path.
    overrides : dict, optional
        Scenario overrides, ``--set`` keys to values (SI units).

    Returns
    -------
    itsense_cosim.scenarios.Loop
        The built loop.
    """
    return build_loop(load_scenario(scenario, {**(overrides or {}), "sensor.noise": False}))


def step_at(loop, x, p):
    """One noise-free period of ``loop`` from state ``x`` with parameters ``p``.

    Parameters
    ----------
    loop : itsense_cosim.scenarios.loop.Loop
        The built scenario loop.
    x, p : numpy.ndarray
        Its state and parameter vectors (SI units).

    Returns
    -------
    residual : float
        The largest change of a state over the period (in its unit).
    y : numpy.ndarray
        The loop's outputs at ``x`` (SI units, indexed as ``loop.columns`` say).
    """
    x_next, y = loop.block.info["step"](x, np.zeros(loop.block.inputs[0].size), p)
    y = np.asarray(y, dtype=float).ravel()
    return float(np.max(np.abs(np.asarray(x_next, dtype=float).ravel() - x))), y


def pressed_equilibrium(loop, settle: float = 4.0, max_time: float = 5.0,
                        tolerance: float = 1e-7) -> PressedEquilibrium:
    """The pressed equilibrium of a scenario's composed loop (see the module docstring).

    Parameters
    ----------
    loop : itsense_cosim.scenarios.Loop
        A built loop (:func:`~itsense_cosim.scenarios.build_loop`); its sensor's noise and
        quantisation are switched off here.
    settle : float
        Time (s) the loop is run at rest after entering exploration, > 0.
    max_time : float
        Longest time (s) allowed to reach exploration, > 0.
    tolerance : float
        Largest ``max |step(x) - x|`` accepted as an equilibrium.

    Returns
    -------
    PressedEquilibrium

    Raises
    ------
    SimulationError
        When the loop does not reach exploration within ``max_time``, or is not at rest
        within ``tolerance`` after ``settle``.
    """
    for name, value in (("settle", settle), ("max_time", max_time), ("tolerance", tolerance)):
        if not float(finite_array(name, value, ())) > 0:
            raise ParameterError(f"{name}: expected a value > 0, got {value!r}")
    block = loop.block
    p = noise_free(loop)
    noise = np.zeros((block.inputs[0].size, CHUNK_PERIODS))
    phase = port_offsets(block.outputs)["controller_phase"].start
    x, periods = np.array(loop.x0, dtype=float), 0
    while True:
        xs, ys = loop.advance(x, noise, p)
        if np.any(ys[phase] >= 2):
            j = int(np.argmax(ys[phase] >= 2))
            x, periods = xs[:, j], periods + j + 1
            break
        x, periods = xs[:, -1], periods + CHUNK_PERIODS
        if periods * loop.period > max_time:
            raise SimulationError("the loop did not reach exploration (press phase not "
                                  "finished)", time=periods * loop.period)
    explore_time = periods * loop.period
    p[parameter_index(loop, "controller.tangential_speed")] = 0.0
    for _ in range(max(1, math.ceil(settle / (CHUNK_PERIODS * loop.period)))):
        x = loop.advance(x, noise, p)[0][:, -1]
    if not np.all(np.isfinite(x)):
        raise SimulationError("the loop diverged while settling", time=explore_time + settle)

    states = port_offsets(block.states)
    k_pos = p[parameter_index(loop, "controller.position_ki")]
    if not k_pos > 0:
        raise ParameterError("loop: the position loop needs an integral gain > 0 to hold the "
                             "force integral's torque at the equilibrium")
    k_force = p[parameter_index(loop, "controller.force_ki")]
    force_int, pos_int = states["controller_force_int"], states["controller_pos_int"]
    x[pos_int] += k_force * x[force_int] / k_pos
    x[force_int] = 0.0
    x[states["controller_force_der"]] = 0.0
    for name in _PI_GAINS:
        p[parameter_index(loop, name)] = 0.0
    residual, y = step_at(loop, x, p)
    if residual > tolerance:
        raise SimulationError(f"the loop is not at rest after settling (max |step(x) - x| = "
                              f"{residual:.3g} > {tolerance:g}); settle longer",
                              time=explore_time + settle)
    f_n = float(y[port_offsets(block.outputs)[FORCE_OUTPUT].start])
    return PressedEquilibrium(x=x, p=p, normal_force=f_n, residual=residual,
                              explore_time=explore_time)


def _jacobians(loop, eq):
    block = loop.block
    x = ca.MX.sym("x", block.nx)
    u = ca.MX.sym("u")
    i = parameter_index(loop, FORCE_INPUT)
    p = ca.MX.sym("p", eq.p.size)
    p_u = ca.vertcat(p[:i], p[i] + u, p[i + 1:])
    x_next, y = block.info["step"](x, ca.DM.zeros(block.inputs[0].size), p_u)
    out = y[port_offsets(block.outputs)[FORCE_OUTPUT].start]
    fn = ca.Function("force_loop_jacobians", [x, u, p],
                     [ca.jacobian(x_next, x), ca.jacobian(x_next, u), ca.jacobian(out, x),
                      ca.jacobian(out, u)])
    return [np.asarray(m, dtype=float) for m in fn(eq.x, 0.0, eq.p)]


def force_loop_plant(loop, equilibrium: PressedEquilibrium | None = None,
                     hsv_tol: float = 1e-8) -> control.StateSpace:
    """The discrete plant the force PI closes, from the composed loop linearised.

    Parameters
    ----------
    loop : itsense_cosim.scenarios.Loop
        A built loop.
    equilibrium : PressedEquilibrium, optional
        Where to linearise; :func:`pressed_equilibrium` of ``loop`` if None.
    hsv_tol : float
        As for :func:`~itsense_cosim.design.reduction.reduced_model`.

    Returns
    -------
    control.StateSpace
        Discrete with ``dt`` the control period (s): input ``u_f`` (N), the PI's output as a
        change of ``f_d``, output ``f_n`` (N), the sensed normal force. Its frequency
        response is within 1e-5 (relative) of the unreduced Jacobian model up to Nyquist.
    """
    hsv_tol = hsv_tolerance(hsv_tol)
    eq = pressed_equilibrium(loop) if equilibrium is None else equilibrium
    return reduced_model(*_jacobians(loop, eq), loop.period, hsv_tol, ["u_f"], ["f_n"],
                    "force_loop")


def force_step_response(loop, step: float, duration: float,
                        equilibrium: PressedEquilibrium | None = None,
                        gains=None) -> np.ndarray:
    """The nonlinear loop's sensed normal force after a step of ``f_d``.

    The independent reference of :func:`force_loop_plant`: the composed loop itself,
    stepped from the equilibrium with ``f_d`` raised by ``step``, the force PI off (the
    plant) or at ``gains`` (the closed loop; the equilibrium is one for any gains, its
    force error being zero).

    Parameters
    ----------
    loop : itsense_cosim.scenarios.Loop
        A built loop of a planar finger.
    step : float
        Step of the desired normal force (N), non-zero.
    duration : float
        Simulated time (s), > 0.
    equilibrium : PressedEquilibrium, optional
        :func:`pressed_equilibrium` of ``loop`` if None.
    gains : PIDGains, optional
        Force PID gains (``kp`` 1, ``ki`` 1/s, ``kd`` s) to close the loop with; None for
        the PI off.

    Returns
    -------
    numpy.ndarray
        The change of the sensed normal force (N) at the start of each control period,
        ``round(duration / period)`` values, the first at the step.
    """
    step = _step_and_duration(step, duration, "a non-zero force step (N)")
    eq = pressed_equilibrium(loop) if equilibrium is None else equilibrium
    p = eq.p.copy()
    p[parameter_index(loop, FORCE_INPUT)] += step
    if gains is not None:
        for name, value in zip(_PI_GAINS, (gains.kp, gains.ki, gains.kd), strict=True):
            p[parameter_index(loop, name)] = value
    noise = np.zeros((loop.block.inputs[0].size, CHUNK_PERIODS))
    row = port_offsets(loop.block.outputs)[FORCE_OUTPUT].start
    n = int(round(duration / loop.period))
    out, x = [], eq.x
    while sum(len(o) for o in out) < n:
        xs, ys = loop.advance(x, noise, p)
        out.append(ys[row])
        x = xs[:, -1]
    return np.concatenate(out)[:n] - eq.normal_force


@dataclass(frozen=True)
class PositionLoopPoint:
    """Where and how the position loop is opened (see :func:`position_operating_point`).

    Attributes
    ----------
    x, p : numpy.ndarray
        State and parameters of the composed loop at the pressed equilibrium; in ``p`` the
        position PID's gains are 0, the force PI's are the scenario's.
    hold : numpy.ndarray
        Joint torques (N m) the position integral held there, supplied as a constant.
    tangent : numpy.ndarray
        The exploration direction ``t`` (axis x n, unit, base frame).
    phi : numpy.ndarray
        ``J^+ t`` (rad/m): the joint direction of the PID's input ``delta_q`` for an error
        along ``t``, and the direction its output is injected in.
    step : casadi.Function
        ``(x, noise, u, p) -> (x_next, y)``: the composed loop with ``phi u`` added to the
        controller's torque.
    position : float
        The measured position along ``t`` there (m).
    compensation : bool
        Whether the friction compensation stays in the loop.
    residual : float
        ``max |step(x) - x|`` at ``u = 0``.
    """

    x: np.ndarray
    p: np.ndarray
    hold: np.ndarray
    tangent: np.ndarray
    phi: np.ndarray
    step: ca.Function
    position: float
    compensation: bool
    residual: float


def _measured_position(loop, tangent, y, x_next):
    """``t . position``: the controlled point the PID reads.

    That is the contact point the controller holds (``last_point``, updated in the period)
    at the measured actuator angles.
    """
    outputs, states = port_offsets(loop.block.outputs), port_offsets(loop.block.states)
    position, _ = loop.model.point_jacobian(y[outputs["plant_theta"]],
                                            x_next[states["controller_last_point"]],
                                            ca.DM(loop.p_plant))
    return ca.dot(ca.DM(tangent), position)


def position_operating_point(loop, equilibrium: PressedEquilibrium | None = None,
                             compensation: bool = True,
                             tolerance: float = 1e-7) -> PositionLoopPoint:
    """The pressed equilibrium with the position PID taken out (see :func:`position_loop_plant`).

    Parameters
    ----------
    loop : itsense_cosim.scenarios.Loop
        A built loop of a planar finger.
    equilibrium : PressedEquilibrium, optional
        :func:`pressed_equilibrium` of ``loop`` if None.
    compensation : bool
        Keep the friction compensation in the loop (as ``loop``'s scenario sets it); False
        opens it too, its torque at the equilibrium held as a constant.
    tolerance : float
        Largest ``max |step(x) - x|`` accepted.

    Returns
    -------
    PositionLoopPoint
    """
    eq = pressed_equilibrium(loop) if equilibrium is None else equilibrium
    plant, sensor, ctrl = loop.blocks
    states = port_offsets(loop.block.states)
    p = eq.p.copy()
    for name in _PI_GAINS:
        p[parameter_index(loop, name)] = loop.p[parameter_index(loop, name)]
    k_pos = p[parameter_index(loop, "controller.position_ki")]
    if np.abs(k_pos * eq.x[states["controller_pos_int"]]).max() >= p[
            parameter_index(loop, "controller.integral_limit")]:
        raise SimulationError("the position integral is clamped at the equilibrium: the "
                              "loop is not linear there", time=eq.explore_time)
    for name in _POSITION_GAINS:
        p[parameter_index(loop, name)] = 0.0
    if not compensation:
        p[parameter_index(loop, "controller.friction_compensation")] = 0.0
    # What the opened loop no longer commands at the equilibrium (the position integral's
    # torque, the compensation's if opened, the force PI's on its 1e-5 N residual error).
    tau = port_offsets(loop.block.outputs)["controller_tau"]
    hold = step_at(loop, eq.x, eq.p)[1][tau] - step_at(loop, eq.x, p)[1][tau]
    tangent, phi, _ = controller_frame(loop, eq.x, p)
    # The controller remembers its own command (for the reported contact's deflection), now
    # short of the held torque.
    x = eq.x.copy()
    x[states["controller_tau_prev"]] -= hold
    # The PID's output u (N m^2/rad) enters along phi.
    injection = injection_block(hold, phi[:, None], "N m2/rad")
    composed = compose("position_design", (plant, sensor, ctrl, injection), INJECTED,
                       external=["sensor.noise", "injection.u"])
    step = composed.info["step"]
    x_next, y = (np.asarray(v, dtype=float).ravel()
                 for v in step(x, np.zeros(loop.block.inputs[0].size), 0.0, p))
    residual = float(np.max(np.abs(x_next - x)))
    if residual > tolerance:
        raise SimulationError(f"the loop with the position PID taken out is not at rest "
                              f"(max |step(x) - x| = {residual:.3g} > {tolerance:g})",
                              time=eq.explore_time)
    position = float(_measured_position(loop, tangent, y, x_next))
    return PositionLoopPoint(x=x, p=p, hold=hold, tangent=tangent, phi=phi, step=step,
                             position=position, compensation=compensation, residual=residual)


def position_loop_plant(loop, point: PositionLoopPoint | None = None,
                        hsv_tol: float = 1e-9) -> control.StateSpace:
    """The discrete plant the position PID closes along the exploration direction.

    Parameters
    ----------
    loop : itsense_cosim.scenarios.Loop
        A built loop of a planar finger.
    point : PositionLoopPoint, optional
        :func:`position_operating_point` of ``loop`` (compensation as its scenario sets it)
        if None.
    hsv_tol : float
        As for :func:`~itsense_cosim.design.reduction.reduced_model`.

    Returns
    -------
    control.StateSpace
        Discrete with ``dt`` the control period (s): input ``u`` (N m^2/rad), the PID's
        output, added to the torque as ``phi u``; output ``y`` (m), the measured position
        along ``t``. A PID ``C`` (gains in the controller's units, N m/rad ...) closes it
        as ``u = C (r - y)`` for a target displaced by ``r`` along ``t``.
    """
    hsv_tol = hsv_tolerance(hsv_tol)
    pt = position_operating_point(loop) if point is None else point
    x = ca.MX.sym("x", loop.block.nx)
    u = ca.MX.sym("u")
    x_next, y = pt.step(x, ca.DM.zeros(loop.block.inputs[0].size), u, ca.DM(pt.p))
    out = _measured_position(loop, pt.tangent, y, x_next)
    fn = ca.Function("position_loop_jacobians", [x, u],
                     [ca.jacobian(x_next, x), ca.jacobian(x_next, u), ca.jacobian(out, x),
                      ca.jacobian(out, u)])
    a, b, c, d = (np.asarray(m, dtype=float) for m in fn(pt.x, 0.0))
    return reduced_model(a, b, c, d, loop.period, hsv_tol, ["u"], ["y"], "position_loop")


def _tangential_positions(loop, tangent, xs, ys):
    """``t . position`` the controller measured in each period of a run.

    ``xs`` holds the states after each period as columns, ``ys`` the outputs at its start.
    """
    outputs, states = port_offsets(loop.block.outputs), port_offsets(loop.block.states)
    kinematics = loop.model.point_jacobian.map(xs.shape[1])
    position, _ = kinematics(ys[outputs["plant_theta"]], xs[states["controller_last_point"]],
                             loop.p_plant)
    return tangent @ np.asarray(position, dtype=float)


def position_step_response(loop, step: float, duration: float,
                           point: PositionLoopPoint | None = None, gains=None) -> np.ndarray:
    """The nonlinear loop's measured tangential position after a step.

    This is the independent reference of :func:`position_loop_plant`.

    Parameters
    ----------
    loop : itsense_cosim.scenarios.Loop
        A built loop of a planar finger.
    step : float
        Without ``gains``: a step of the injected ``u`` (N m^2/rad) into the opened loop
        (``point.step``). With ``gains``: a step of the target along ``t`` (m) in the real
        loop (the scenario's controller, position PID at ``gains``, its integral starting
        at the held torque). Non-zero.
    duration : float
        Simulated time (s), > 0.
    point : PositionLoopPoint, optional
        :func:`position_operating_point` of ``loop`` if None.
    gains : PIDGains, optional
        Position PID gains in the controller's units (``kp`` N m/rad, ``ki`` N m/(rad s),
        ``kd`` N m s/rad); ``tf`` must be the loop's ``position_tf`` when ``kd`` is not 0,
        ``ki`` must be > 0 (the integral holds the torque).

    Returns
    -------
    numpy.ndarray
        The change of ``t . position`` (m) in each control period,
        ``round(duration / period)`` values, the first at the step.
    """
    step = _step_and_duration(step, duration, "a non-zero step")
    pt = position_operating_point(loop) if point is None else point
    n = int(round(duration / loop.period))
    noise = np.zeros((loop.block.inputs[0].size, n))
    if gains is None:
        run = pt.step.mapaccum("opened_position_loop", n, ["x"], ["x_next"])
        xs, ys = (np.asarray(v, dtype=float) for v in run(pt.x, noise, step, pt.p))
        return _tangential_positions(loop, pt.tangent, xs, ys) - pt.position
    p, x = pt.p.copy(), pt.x.copy()
    tf = p[parameter_index(loop, "controller.position_tf")]
    if gains.kd != 0 and not math.isclose(gains.tf, tf):
        raise ParameterError(f"gains: expected tf = position_tf = {tf:g} s with kd != 0, got "
                             f"{gains.tf!r}")
    if not gains.ki > 0:
        raise ParameterError(f"gains: expected ki > 0, got {gains.ki!r}")
    for name, value in zip(_POSITION_GAINS, (gains.kp, gains.ki, gains.kd), strict=True):
        p[parameter_index(loop, name)] = value
    states = port_offsets(loop.block.states)
    x[states["controller_pos_int"]] = pt.hold / gains.ki
    x[states["controller_tau_prev"]] += pt.hold
    x[states["controller_target"]] += step * pt.tangent
    zeros = np.zeros((loop.block.inputs[0].size, CHUNK_PERIODS))
    out = []
    while sum(o.size for o in out) < n:
        xs, ys = loop.advance(x, zeros, p)
        out.append(_tangential_positions(loop, pt.tangent, xs, ys))
        x = xs[:, -1]
    return np.concatenate(out)[:n] - pt.position


def pidtune_fixed_filter(plant, tf: float, phase_margin: float, min_gain_margin_db: float,
                         max_iterations: int = 50):
    """:func:`~itsense_cosim.design.pidtune` ``"PIDF"`` with the derivative filter fixed.

    The controller's ``position_tf`` fixes the filter, since it also filters the rates of
    the joint damping and so is not the design's to choose. pidtune puts the filter at
    ``Tf = 1 / (filter_ratio wc)``; the ratio is iterated, ``filter_ratio = 1 / (tf wc)``,
    until the chosen crossover ``wc`` stops moving (relative change below 1e-9).

    Parameters
    ----------
    plant : control.StateSpace or control.TransferFunction
        The SISO plant, as for :func:`~itsense_cosim.design.pidtune`.
    tf : float
        The fixed derivative filter time constant (s), > 0.
    phase_margin : float
        Target phase margin (deg).
    min_gain_margin_db : float
        Smallest gain margin (dB) accepted.
    max_iterations : int
        Most designs tried before the iteration counts as not settling.

    Returns
    -------
    controller, info
        As :func:`~itsense_cosim.design.pidtune`, with ``info.tf`` equal to ``tf``.

    Raises
    ------
    ParameterError
        For ``tf <= 0``, or when the iteration does not settle in ``max_iterations``.
    """
    tf = float(finite_array("tf", tf, ()))
    if not tf > 0:
        raise ParameterError(f"tf: expected a filter time constant > 0 s, got {tf!r}")
    ratio = 10.0
    for _ in range(max_iterations):
        controller, info = pidtune(plant, "PIDF", phase_margin=phase_margin,
                                   min_gain_margin_db=min_gain_margin_db, filter_ratio=ratio)
        if math.isclose(info.tf, tf, rel_tol=1e-9):
            return controller, info
        ratio = 1.0 / (tf * info.crossover)
    raise ParameterError(f"tf: the filter ratio did not settle at Tf = {tf:g} s in "
                         f"{max_iterations} designs")


def _step_and_duration(step, duration, expected: str) -> float:
    """``step`` as a float, checked with ``duration`` (s): ParameterError naming either."""
    step = float(finite_array("step", step, ()))
    if step == 0:
        raise ParameterError(f"step: expected {expected}, got 0")
    if not float(finite_array("duration", duration, ())) > 0:
        raise ParameterError(f"duration: expected a time > 0 s, got {duration!r}")
    return step
