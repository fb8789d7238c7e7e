"""Fixed-step schemes for the plant, and a tight-tolerance CVODES reference.

The plant can be stiff: the LuGre bristle pole is about ``sigma0 |v| / g(v)`` and the
contact and presliding springs are much stiffer than the joint dynamics. Four schemes:

``"rk4"``
    Classical Runge-Kutta, explicit, stable for ``h |lambda|`` below about 2.8. With the
    finger's parameters over the operating envelope (3 N on stiff 100 N m/rad joints, 10
    mm/s, sticking or sliding) the stiffness index is at most 0.65 at 2e-4 s
    (:func:`stiffness_index`), and on an ideal sensor the stick-slip run at that step
    follows CVODES within 1.6e-6 rad and 4e-5 N over 4 s, as closely as DOPRI5 at 5e-4 s
    in the link angles (``make bench`` gives the figures for ``cylinder_38mm``). On a
    quantising sensor the runs part after a breakaway at any step, and the envelope's
    metrics at 2e-4 s are as close to DOPRI5's as at 1e-4 s. Its error falls only as
    ``h^2`` where the slip reverses, which bends the right-hand side within a step.
``"ros2"``
    The two-stage linearly implicit Rosenbrock method of Verwer, Spee, Blom & Hundsdorfer
    (SIAM J. Sci. Comput. 20(4), 1999)::

        gamma = 1 + 1/sqrt(2),  W = I - gamma h J,  J = df/dx at x_n
        W k1 = f(x_n)
        W k2 = f(x_n + h k1) - 2 k1
        x_{n+1} = x_n + h (3 k1 + k2) / 2

    Second order with the exact Jacobian (CasADi gives it symbolically) and L-stable: stiff
    modes far beyond the step (bristles, contact spring) are damped in one step instead of
    ringing, with no Newton iteration, so its cost per step is fixed; the Jacobian is
    re-evaluated every step, which handles the switches of the model (contact onset,
    elasto-plastic regime) without event location. The linear solve is ``ca.solve`` on SX,
    expanded symbolically, so the step codegens to plain C without a solver plugin. It suits
    stiff objects or bristles (``contact_stiffness`` 1e8, ``friction_sigma0`` 1e6), where
    RK4 diverges and ROS2 follows CVODES (``tests/test_plant_integration.py``). It is the
    default of the functions here, which take any model.
``"linearly_implicit_euler"``
    First order, L-stable: a cheaper fallback.
``"dopri5"``
    The Dormand-Prince 5(4) pair (Dormand & Prince, J. Comput. Appl. Math. 6(1), 1980; the
    pair of MATLAB's ode45 and SciPy's RK45) on a fixed step, bisected where it fails. Each
    step of length ``h`` is tried with the fifth-order formula; when its embedded
    fourth-order estimate exceeds the tolerance, the step is redone as two steps of ``h/2``,
    each judged the same way, down to ``h / 2**DOPRI5_DEPTH``. The tolerance is absolute per
    state, by unit (:data:`ERROR_SCALES`: 1e-9 rad, 1e-6 rad/s, 1e-12 m). So the step is
    fixed where the dynamics is smooth and fine only across the few events that need it:
    in stick-slip, the slip reversals (where ``|v|`` and the elasto-plastic switch bend the
    right-hand side on a scale of 1 um/s) hold most of RK4's local error in few of the
    periods. Only the branch taken is evaluated (CasADi's ``Function.if_else``), so its
    cost per step varies, while the steps and the result stay a function of the state and
    input alone: the same in the compiled loop, in CasADi's virtual machine and in the
    lanes. The last stage is the first of the next step (FSAL) within a control period. A
    step starts at the depth its predecessor ended at (:data:`DOPRI5_MEMORY`), split
    without trying the longer step that would fail; across control periods that depth is
    a state of the plant (:func:`integrator_states`).
    ``cylinder_38mm``'s scheme: at 5e-4 s it is cheaper and more accurate than RK4 at
    1e-4 s (``make bench``), but its cost follows the motion: sensor noise on a fast slide
    reverses the slip so often that it costs more than RK4, which stays the scenarios'
    default. Its error estimate misses a kink of the right-hand side's first derivative
    (the two orders err alike there); bends like the contact onset's are caught.

Recommended steps for the finger: 5e-4 s with DOPRI5, 2e-4 s with RK4 and 1e-4 s with the
implicit schemes (two, five or ten substeps of a 1 kHz control period). Check
:func:`stiffness_index` before choosing an explicit scheme for other parameters.
"""

