"""The finger's tangential loop reduced to one degree of freedom: sliding, stick-slip, hunting.

Reduced model. Along the contact tangent the finger is an actuator of inertia ``B`` (kg)
driving, through a spring ``K`` (N/m) with damper ``c`` (N s/m), a tip of mass ``m`` (kg)
that rubs on the object with LuGre friction under the normal force ``fn``
(:func:`~itsense_cosim.plant.friction.lugre`). :func:`finger_tangential_loop` reflects the
planar finger to the tip along the mode ``phi = J^+ t`` (rad/m), the joint motion that moves
the contact point along ``t`` with no normal motion (the normal loop holds it): each joint-space
matrix ``X`` becomes ``phi^T X phi`` (link mass matrix, joint stiffness and damping, rotor
inertias), and each controller gain on ``delta_q = J^+ delta`` is multiplied by ``|phi|^2``.

Controller (the hybrid controller's position loop, continuous in time): a PID on the error
``r - x_a`` of the actuator position (collocated, as the hybrid controller runs on the
actuator angles) or, with ``feedback="tip"``, on the tip position, tracking the ramp
``r = V t``; its derivative and the injected damping ``-D x_a'`` act on rates filtered by
``tf``, the motor drivers' damping ``-D_a x_a'`` (part of the plant) on the unfiltered
rate. Optionally the measured friction ``F`` is fed back at the actuator with gain ``g``,
through a sensor delay (first-order Pade) and a first-order low-pass of time constant
``tf_c``, as the hybrid controller's eq. 5 compensation does.

Error coordinates. Positions are measured from the ramp and rates from ``V``, so steady
sliding, ``x_a' = x' = V`` with the bristle at its sliding deflection, is an equilibrium
(:func:`sliding_equilibrium`) and its local stability is the sign of the largest real part
of the Jacobian's eigenvalues (:func:`tangential_poles`). As for the mass-spring benchmark
(:mod:`~itsense_cosim.design.stick_slip`) the local test is not the global one: from rest the
tip first sticks; :func:`simulate_tangential` and :func:`tangential_map` check by
simulation.

Why compensation can destabilise sliding. Fed back positively with gain ``g``, the measured
friction ``F = fn (sigma0 z + sigma1 z' + sigma2 v)`` cancels a fraction ``g`` of its mean
(the Stribeck slope that drives stick-slip) but also of its own damping, the bristle term
``sigma1 z'`` and the viscous ``sigma2 v``, which are what damps the tip-spring mode while
sliding. The low-pass ``tf_c`` keeps the mean and drops the damping's cancellation above
``1 / tf_c``.

Hunting. With ``V = 0`` and a set-point offset, a PID on the position of a body with
stiction (``mu_s > mu_c``) hunts: the integral winds up while the body sticks, breaks it away
at ``Fs``, the body slides past the set-point against the lower ``Fc`` and sticks again
(Armstrong & Amin, Automatica 32(5), 1996). The collocated loop hunts too when the link is
stiff, since the actuator cannot reach its set-point while the tip sticks ``e`` away unless
``K |e| < Fs``. LuGre's presliding changes the picture: while the tip sticks it rests on the
bristle spring ``sigma0 fn`` (and damper ``sigma1 fn``), a stable linear system on which the
integral can finish its work if the stuck error is within reach; with the compliant finger
pad (``sigma0`` = 4500 1/m, 0.2 mm of presliding) no hunting was seen, with a stiff one
(``sigma0`` >= 2e4 1/m) it was. :func:`simulate_setpoint` and :func:`hunting_cycle` measure
the cycle.
"""

import dataclasses
import functools
import math
from dataclasses import dataclass

import casadi as ca
import control
import numpy as np

from .._checks import finite_array
from ..errors import ParameterError, SimulationError
from ..plant.finger import NOMINAL_Q, FingerModel, build_finger
from ..plant.friction import FRICTION_MODELS, SPEED_EPS, FrictionCoefficients, lugre
from .linearize import contact_operating_point

