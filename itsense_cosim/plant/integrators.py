"""Fixed-step schemes for the plant, and a tight-tolerance CVODES reference.

The plant can be stiff: the LuGre bristle pole is about ``sigma0 |v| / g(v)`` and the
contact and presliding springs are much stiffer than the joint dynamics. Three schemes:

``"rk4"``
    Classical Runge-Kutta, explicit, stable for ``h |lambda|`` below about 2.8. The
    scenarios' default: with the finger's default parameters ``h max|lambda|`` is about 0.07
    at 1e-4 s pressing the cylinder (:func:`stiffness_index`), and its fourth order gives
    1e-4 relative error in the link angles and normal force against CVODES over the 10 s
    ``cylinder_38mm`` run, where ROS2 at the same step is off by 0.1 (``make bench``).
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
    expanded symbolically, so the step codegens to plain C without a solver plugin. For stiff
    objects or bristles: with ``contact_stiffness`` 1e8 and ``friction_sigma0`` 1e6,
    ``h max|lambda|`` is about 84, RK4 diverges in five steps and ROS2 stays within 4e-9 rad
    of CVODES (``tests/test_plant_integration.py``). It is the default of the functions here,
    which take any model.
``"linearly_implicit_euler"``
    First order, L-stable: a cheaper fallback.

Recommended step for the finger: 1e-4 s (ten substeps of a 1 kHz control period). Check
:func:`stiffness_index` before choosing RK4 for other parameters.
"""

import math

import casadi as ca
import numpy as np

from ..errors import ParameterError, SimulationError

__all__ = ["SCHEMES", "RECOMMENDED_STEP", "fixed_step", "period_function", "simulate_fixed",
           "simulate_reference", "stiffness_index"]

SCHEMES = ("ros2", "linearly_implicit_euler", "rk4")
RECOMMENDED_STEP = 1e-4
"""Plant step (s) recommended for the finger (the scenarios' default, with RK4)."""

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
    scheme : {"ros2", "linearly_implicit_euler", "rk4"}
        See the module docstring.
    dt : float
        Step (s), > 0.

    Returns
    -------
    ca.Function
        ``step(x, u, p) -> x_next``, SX, code-generable.
    """
    rhs = _rhs_of(model_or_rhs)
    if scheme not in SCHEMES:
        raise ParameterError(f"scheme: expected one of {SCHEMES}, got {scheme!r}")
    h = float(dt)
    if not (math.isfinite(h) and h > 0):
        raise ParameterError(f"dt: expected a step > 0 s, got {dt!r}")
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


def period_function(step: ca.Function, n_substeps: int) -> ca.Function:
    """``n_substeps`` steps with the input held (zero-order hold over one control period).

    Returns
    -------
    ca.Function
        ``period(x, u, p) -> x_next`` built on ``step.fold`` (no plugin, code-generable).
    """
    n = int(n_substeps)
    if n < 1 or n != n_substeps:
        raise ParameterError(f"n_substeps: expected an integer >= 1, got {n_substeps!r}")
    xs = ca.SX.sym("x", step.size1_in(0))
    us = ca.SX.sym("u", step.size1_in(1))
    ps = ca.SX.sym("p", step.size1_in(2))
    # What depends on the parameters alone (the object's rotation, the links' inertia terms)
    # is computed once per period instead of once per stage of every substep.
    x_next, lifted, values = ca.extract_parametric(step(xs, us, ps), ps)
    w = ca.vertcat(*lifted)
    inner = ca.Function("substep", [xs, us, ps, w], [x_next], ["x", "u", "p", "w"], ["x_next"])
    derived = ca.Function("step_constants", [ps], [ca.vertcat(*values)], ["p"], ["w"])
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

    ``u`` is constant (shape ``(nu,)``) or one row per step (``(n_steps, nu)``).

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


def stiffness_index(model_or_rhs, x, u, p, dt: float = RECOMMENDED_STEP) -> float:
    """``dt * max |eig(df/dx)|`` at one point: explicit RK4 needs it below about 2.8.

    Parameters
    ----------
    model_or_rhs : FingerModel or ca.Function
    x, u, p : array_like
        State, input and parameters at which to linearise.
    dt : float
        Step (s).
    """
    rhs = _rhs_of(model_or_rhs)
    xs = ca.SX.sym("x", rhs.size1_in(0))
    u_s = ca.SX.sym("u", rhs.size1_in(1))
    p_s = ca.SX.sym("p", rhs.size1_in(2))
    jac = ca.Function("rhs_jacobian", [xs, u_s, p_s], [ca.jacobian(rhs(xs, u_s, p_s), xs)])
    eig = np.linalg.eigvals(np.asarray(jac(x, u, p), dtype=float))
    return float(dt * np.abs(eig).max())