import functools
import math
from typing import NamedTuple

import casadi as ca
import numpy as np

from ..errors import ParameterError, SimulationError

__all__ = ["SCHEMES", "RECOMMENDED_STEP", "RK4_STEP", "RECOMMENDED_STEPS", "DOPRI5_DEPTH",
           "DOPRI5_MEMORY", "DOPRI5_RELAX", "ERROR_SCALES", "IntegratorState", "integrator_states",
           "fixed_step", "period_function", "plant_period", "simulate_fixed",
           "simulate_reference", "stiffness_index"]

SCHEMES = ("ros2", "linearly_implicit_euler", "rk4", "dopri5")
RECOMMENDED_STEP = 1e-4
"""Plant step (s) recommended for the finger with ROS2 and linearly implicit Euler."""

RK4_STEP = 2e-4
"""Plant step (s) recommended for the finger with RK4 (see the module notes)."""

DOPRI5_DEPTH = 8
"""Bisections of a DOPRI5 step at most: 5e-4 s down to 2 us."""

DOPRI5_MEMORY = 3
"""Deepest level a DOPRI5 step starts at, split unseen (eight parts at most): the depth its
predecessor ended at, which spares the attempts that would fail (``make bench`` measures
the right-hand sides it saves)."""

DOPRI5_RELAX = 0.02
"""Error ratio below which the next DOPRI5 step starts a level up: a step twice as long
errs about 32 times more (fifth order), so below 1/32 with a margin."""

RECOMMENDED_STEPS = {"dopri5": 5e-4, "rk4": RK4_STEP, "ros2": RECOMMENDED_STEP,
                     "linearly_implicit_euler": RECOMMENDED_STEP}
"""Plant step (s) recommended for the finger per scheme: a scenario's default."""

ERROR_SCALES = {"rad": 1e-9, "rad/s": 1e-6, "m": 1e-12, "m/s": 1e-9}
"""Absolute local error (per unit of state) a DOPRI5 step accepts.

The closed loop amplifies an error of the link angles strongly at breakaways, so 1e-9 rad
keeps the normal force close to its reference; 1e-6 rad/s is as tight on the rates. The
bristle deflection (0.1 mm) sets most bisections: the normal force's error against the
CVODES reference does not follow that tolerance smoothly, a breakaway being resolved one
way or the other, and 1e-12 m keeps a margin below the tolerance where that error jumps up
(``make bench`` measures it). With the Nano17 model no trajectory holds for the whole run, since its
quantised readings make the loop discontinuous (see
:func:`~itsense_cosim.benchmarks.loop.parting_time`). A Function without state units gets
1e-9 on every state.
"""

# Dormand & Prince 1980, Table 2: nodes, stages, fifth-order weights and the difference of
# the fifth- and fourth-order weights (the last weight belongs to f(x_next)).
_DP_A = ((), (1 / 5,), (3 / 40, 9 / 40), (44 / 45, -56 / 15, 32 / 9),
         (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
         (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656))
_DP_B = (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84)
_DP_E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)

_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)


def _rhs_of(model_or_rhs) -> ca.Function:
    rhs = getattr(model_or_rhs, "rhs", model_or_rhs)
    if not isinstance(rhs, ca.Function) or rhs.n_in() != 3 or rhs.n_out() != 1:
        raise ParameterError(
            "model_or_rhs: expected a FingerModel or a ca.Function (x, u, p) -> xdot"
        )
    return rhs