__all__ = ["FEEDBACKS", "TangentialLoop", "finger_tangential_loop", "tangential_states",
           "tangential_rhs", "sliding_equilibrium", "tangential_poles", "TangentialRun",
           "simulate_tangential", "simulate_setpoint", "HuntingCycle", "hunting_cycle",
           "TangentialMap", "tangential_map", "position_plant"]

FEEDBACKS = ("actuator", "tip")

_STICK_FRACTION = 0.1
"""The tip sticks while its speed is below this fraction of V (as in stick_slip)."""

_MAP_AXES = ("compensation_gain", "compensation_filter", "sensor_delay", "ki", "speed")


@dataclass(frozen=True)
class TangentialLoop:
    """Parameters of the reduced tangential loop (see the module docstring).

    Attributes
    ----------
    actuator_mass : float
        Actuator inertia reflected to the tip ``B`` (kg), > 0.
    stiffness : float
        Link stiffness reflected to the tip ``K`` (N/m), > 0.
    spring_damping : float
        Damper parallel to the spring ``c`` (N s/m), >= 0.
    tip_mass : float
        Link inertia reflected to the tip ``m`` (kg), > 0.
    normal_force : float
        Normal force ``fn`` (N), > 0.
    friction : FrictionCoefficients
        Friction per unit normal force (floats).
    kp, ki, kd : float
        PID gains on the position error: N/m, N/(m s), N s/m (>= 0).
    tf : float
        Filter time constant (s) of the rates used by the derivative and the damping, >= 0.
    damping : float
        Damping injected from the actuator rate ``D`` (N s/m), >= 0.
    speed : float
        Ramp speed ``V`` (m/s), >= 0; 0 for set-point regulation.
    driver_damping : float
        Damping of the motor drivers ``D_a`` (N s/m), >= 0, on the unfiltered actuator rate.
    compensation_gain : float
        Gain ``g`` (1) of the measured-friction compensation, >= 0; 0 switches it off.
    compensation_filter : float
        Time constant ``tf_c`` (s) of its low-pass, >= 0 (0: unfiltered).
    sensor_delay : float
        Delay (s) of the friction measurement (first-order Pade), >= 0.
    feedback : {"actuator", "tip"}
        Which position the PID measures.
    friction_model : {"elastoplastic", "lugre"}
        The friction model, as for :func:`~itsense_cosim.plant.friction.lugre`.
    """

    actuator_mass: float
    stiffness: float
    spring_damping: float
    tip_mass: float
    normal_force: float
    friction: FrictionCoefficients
    kp: float
    ki: float
    kd: float
    tf: float
    damping: float
    speed: float
    driver_damping: float = 0.0
    compensation_gain: float = 0.0
    compensation_filter: float = 0.0
    sensor_delay: float = 0.0
    feedback: str = "actuator"
    friction_model: str = "elastoplastic"

    def __post_init__(self):
        positive = ("actuator_mass", "stiffness", "tip_mass", "normal_force")
        for f in dataclasses.fields(self):
            if f.name in ("friction", "feedback", "friction_model"):
                continue
            v = float(finite_array(f.name, getattr(self, f.name), ()))
            if v < 0 or (v == 0 and f.name in positive):
                bound = "> 0" if f.name in positive else ">= 0"
                raise ParameterError(f"{f.name}: expected a value {bound}, got {v!r}")
            object.__setattr__(self, f.name, v)
        if not isinstance(self.friction, FrictionCoefficients):
            raise ParameterError(f"friction: expected FrictionCoefficients, got "
                                 f"{type(self.friction).__name__}")
        c = FrictionCoefficients(*(float(finite_array(f"friction.{n}", v, ())) if
                                   n != "v_d" else float(v)
                                   for n, v in self.friction._asdict().items()))
        if not 0 < c.mu_c <= c.mu_s:
            raise ParameterError(f"friction: expected 0 < mu_c <= mu_s, got mu_c={c.mu_c!r}, "
                                 f"mu_s={c.mu_s!r}")
        object.__setattr__(self, "friction", c)
        if self.feedback not in FEEDBACKS:
            raise ParameterError(f"feedback: expected one of {FEEDBACKS}, got "
                                 f"{self.feedback!r}")
        if self.friction_model not in FRICTION_MODELS:
            raise ParameterError(f"friction_model: expected one of {FRICTION_MODELS}, got "
                                 f"{self.friction_model!r}")

    def replace(self, **changes) -> "TangentialLoop":
        """A copy with ``changes`` (validated); friction coefficients as ``mu_s=...`` etc."""
        fric = {k: changes.pop(k) for k in list(changes) if k in FrictionCoefficients._fields}
        if fric:
            changes["friction"] = self.friction._replace(**fric)
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ParameterError(f"changes: not TangentialLoop fields: {sorted(unknown)}")
        return dataclasses.replace(self, **changes)

    @property
    def mode_frequency(self) -> float:
        """Frequency (Hz) of the tip on the spring with the actuator held, ``sqrt(K/m)``."""
        return math.sqrt(self.stiffness / self.tip_mass) / (2 * math.pi)

    def sliding_friction(self) -> float:
        """Steady sliding friction ``fn (g(V) + sigma2 V)`` (N)."""
        c, v = self.friction, self.speed
        speed = math.hypot(v, SPEED_EPS)
        g = c.mu_c + (c.mu_s - c.mu_c) * math.exp(-((speed / c.v_s) ** 2))
        return self.normal_force * (g + c.sigma2 * v)