def fixed_step(model_or_rhs, scheme: str = "ros2", dt: float = RECOMMENDED_STEP) -> ca.Function:
    """One step of length ``dt`` (s) with input held constant.

    Parameters
    ----------
    model_or_rhs : FingerModel or ca.Function
        Anything with an ``rhs`` Function ``(x, u, p) -> xdot``, or that Function.
    scheme : {"ros2", "linearly_implicit_euler", "rk4", "dopri5"}
        See the module docstring.
    dt : float
        Step (s), > 0.

    Returns
    -------
    ca.Function
        ``step(x, u, p) -> x_next``, code-generable: SX, MX for ``"dopri5"`` (whose
        bisections are branches).
    """
    h = _checked(scheme, dt)
    if scheme == "dopri5":
        return _Dopri5(model_or_rhs, h).step()
    rhs = _rhs_of(model_or_rhs)
    x = ca.SX.sym("x", rhs.size1_in(0))
    u = ca.SX.sym("u", rhs.size1_in(1))
    p = ca.SX.sym("p", rhs.size1_in(2))

    def f(xx):
        return rhs(xx, u, p)

    f0 = f(x)
    if scheme == "rk4":
        k1 = f0
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x_next = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    else:
        jac = ca.jacobian(f0, x)
        eye = ca.SX.eye(x.numel())
        if scheme == "linearly_implicit_euler":
            x_next = x + h * ca.solve(eye - h * jac, f0)
        else:
            w = eye - _GAMMA * h * jac
            k1 = ca.solve(w, f0)
            k2 = ca.solve(w, f(x + h * k1) - 2.0 * k1)
            x_next = x + h * (1.5 * k1 + 0.5 * k2)
    return ca.Function("step", [x, u, p], [x_next], ["x", "u", "p"], ["x_next"])


def _checked(scheme, dt) -> float:
    if scheme not in SCHEMES:
        raise ParameterError(f"scheme: expected one of {SCHEMES}, got {scheme!r}")
    h = float(dt)
    if not (math.isfinite(h) and h > 0):
        raise ParameterError(f"dt: expected a step > 0 s, got {dt!r}")
    return h


def _substeps(n_substeps) -> int:
    n = int(n_substeps)
    if n < 1 or n != n_substeps:
        raise ParameterError(f"n_substeps: expected an integer >= 1, got {n_substeps!r}")
    return n