def finger_tangential_loop(model: FingerModel | None = None, normal_force: float = 1.0,
                           speed: float = 0.002, q_guess=NOMINAL_Q, p=None,
                           controller: dict | None = None, **changes) -> TangentialLoop:
    """Reflect the planar finger and the hybrid controller's position loop to the tip.

    Parameters
    ----------
    model : FingerModel, optional
        A planar finger; :func:`~itsense_cosim.plant.finger.build_finger` by default.
    normal_force : float
        Normal force ``f_d`` (N) of the operating point.
    speed : float
        Exploration speed ``V`` (m/s).
    q_guess : array_like
        Posture (rad) near the contact (see
        :func:`~itsense_cosim.design.linearize.contact_operating_point`).
    p : array_like, optional
        Plant parameters; the defaults if None (e.g. ``model.param_vector(friction_mu_s=1)``).
    controller : dict, optional
        Hybrid controller parameters overriding its defaults (``position_kp`` ...,
        ``joint_damping``, ``compensation_gain``, ``compensation_filter``,
        ``friction_compensation``).
    **changes
        Fields of the returned loop to set (see :meth:`TangentialLoop.replace`).

    Returns
    -------
    TangentialLoop
        With the compensation on when ``controller["friction_compensation"]`` is 1.
    """
    from ..control.hybrid import controller_parameters

    model = build_finger() if model is None else model
    point = contact_operating_point(model, normal_force, 0.0, q_guess, p)
    n = model.n_joints
    jac, t, nrm = point.jacobian, point.tangent, point.normal
    phi = np.linalg.lstsq(np.vstack([nrm @ jac, t @ jac]), np.array([0.0, 1.0]),
                          rcond=None)[0]
    values = model.parameter_set.as_dict(point.p)

    def joints(name):
        return np.array([values[name.format(i)] for i in range(1, n + 1)])

    stiff = joints("joint{}_stiffness")
    x = ca.SX.sym("x", model.nx)
    a = np.asarray(ca.Function("a", [x], [ca.jacobian(model.rhs(x, point.u, point.p), x)])(
        point.x))
    # ddq/dtheta = M^-1 diag(K): the link mass matrix at the operating point
    mass = np.diag(stiff) @ np.linalg.inv(a[n:2 * n, 2 * n:3 * n])
    ctrl = {q.name: q.default for q in controller_parameters()}
    unknown = set(controller or {}) - set(ctrl)
    if unknown:
        raise ParameterError(f"controller: not hybrid controller parameters: {sorted(unknown)}")
    ctrl.update(controller or {})
    phi2 = float(phi @ phi)
    fric = FrictionCoefficients(*(values[f"friction_{f}"] for f in FrictionCoefficients._fields))
    loop = TangentialLoop(
        actuator_mass=float(phi @ (joints("actuator{}_inertia") * phi)),
        stiffness=float(phi @ (stiff * phi)),
        spring_damping=float(phi @ (joints("joint{}_damping") * phi)),
        tip_mass=float(phi @ mass @ phi),
        normal_force=normal_force, friction=fric,
        kp=ctrl["position_kp"] * phi2, ki=ctrl["position_ki"] * phi2,
        kd=ctrl["position_kd"] * phi2, tf=ctrl["position_tf"],
        damping=ctrl["joint_damping"] * phi2, speed=speed,
        driver_damping=float(phi @ (joints("actuator{}_damping") * phi)),
        compensation_gain=ctrl["compensation_gain"] * ctrl["friction_compensation"],
        compensation_filter=ctrl["compensation_filter"], friction_model=model.friction)
    return loop.replace(**changes) if changes else loop