class _Dopri5:
    """The DOPRI5 scheme's Functions for one right-hand side and step (module docstring).

    The steps carry ``xk = (x, f(x))``, the state with its derivative, so that each step's
    last stage is the next one's first. The arithmetic is in SX Functions; the MX ones only
    call them, and the stage Function takes the step length as an input, so every level of
    bisection runs the same code. What depends on the parameters alone is computed once, by
    ``step_constants``, and passed on as ``w``.

    A step starts at the depth its predecessor ended at (:data:`DOPRI5_MEMORY`): the depth
    of the last accepted part of the previous step, one less when that part's error was
    below :data:`DOPRI5_RELAX`. Within a period the depth is handed on; across periods it is
    a state of the plant, so a run stays a function of its states and inputs. A negative
    depth turns the memory off: every step starts at the top level.
    """

    def __init__(self, model_or_rhs, dt: float):
        rhs = _rhs_of(model_or_rhs)
        self.dt = dt
        nx, nu, n_p = rhs.size1_in(0), rhs.size1_in(1), rhs.size1_in(2)
        self.nx = nx
        scales = _error_scales(model_or_rhs, nx)
        x, k, u, p, h = (ca.SX.sym(n, m) for n, m in (("x", nx), ("k", nx), ("u", nu),
                                                      ("p", n_p), ("h", 1)))

        def combined(weights, stages):
            return h * sum((c * s for c, s in zip(weights, stages, strict=True) if c), 0)

        stages = [k]
        for row in _DP_A[1:]:
            stages.append(rhs(x + combined(row, stages), u, p))
        x_next = x + combined(_DP_B, stages)
        stages.append(rhs(x_next, u, p))
        ratio = ca.mmax(ca.fabs(combined(_DP_E, stages)) / scales)
        joined, w, self.constants = _parametric(
            ca.vertcat(rhs(x, u, p), x_next, stages[-1], ratio), p)
        first, x_next, k_next, ratio = ca.vertsplit(joined, [0, nx, 2 * nx, 3 * nx, 3 * nx + 1])
        xk = ca.vertcat(x, k)
        # The step's state: xk and the depth it starts at.
        start = ca.SX.sym("start")
        self.first = ca.Function("dopri5_first", [ca.vertcat(x, start), u, p, w],
                                 [ca.vertcat(x, first, start)], ["x", "u", "p", "w"],
                                 ["xks"])
        self.stage = ca.Function("dopri5_stage", [xk, u, p, w, h],
                                 [ca.vertcat(x_next, k_next), ratio > 1, ratio],
                                 ["xk", "u", "p", "w", "h"], ["xk_next", "reject", "ratio"])
        self.state = ca.Function("dopri5_state", [ca.vertcat(xk, start)], [ca.vertcat(x, start)],
                                 ["xks"], ["x"])
        depth, error = ca.SX.sym("depth"), ca.SX.sym("ratio")
        self.split = ca.Function("dopri5_split", [ca.vertcat(xk, start)], [xk, start],
                                 ["xks"], ["xk", "start"])
        relaxed = ca.fmin(ca.if_else(error < DOPRI5_RELAX, ca.fmax(depth - 1, 0), depth),
                          DOPRI5_MEMORY)
        self.join = ca.Function("dopri5_join", [xk, ca.vertcat(depth, error), start],
                                [ca.vertcat(xk, ca.if_else(start < 0, start, relaxed))],
                                ["xk", "last", "start"], ["xks"])
        self.forced = [ca.Function(f"dopri5_forced{d}", [start], [start > d], ["start"],
                                   ["forced"]) for d in range(DOPRI5_MEMORY)]
        self.kept = [ca.Function(f"dopri5_kept{d}", [xk, error], [xk, ca.vertcat(d, error)],
                                 ["xk", "ratio"], ["xk_next", "last"])
                     for d in range(DOPRI5_DEPTH + 1)]
        self._sizes = {"xk": 2 * nx, "u": nu, "p": n_p, "w": w.numel(), "start": 1}

    def _symbols(self) -> list:
        """MX symbols ``xk, u, p, w, start`` for the Functions around the stage."""
        return [ca.MX.sym(name, size) for name, size in self._sizes.items()]

    def level(self, depth: int = 0) -> ca.Function:
        """``(xk, u, p, w, start) -> (xk_next, last)``: a step of ``dt / 2**depth``.

        The step is split unseen down to depth ``start``, then bisected while its error
        estimate exceeds the tolerance; ``last`` is the depth and error ratio of its last
        accepted part.
        """
        args = self._symbols()
        xk, u, p, w, start = args
        names, outs = ["xk", "u", "p", "w", "start"], ["xk_next", "last"]
        tried, reject, ratio = self.stage(xk, u, p, w, self.dt / 2**depth)
        if depth == DOPRI5_DEPTH:
            return ca.Function(f"dopri5_level{depth}", args, self.kept[depth](tried, ratio),
                               names, outs)
        half = self.level(depth + 1)
        middle, _ = half(*args)
        bisect = ca.Function(f"dopri5_bisect{depth}", args, half(middle, u, p, w, start),
                             names, outs)
        # The judged step's result and error, given to both branches (a Switch's branches
        # share one signature).
        step_xk, step_ratio = ca.MX.sym("xk_tried", tried.sparsity()), ca.MX.sym("ratio")
        keep = ca.Function(f"dopri5_keep{depth}", [*args, step_xk, step_ratio],
                           self.kept[depth](step_xk, step_ratio))
        judged = ca.Function.if_else(f"dopri5_judge{depth}", ca.Function(
            f"dopri5_rebisect{depth}", [*args, step_xk, step_ratio], bisect(*args)), keep)
        attempt = ca.Function(f"dopri5_attempt{depth}", args,
                              judged(reject, *args, tried, ratio), names, outs)
        if depth >= DOPRI5_MEMORY:  # no step starts this deep
            return ca.Function(f"dopri5_level{depth}", args, attempt(*args), names, outs)
        choose = ca.Function.if_else(f"dopri5_choose{depth}", bisect, attempt)
        return ca.Function(f"dopri5_level{depth}", args,
                           choose(self.forced[depth](start), *args), names, outs)

    def step(self) -> ca.Function:
        """One step from depth 0, with the signature of the other schemes' steps."""
        x = ca.MX.sym("x", self.nx)
        _, u, p, _, _ = self._symbols()
        x_next = self.period(1)(ca.vertcat(x, 0), u, p)[:self.nx]
        return ca.Function("step", [x, u, p], [x_next], ["x", "u", "p"], ["x_next"])

    def period(self, n_substeps: int, name: str = "period") -> ca.Function:
        x = ca.MX.sym("x", self.nx + 1)
        _, u, p, w, _ = self._symbols()
        xks = ca.MX.sym("xks", self._sizes["xk"] + 1)
        xk, start = self.split(xks)
        substep = ca.Function("dopri5_substep", [xks, u, p, w],
                              [self.join(*self.level()(xk, u, p, w, start), start)],
                              ["xks", "u", "p", "w"], ["xks_next"])
        advance = substep if n_substeps == 1 else substep.fold(n_substeps)
        constants = self.constants(p)
        x_end = self.state(advance(self.first(x, u, p, constants), u, p, constants))
        return ca.Function(name, [x, u, p], [x_end], ["x", "u", "p"], ["x_next"])


def _parametric(expr: ca.SX, p: ca.SX):
    """``expr`` with what depends on the parameters ``p`` alone lifted into a symbol ``w``.

    The lifted terms (the object's rotation, the links' inertia terms) come with the
    Function ``p -> w``, so that they are computed once per control period instead of once
    per stage of every step (in the compiled loop once a chunk of periods,
    :mod:`~itsense_cosim.compiled.lanes`).

    Returns
    -------
    expr_w : ca.SX
    w : ca.SX
    constants : ca.Function
        ``step_constants(p) -> w``; its common subexpressions are merged, since each lifted
        term repeats the trigonometry of the rotation it comes from.
    """
    expr_w, lifted, values = ca.extract_parametric(expr, p)
    w = ca.vertcat(*lifted)
    constants = ca.Function("step_constants", [p], [ca.cse(ca.vertcat(*values))], ["p"],
                            ["w"])
    return expr_w, w, constants


def _error_scales(model_or_rhs, nx) -> ca.DM:
    units = getattr(model_or_rhs, "state_units", None)
    if units is None:
        return ca.DM.ones(nx) * ERROR_SCALES["rad"]
    unknown = sorted(set(units) - set(ERROR_SCALES))
    if unknown:
        raise ParameterError(f"model_or_rhs: DOPRI5 has no error scale for states in "
                             f"{unknown}; expected units among {sorted(ERROR_SCALES)}")
    return ca.DM([ERROR_SCALES[unit] for unit in units])


def plant_period(model_or_rhs, scheme: str, dt: float, n_substeps: int) -> ca.Function:
    """The plant over one control period, as the plant block runs it.

    That is ``n_substeps`` steps of ``scheme`` with the input held.

    Parameters
    ----------
    model_or_rhs, scheme, dt
        As for :func:`fixed_step`.
    n_substeps : int
        Steps per control period, >= 1.

    Returns
    -------
    ca.Function
        ``period(x, u, p) -> x_next`` (code-generable). ``x`` is the model's state followed
        by the scheme's own (:func:`integrator_states`): for DOPRI5 the depth its first step
        starts at (negative: each step at the top level); there the derivative at the end
        of a step also starts the next (:func:`fixed_step` carries neither).
    """
    n = _substeps(n_substeps)
    if scheme == "dopri5":
        return _Dopri5(model_or_rhs, _checked(scheme, dt)).period(n)
    return period_function(fixed_step(model_or_rhs, scheme, dt), n)