def tangential_states(loop: TangentialLoop) -> tuple:
    """Names of the states of ``loop``'s model.

    Which are present depends on the gains (see :func:`tangential_rhs`).
    """
    return tuple(name for name, _ in _layout(loop))


def _layout(loop):
    """(name, unit) of each state; controller states only where they act."""
    states = [("actuator_error", "m"), ("actuator_rate_error", "m/s"), ("tip_error", "m"),
              ("tip_rate_error", "m/s"), ("bristle", "m")]
    if loop.ki > 0:
        states.append(("integral", "m s"))
    if loop.tf > 0 and loop.damping + (loop.kd if loop.feedback == "actuator" else 0) > 0:
        states.append(("actuator_rate_filter", "m/s"))
    if loop.tf > 0 and loop.feedback == "tip" and loop.kd > 0:
        states.append(("tip_rate_filter", "m/s"))
    if loop.compensation_gain > 0 and loop.sensor_delay > 0:
        states.append(("delay", "N"))
    if loop.compensation_gain > 0 and loop.compensation_filter > 0:
        states.append(("compensation", "N"))
    return states


def _equations(loop, x, force=None):
    """The state derivative; ``force`` replaces the friction model when given."""
    names = tangential_states(loop)
    s = {name: x[i] for i, name in enumerate(names)}
    v_ramp = loop.speed
    d = {}
    if force is None:
        zdot, force = lugre(s["bristle"], s["tip_rate_error"] + v_ramp, loop.normal_force,
                            loop.friction, loop.friction_model)
        d["bristle"] = zdot
    else:
        d["bristle"] = -s["bristle"]  # unused: a decoupled stable mode

    def filtered(rate, name):
        if name in s:
            d[name] = (rate - s[name]) / loop.tf
            return s[name]
        return rate

    act_rate = filtered(s["actuator_rate_error"], "actuator_rate_filter")
    if loop.feedback == "actuator":
        error, rate = -s["actuator_error"], -act_rate
    else:
        error, rate = -s["tip_error"], -filtered(s["tip_rate_error"], "tip_rate_filter")
    u = (loop.kp * error + loop.kd * rate - loop.damping * (act_rate + v_ramp)
         - loop.driver_damping * (s["actuator_rate_error"] + v_ramp))
    if "integral" in s:
        d["integral"] = error
        u = u + loop.ki * s["integral"]
    if loop.compensation_gain > 0:
        measured = force
        if "delay" in s:
            # first-order Pade: (1 - s T/2) / (1 + s T/2) = -1 + 2 / (1 + s T/2)
            d["delay"] = (force - s["delay"]) / (0.5 * loop.sensor_delay)
            measured = 2 * s["delay"] - force
        if "compensation" in s:
            d["compensation"] = (measured - s["compensation"]) / loop.compensation_filter
            measured = s["compensation"]
        u = u + loop.compensation_gain * measured
    spring = (loop.stiffness * (s["actuator_error"] - s["tip_error"])
              + loop.spring_damping * (s["actuator_rate_error"] - s["tip_rate_error"]))
    d["actuator_error"] = s["actuator_rate_error"]
    d["actuator_rate_error"] = (u - spring) / loop.actuator_mass
    d["tip_error"] = s["tip_rate_error"]
    d["tip_rate_error"] = (spring - force) / loop.tip_mass
    return ca.vertcat(*(d[name] for name in names))