class IntegratorState(NamedTuple):
    """A state :func:`plant_period` carries after the model's."""

    name: str
    unit: str
    description: str
    start: float
    """Its value at the start of a run."""
    lane_start: float
    """Its value at the start of a run in SIMD lanes
    (:class:`~itsense_cosim.compiled.lanes.Lanes`)."""


def integrator_states(scheme: str) -> tuple:
    """The states :func:`plant_period` of ``scheme`` carries after the model's."""
    _checked(scheme, 1.0)
    if scheme == "dopri5":
        # In lanes every branch some lane takes runs for all of them, so a step one lane
        # starts deeper costs every lane: the memory pays in one run, not in lanes.
        return (IntegratorState(
            "dopri5_depth", "1", "depth the next DOPRI5 step starts at, the integrator's "
            "memory (not physics); negative: no memory, every step starts at the top",
            0.0, -1.0),)
    return ()


def period_function(step: ca.Function, n_substeps: int) -> ca.Function:
    """``n_substeps`` steps with the input held (zero-order hold over one control period).

    ``step`` is a Function ``step(x, u, p) -> x_next`` such as :func:`fixed_step`'s.

    Returns
    -------
    ca.Function
        ``period(x, u, p) -> x_next`` built on ``step.fold`` (no plugin, code-generable).
    """
    n = _substeps(n_substeps)
    if not step.is_a("SXFunction"):
        x = ca.MX.sym("x", step.size1_in(0))
        u = ca.MX.sym("u", step.size1_in(1))
        p = ca.MX.sym("p", step.size1_in(2))
        return ca.Function("period", [x, u, p], [step.fold(n)(x, u, p)], ["x", "u", "p"],
                           ["x_next"])
    xs = ca.SX.sym("x", step.size1_in(0))
    us = ca.SX.sym("u", step.size1_in(1))
    ps = ca.SX.sym("p", step.size1_in(2))
    x_next, w, derived = _parametric(step(xs, us, ps), ps)
    inner = ca.Function("substep", [xs, us, ps, w], [x_next], ["x", "u", "p", "w"], ["x_next"])
    x = ca.MX.sym("x", step.size1_in(0))
    u = ca.MX.sym("u", step.size1_in(1))
    p = ca.MX.sym("p", step.size1_in(2))
    x_end = inner.fold(n)(x, u, p, derived(p))
    return ca.Function("period", [x, u, p], [x_end], ["x", "u", "p"], ["x_next"])


def _inputs(u, nu, n):
    arr = np.asarray(u, dtype=float)
    if arr.size == nu and arr.ndim <= 1:
        return np.tile(arr.reshape(nu, 1), (1, n))
    if arr.shape == (n, nu):
        return arr.T.copy()
    raise ParameterError(f"u: expected shape ({nu},) or ({n}, {nu}), got {arr.shape}")


def simulate_fixed(step: ca.Function, x0, u, p, n_steps: int) -> np.ndarray:
    """Run ``step`` ``n_steps`` times in one call (``mapaccum``).

    Parameters
    ----------
    step : ca.Function
        ``step(x, u, p) -> x_next``, as from :func:`fixed_step`.
    x0 : array_like
        Initial state (SI units).
    u : array_like
        Input, constant (shape ``(nu,)``) or one row per step (``(n_steps, nu)``); N m for
        the finger.
    p : array_like
        Parameter vector (SI units).
    n_steps : int
        Number of steps.

    Returns
    -------
    numpy.ndarray, shape (n_steps + 1, nx)
        States, starting with ``x0``.
    """
    n = int(n_steps)
    traj = step.mapaccum("trajectory", n)
    xs = traj(np.asarray(x0, dtype=float), _inputs(u, step.size1_in(1), n),
              np.asarray(p, dtype=float))
    out = np.hstack([np.asarray(x0, dtype=float).reshape(-1, 1), np.asarray(xs)]).T
    if not np.all(np.isfinite(out)):
        bad = int(np.argmax(~np.all(np.isfinite(out), axis=1)))
        raise SimulationError(f"state became non-finite at step {bad}", time=math.nan,
                              partial=out[:bad])
    return out