def tangential_rhs(loop: TangentialLoop, friction_input: bool = False) -> ca.Function:
    """The reduced loop as ``rhs(x) -> xdot`` in error coordinates.

    States (:func:`tangential_states`): actuator and tip positions less ``V t`` (m) and
    rates less ``V`` (m/s), the bristle (m), then, where they act, the position integral
    (m s), the rate filters (m/s), the Pade delay state and the compensation filter (N).

    Parameters
    ----------
    loop : TangentialLoop
        The reduced tangential loop.
    friction_input : bool
        If True, ``rhs(x, f) -> xdot`` with the friction force ``f`` (N) an input in place of
        the LuGre model (the bristle then decays on its own, coupled to nothing).
    """
    x = ca.SX.sym("x", len(_layout(loop)))
    if not friction_input:
        return ca.Function("tangential_rhs", [x], [_equations(loop, x)], ["x"], ["xdot"])
    f = ca.SX.sym("f")
    return ca.Function("tangential_force_rhs", [x, f], [_equations(loop, x, f)], ["x", "f"],
                       ["xdot"])


def sliding_equilibrium(loop: TangentialLoop) -> np.ndarray:
    """Steady sliding of ``loop`` at ``V`` in error coordinates.

    For ``V = 0`` the state is at rest with no load.
    """
    names = tangential_states(loop)
    c, v = loop.friction, loop.speed
    z = ca.SX.sym("z")
    zdot, _ = lugre(z, v, loop.normal_force, c, loop.friction_model)
    speed = math.hypot(v, SPEED_EPS)
    z_guess = v * (c.mu_c + (c.mu_s - c.mu_c) * math.exp(-((speed / c.v_s) ** 2))) / (
        c.sigma0 * speed)
    if v > 0:
        solver = ca.rootfinder("bristle", "newton", ca.Function("zdot", [z], [zdot]),
                               {"abstol": 1e-15, "max_iter": 100})
        z_star = float(solver(z_guess))
    else:
        z_star = 0.0
    force = loop.normal_force * (c.sigma0 * z_star + c.sigma2 * v)
    # the actuator force balances the spring; the integral (or the P error) supplies what
    # the compensation and the injected damping leave over
    needed = force * (1 - loop.compensation_gain) + (loop.damping + loop.driver_damping) * v
    x = dict.fromkeys(names, 0.0)
    x["bristle"] = z_star
    if loop.ki > 0:
        x["integral"] = needed / loop.ki
    elif needed != 0:
        if loop.kp == 0:
            raise ParameterError("kp: expected > 0 (or ki > 0) to hold steady sliding")
        error = needed / loop.kp
        if loop.feedback == "actuator":
            x["actuator_error"] = -error
        else:
            x["tip_error"] = -error
    if loop.feedback == "actuator":
        x["tip_error"] = x["actuator_error"] - force / loop.stiffness
    else:
        x["actuator_error"] = x["tip_error"] + force / loop.stiffness
    for name in ("delay", "compensation"):
        if name in x:
            x[name] = force
    return np.array([x[name] for name in names])


def tangential_poles(loop: TangentialLoop) -> np.ndarray:
    """Eigenvalues (1/s) of ``loop`` linearised about :func:`sliding_equilibrium`."""
    return np.linalg.eigvals(_jacobian(loop))


def _jacobian(loop):
    rhs = tangential_rhs(loop)
    x = ca.SX.sym("x", rhs.size1_in(0))
    jac = ca.Function("sliding_jacobian", [x], [ca.jacobian(rhs(x), x)])
    return np.asarray(jac(sliding_equilibrium(loop)), dtype=float)


def position_plant(loop: TangentialLoop) -> control.StateSpace:
    """The plant the position PID of ``loop`` sees: actuator force (N) to measured position (m).

    The PID and the compensation are removed, the injected damping ``D`` and the drivers'
    ``D_a`` kept (they act apart from the PID), and the friction linearised at rest, where the
    tip sits on the presliding bristle (spring ``sigma0 fn``, damper ``sigma1 fn``).
    """
    bare = loop.replace(kp=0.0, ki=0.0, kd=0.0, compensation_gain=0.0, speed=0.0)
    a = _jacobian(bare)
    names = tangential_states(bare)
    b = np.zeros((len(names), 1))
    b[names.index("actuator_rate_error"), 0] = 1.0 / bare.actuator_mass
    c = np.zeros((1, len(names)))
    c[0, names.index("actuator_error" if loop.feedback == "actuator" else "tip_error")] = 1.0
    return control.ss(a, b, c, 0.0, inputs=["u"], outputs=["position"], states=list(names))


@dataclass(frozen=True)
class TangentialRun:
    """A simulated run of the reduced loop and what was measured on its last half.

    Attributes
    ----------
    t : numpy.ndarray
        Times (s).
    x : numpy.ndarray, shape (len(t), n)
        States (:attr:`state_names`).
    state_names : tuple of str
    tip_speed : numpy.ndarray
        Tip velocity (m/s), ``V`` plus the rate error.
    sticks : bool
        The tip speed fell below 10 % of V in the last half (for ``V > 0``).
    stick_fraction : float
        Fraction of the last half with the tip speed below 10 % of V.
    period : float
        Mean time (s) between stick onsets in the last half; nan with fewer than three.
    """

    t: np.ndarray
    x: np.ndarray
    state_names: tuple
    tip_speed: np.ndarray
    sticks: bool
    stick_fraction: float
    period: float

    def state(self, name: str) -> np.ndarray:
        """The time series of state ``name``."""
        if name not in self.state_names:
            raise ParameterError(f"name: expected one of {self.state_names}, got {name!r}")
        return self.x[:, self.state_names.index(name)]


@functools.lru_cache(maxsize=64)
def _integrator(loop, n_samples):
    """CVODES on a horizon scaled to [0, 1], so one object serves every horizon."""
    rhs = tangential_rhs(loop)
    x = ca.SX.sym("x", rhs.size1_in(0))
    horizon = ca.SX.sym("horizon")
    grid = np.linspace(0.0, 1.0, n_samples)[1:]
    dae = {"x": x, "p": horizon, "ode": horizon * rhs(x)}
    opts = {"reltol": 1e-7, "abstol": 1e-11, "max_num_steps": 10**7}
    return ca.integrator("tangential", "cvodes", dae, 0.0, grid, opts)


def _rest(loop):
    """The state at rest with the ramp starting, in error coordinates.

    The rates are ``-V``, the integral zero (at V = 0 nothing is loaded, so the
    compensation starts at zero too).
    """
    names = tangential_states(loop)
    x = dict.fromkeys(names, 0.0)
    x["actuator_rate_error"] = x["tip_rate_error"] = -loop.speed
    for name in ("actuator_rate_filter", "tip_rate_filter"):
        if name in x:
            x[name] = -loop.speed
    return np.array([x[name] for name in names])