def simulate_reference(model_or_rhs, x0, u, p, t_grid, rtol: float = 1e-10,
                       atol: float = 1e-12) -> np.ndarray:
    """Tight-tolerance reference solution with CVODES (BDF, Newton).

    Each interval of ``t_grid`` is integrated afresh, so an input that is piecewise constant
    per interval (``u`` of shape ``(len(t_grid) - 1, nu)``) restarts the solver at its jumps
    instead of stepping across them. The interval length enters as a time scale, so one
    CVODES object serves every interval.

    Parameters
    ----------
    model_or_rhs : FingerModel or ca.Function
        Anything with an ``rhs`` Function ``(x, u, p) -> xdot``, or that Function.
    x0 : array_like
        Initial state (SI units).
    u : array_like
        Input, constant (shape ``(nu,)``) or one row per interval
        (``(len(t_grid) - 1, nu)``); N m for the finger.
    p : array_like
        Parameter vector (SI units).
    t_grid : array_like
        Strictly increasing output times (s), at least two.
    rtol : float
        CVODES relative tolerance.
    atol : float
        CVODES absolute tolerance (in each state's unit).

    Returns
    -------
    numpy.ndarray, shape (len(t_grid), nx)
        States at ``t_grid``.
    """
    rhs = _rhs_of(model_or_rhs)
    t = np.asarray(t_grid, dtype=float).reshape(-1)
    if t.size < 2 or not np.all(np.diff(t) > 0):
        raise ParameterError("t_grid: expected at least two strictly increasing times (s)")
    nx, nu, n_p = rhs.size1_in(0), rhs.size1_in(1), rhs.size1_in(2)
    us = _inputs(u, nu, t.size - 1)
    x = ca.SX.sym("x", nx)
    scale = ca.SX.sym("h")
    uu = ca.SX.sym("u", nu)
    pp = ca.SX.sym("p", n_p)
    dae = {"x": x, "p": ca.vertcat(scale, uu, pp), "ode": scale * rhs(x, uu, pp)}
    opts = {"reltol": rtol, "abstol": atol, "max_num_steps": 1_000_000}
    integ = ca.integrator("reference", "cvodes", dae, 0.0, 1.0, opts)
    out = np.empty((t.size, nx))
    out[0] = np.asarray(x0, dtype=float).reshape(-1)
    pv = np.asarray(p, dtype=float).reshape(-1)
    for k in range(t.size - 1):
        try:
            res = integ(x0=out[k], p=np.concatenate([[t[k + 1] - t[k]], us[:, k], pv]))
        except RuntimeError as exc:
            raise SimulationError(f"CVODES failed: {exc}", time=float(t[k]),
                                  partial=out[: k + 1]) from exc
        out[k + 1] = np.asarray(res["xf"]).reshape(-1)
    return out


def stiffness_index(model_or_rhs, x, u, p, dt: float = RK4_STEP) -> float:
    """``dt * max |eig(df/dx)|`` at one point: explicit RK4 needs it below about 2.8.

    Parameters
    ----------
    model_or_rhs : FingerModel or ca.Function
        Anything with an ``rhs`` Function ``(x, u, p) -> xdot``, or that Function.
    x, u, p : array_like
        State, input and parameters at which to linearise.
    dt : float
        Step (s).
    """
    jac = _rhs_jacobian(_rhs_of(model_or_rhs))
    eig = np.linalg.eigvals(np.asarray(jac(x, u, p), dtype=float))
    return float(dt * np.abs(eig).max())


@functools.lru_cache(maxsize=8)
def _rhs_jacobian(rhs: ca.Function) -> ca.Function:
    """``df/dx`` of ``rhs`` as a Function of ``(x, u, p)``, built once per Function: a
    check along a run evaluates it at many states."""
    xs = ca.SX.sym("x", rhs.size1_in(0))
    u_s = ca.SX.sym("u", rhs.size1_in(1))
    p_s = ca.SX.sym("p", rhs.size1_in(2))
    return ca.Function("rhs_jacobian", [xs, u_s, p_s], [ca.jacobian(rhs(xs, u_s, p_s), xs)])