def simulate_tangential(loop: TangentialLoop, horizon: float, x0=None,
                        n_samples: int = 4001) -> TangentialRun:
    """Simulate the reduced loop (CVODES, rtol 1e-7) from ``x0``, at rest if None.

    Parameters
    ----------
    loop : TangentialLoop
        The reduced tangential loop.
    horizon : float
        Simulated time (s), > 0.
    x0 : array_like, optional
        Initial state in error coordinates (:func:`tangential_states`); rest if None:
        actuator and tip still, the ramp starting at the tip.
    n_samples : int
        Output samples over the horizon.
    """
    t_end = float(finite_array("horizon", horizon, ()))
    if t_end <= 0:
        raise ParameterError(f"horizon: expected a simulated time > 0 s, got {t_end!r}")
    names = tangential_states(loop)
    start = _rest(loop) if x0 is None else finite_array("x0", x0, (len(names),))
    n = int(n_samples)
    try:
        xs = np.asarray(_integrator(loop, n)(x0=start, p=t_end)["xf"]).T
    except RuntimeError as exc:
        # CVODES returns nothing on failure: no time is known beyond the start
        raise SimulationError(f"CVODES failed before t = {t_end:g} s ({exc}); the loop is "
                              "probably unstable", 0.0) from exc
    x = np.vstack([start, xs])
    t = np.linspace(0.0, t_end, n)
    bad = ~np.all(np.isfinite(x), axis=1)
    if bad.any():
        raise SimulationError("the state became non-finite", float(t[np.argmax(bad)]))
    speed = x[:, names.index("tip_rate_error")] + loop.speed
    last = t >= t_end / 2
    slow = speed < _STICK_FRACTION * loop.speed
    onsets = t[1:][slow[1:] & ~slow[:-1] & last[1:]]
    period = float(np.diff(onsets).mean()) if onsets.size >= 3 else math.nan
    return TangentialRun(t, x, names, speed, bool(slow[last].any()) and loop.speed > 0,
                         float(slow[last].mean()), period)


def simulate_setpoint(loop: TangentialLoop, step: float, horizon: float,
                      n_samples: int = 8001) -> TangentialRun:
    """Regulation at ``V = 0`` after a set-point step of ``step`` (m), from rest.

    The set-point sits ``step`` ahead of the resting tip and actuator: in error coordinates
    both start at ``-step``.

    Parameters
    ----------
    loop : TangentialLoop
        The reduced loop; its speed is set to 0.
    step : float
        Set-point step (m).
    horizon : float
        Simulated time (s), > 0.
    n_samples : int
        Number of output samples over the horizon.

    Returns
    -------
    TangentialRun
    """
    s = float(finite_array("step", step, ()))
    held = loop.replace(speed=0.0) if loop.speed != 0 else loop
    x0 = _rest(held)
    names = tangential_states(held)
    x0[names.index("actuator_error")] = x0[names.index("tip_error")] = -s
    return simulate_tangential(held, horizon, x0, n_samples)


@dataclass(frozen=True)
class HuntingCycle:
    """The set-point hunting cycle seen in the last half of a regulation run.

    Attributes
    ----------
    hunts : bool
        The tip still slips, both ways, at least twice each in the last half.
    amplitude : float
        Half the peak-to-peak tip position error (m) over the last half.
    speed_amplitude : float
        Half the peak-to-peak tip speed (m/s) over the last half.
    period : float
        Mean time (s) between onsets of forward slips in the last half; nan if fewer
        than two.
    slips : int
        Slip onsets (either direction) in the last half.
    final_error : float
        Tip position error (m) at the end of the run.
    """

    hunts: bool
    amplitude: float
    speed_amplitude: float
    period: float
    slips: int
    final_error: float


def hunting_cycle(run: TangentialRun, slip_speed: float = 1e-4) -> HuntingCycle:
    """Measure hunting in a :func:`simulate_setpoint` run.

    Parameters
    ----------
    run : TangentialRun
        A run of :func:`simulate_tangential`.
    slip_speed : float
        Tip speed (m/s) above which the tip counts as slipping; the default is a tenth of
        the Stribeck velocity of the finger pad, a hundred times the creep that the
        smoothed ``|v|`` allows while sticking.
    """
    v = run.tip_speed
    last = run.t >= run.t[-1] / 2
    fwd = v > slip_speed
    back = v < -slip_speed
    on_f = run.t[1:][fwd[1:] & ~fwd[:-1] & last[1:]]
    on_b = run.t[1:][back[1:] & ~back[:-1] & last[1:]]
    e = run.state("tip_error")[last]
    period = float(np.diff(on_f).mean()) if on_f.size >= 2 else math.nan
    return HuntingCycle(bool(on_f.size >= 2 and on_b.size >= 2), float(np.ptp(e) / 2),
                        float(np.ptp(v[last]) / 2), period, int(on_f.size + on_b.size),
                        float(run.state("tip_error")[-1]))


@dataclass(frozen=True)
class TangentialMap:
    """Predicted (linearised sliding) and simulated stick-slip over a grid.

    Attributes
    ----------
    stiffness : numpy.ndarray
        Link stiffness axis ``K`` (N/m); the maps are indexed ``[i_stiffness, i_value]``.
    axis : str
        The second axis' field of :class:`TangentialLoop` (e.g. ``compensation_gain``).
    values : numpy.ndarray
        Its values.
    max_real_pole : numpy.ndarray
        Largest real part (1/s) of the sliding poles.
    oscillation_hz : numpy.ndarray
        Frequency (Hz) of that pole (0 for a real one).
    from_rest : numpy.ndarray of bool
        Simulated from rest, the tip sticks in the last half.
    near_sliding : numpy.ndarray of bool
        The same from steady sliding with the tip rate perturbed by ``perturbation`` V.
    stick_fraction : numpy.ndarray
        Stick fraction of the last half of the run from rest.
    """

    stiffness: np.ndarray
    axis: str
    values: np.ndarray
    max_real_pole: np.ndarray
    oscillation_hz: np.ndarray
    from_rest: np.ndarray
    near_sliding: np.ndarray
    stick_fraction: np.ndarray

    @property
    def linear_unstable(self) -> np.ndarray:
        """Steady sliding linearly unstable (the local prediction of stick-slip)."""
        return self.max_real_pole > 0

    @property
    def agreement(self) -> float:
        """Fraction of points where the local prediction matches the run from rest."""
        return float(np.mean(self.linear_unstable == self.from_rest))

    @property
    def local_agreement(self) -> float:
        """Fraction of points where it matches the run from perturbed sliding."""
        return float(np.mean(self.linear_unstable == self.near_sliding))

    @property
    def bistable(self) -> np.ndarray:
        """Sliding stable and kept when perturbed, yet the run from rest sticks."""
        return ~self.linear_unstable & self.from_rest & ~self.near_sliding


def tangential_map(loop: TangentialLoop, stiffness, axis: str, values, *,
                   horizon: float = 1.0, perturbation: float = 0.05,
                   n_samples: int = 4001) -> TangentialMap:
    """Linear stick-slip prediction against simulation over ``stiffness`` x ``values``.

    Parameters
    ----------
    loop : TangentialLoop
        The base loop; each point replaces ``stiffness`` and ``axis``.
    stiffness : array_like
        Link stiffness values ``K`` (N/m), > 0.
    axis : {"compensation_gain", "compensation_filter", "sensor_delay", "ki", "speed"}
        The loop field varied along the second axis of the map.
    values : array_like
        Values of ``axis``.
    horizon : float
        Simulated time per run (s); the runs are judged on their last half.
    perturbation : float
        Relative tip-rate perturbation of the run started at steady sliding.
    n_samples : int
        Output samples per run.
    """
    if axis not in _MAP_AXES:
        raise ParameterError(f"axis: expected one of {_MAP_AXES}, got {axis!r}")
    ks = finite_array("stiffness", stiffness, (None,))
    vals = finite_array("values", values, (None,))
    shape = (ks.size, vals.size)
    growth, freq, stick = np.empty(shape), np.empty(shape), np.empty(shape)
    rest, near = np.empty(shape, dtype=bool), np.empty(shape, dtype=bool)
    for i, k in enumerate(ks):
        for j, value in enumerate(vals):
            point = loop.replace(stiffness=float(k), **{axis: float(value)})
            poles = tangential_poles(point)
            worst = poles[np.argmax(poles.real)]
            growth[i, j], freq[i, j] = worst.real, abs(worst.imag) / (2 * math.pi)
            run = simulate_tangential(point, horizon, n_samples=n_samples)
            rest[i, j], stick[i, j] = run.sticks, run.stick_fraction
            x0 = sliding_equilibrium(point)
            x0[tangential_states(point).index("tip_rate_error")] += perturbation * point.speed
            near[i, j] = simulate_tangential(point, horizon, x0, n_samples).sticks
    return TangentialMap(ks, axis, vals, growth, freq, rest, near, stick)
