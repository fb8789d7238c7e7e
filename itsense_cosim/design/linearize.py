"""Linear models of the planar finger pressing an object, for loop design.

Operating point. The fingertip presses the object with normal force ``f_d`` (N), at rest or
sliding along the surface at speed ``V`` (m/s). The posture ``q*`` is found by Newton's
method (``ca.rootfinder``) on the model's own outputs: normal force equal to ``f_d`` and the
contact normal equal to the normal ``n0`` at the guess posture (so the contact stays where
the guess put it). The link rates follow from ``[n; t]^T J_c dq = (0, V)``: the tip's material
point at the contact moves along the tangent ``t = e_z x n`` only. The actuator angles, the
bristle and the actuator torques then solve ``ddq = 0``, ``z' = 0`` and ``ddtheta = 0`` (at rest
the bristle is 0: a bristle at rest is in neutral equilibrium, elastic presliding).

Sliding is not an equilibrium of the full model: the posture moves at ``dq*``. The linear
model for ``V > 0`` is taken about the point with the configuration frozen at ``q*`` (the
drift ``q' = dq*`` dropped), the bristle at its steady deflection ``g(V) / sigma0`` and every
force balanced. It holds for times short against the time the posture takes to change,
a contact arc of a few millimetres over ``V``.

Inputs and outputs. The actuator torque is ``tau = tau* + J^T (-n) u_n + J^T t u_t`` with the
Jacobian ``J`` of the tip's material point at the contact and ``n`` the object's outward
normal, both frozen at the operating point: ``u_n`` (N) pushes the tip into the object (the
hybrid controller's ``tau = J^T n_tip (f_d + PI)`` with ``n_tip = -n``) and ``u_t`` (N) pushes
it along ``t``. Outputs: the normal force ``f_n`` (N), the contact point's displacement
``s_t = t . (c - c*)`` (m) along the tangent and the slip velocity ``v_t = t . v_slip`` (m/s).
The nonlinear model in these coordinates is :func:`contact_io`; the linear one comes from
``ca.jacobian`` of it (exact derivatives, no finite differences).
"""

from dataclasses import dataclass

import casadi as ca
import control
import numpy as np

from .._checks import finite_array
from ..errors import ParameterError
from ..plant.finger import MAX_START_PENETRATION, NOMINAL_Q, FingerModel
from .reduction import without_uncontrollable

__all__ = ["INPUT_NAMES", "OUTPUT_NAMES", "OperatingPoint", "ContactLinearization",
           "contact_operating_point", "contact_io", "linearize_contact"]

INPUT_NAMES = ("u_n", "u_t")
"""Inputs of the linear models: tip force into the object and along the tangent (N)."""
OUTPUT_NAMES = ("f_n", "s_t", "v_t")
"""Outputs: normal force (N), tangential contact displacement (m), slip velocity (m/s)."""

_NO_POINT = ("{}: Newton's method found no operating point ({}); check normal_force, "
             "sliding_speed and q_guess")
_TOUCH_DEPTH = 0.2 * MAX_START_PENETRATION
"""Penetration (m) of the first Newton stage, inside contact for any stiffness."""
_NEWTON = {"abstol": 1e-12, "max_iter": 50, "error_on_fail": True}


@dataclass(frozen=True)
class OperatingPoint:
    """The finger pressing the object: state, input and contact frame.

    Attributes
    ----------
    x : numpy.ndarray
        State (the model's :attr:`~FingerModel.state_names`).
    u : numpy.ndarray
        Actuator torques (N m) that balance it.
    p : numpy.ndarray
        Model parameters.
    normal_force : float
        Contact normal force (N).
    sliding_speed : float
        Slip speed along ``tangent`` (m/s); 0 at rest.
    contact_point : numpy.ndarray, shape (3,)
        World contact point (m).
    normal, tangent : numpy.ndarray, shape (3,)
        Object outward normal and tangent ``e_z x n`` at the contact (1).
    jacobian : numpy.ndarray, shape (3, n)
        Jacobian (m/rad) of the tip's material point at the contact.
    """

    x: np.ndarray
    u: np.ndarray
    p: np.ndarray
    normal_force: float
    sliding_speed: float
    contact_point: np.ndarray
    normal: np.ndarray
    tangent: np.ndarray
    jacobian: np.ndarray

    @property
    def input_map(self) -> np.ndarray:
        """``n x 2`` matrix from ``(u_n, u_t)`` (N) to actuator torques (N m)."""
        return np.column_stack([-self.jacobian.T @ self.normal, self.jacobian.T @ self.tangent])


@dataclass(frozen=True)
class ContactLinearization:
    """Linear models of the finger about an :class:`OperatingPoint`.

    Attributes
    ----------
    point : OperatingPoint
        The operating point linearised about.
    system : control.StateSpace
        Inputs :data:`INPUT_NAMES`, outputs :data:`OUTPUT_NAMES`, the model's states.
    """

    point: OperatingPoint
    system: control.StateSpace

    def loop(self, output: str, input: str) -> control.StateSpace:
        """The SISO model from ``input`` to ``output`` with the names kept.

        ``input`` is one of :data:`INPUT_NAMES`, ``output`` one of :data:`OUTPUT_NAMES`.
        """
        if input not in INPUT_NAMES:
            raise ParameterError(f"input: expected one of {INPUT_NAMES}, got {input!r}")
        if output not in OUTPUT_NAMES:
            raise ParameterError(f"output: expected one of {OUTPUT_NAMES}, got {output!r}")
        i, j = INPUT_NAMES.index(input), OUTPUT_NAMES.index(output)
        s = self.system
        return control.ss(s.A, s.B[:, [i]], s.C[[j], :], s.D[[j], [i]], inputs=[input],
                          outputs=[output], states=s.state_labels)

    def design_model(self, output: str, input: str) -> control.StateSpace:
        """:meth:`loop` without its uncontrollable real modes, for controller design.

        ``output`` and ``input`` name the channel as for :meth:`loop`. At rest the finger
        has a neutral mode: the elastic bristle lets the tip sit at any point of the
        surface (``z - s_t`` is constant, ``z' = v``), an eigenvalue 0 no input moves. It
        cancels in every transfer function but ruins a polynomial (``tf``) form in discrete
        time, so it is projected out: for a left eigenvector ``w`` with ``w^T B = 0`` the
        subspace ``w^T x = 0`` is invariant and holds the whole input-output behaviour. The
        states are then combinations of the model's states.
        """
        return without_uncontrollable(self.loop(output, input))

    @property
    def normal_loop(self) -> control.StateSpace:
        """Normal-force loop ``u_n -> f_n`` (N/N)."""
        return self.loop("f_n", "u_n")

    @property
    def tangential_loop(self) -> control.StateSpace:
        """Tangential loop ``u_t -> s_t`` (m/N)."""
        return self.loop("s_t", "u_t")


def _planar(model: FingerModel):
    if not isinstance(model, FingerModel):
        raise ParameterError(f"model: expected a FingerModel, got {type(model).__name__}")
    if not model.chain.is_planar:
        raise ParameterError("model: expected a planar finger (one tangent direction); the "
                             "spatial finger has a tangent plane")


def _state_parts(model, x):
    n = model.n_joints
    return x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:4 * n], x[4 * n:]


def _contact_frame(model, q, p):
    """Contact point, normal, tangent and Jacobian at rest at posture ``q``."""
    n = model.n_joints
    x = ca.vertcat(q, ca.DM.zeros(model.nx - n))
    out = model.outputs(x=x, u=ca.DM.zeros(n), p=p)
    point, normal = out["contact_point"], out["contact_normal"]
    local = ca.mtimes(out["sensor_rotation"].T, point - out["sensor_origin"])
    _, jac = model.point_jacobian(q, local, p)
    tangent = ca.cross(ca.DM([0.0, 0.0, 1.0]), normal)
    return out["normal_force"], point, normal, tangent, jac


def _solve(name, unknowns, residual, guess):
    solver = ca.rootfinder(name, "newton", ca.Function(name, [unknowns], [residual]), _NEWTON)
    try:
        sol = np.asarray(solver(guess), dtype=float).ravel()
    except RuntimeError as exc:
        raise ParameterError(_NO_POINT.format(name, exc)) from exc
    if not np.all(np.isfinite(sol)):
        raise ParameterError(_NO_POINT.format(name, "non-finite iterate"))
    return sol


def contact_operating_point(model: FingerModel, normal_force: float = 1.0,
                            sliding_speed: float = 0.0, q_guess=NOMINAL_Q,
                            p=None) -> OperatingPoint:
    """The finger pressing the object with ``normal_force``, at rest or sliding.

    Parameters
    ----------
    model : FingerModel
        A planar finger.
    normal_force : float
        Desired normal force ``f_d`` (N), > 0.
    sliding_speed : float
        Slip speed ``V`` (m/s) along ``t = e_z x n``; 0 for rest. See the module docstring
        for the frozen-configuration approximation when it is not 0.
    q_guess : array_like
        Posture (rad) near the contact wanted; the contact normal is kept at its value there.
    p : array_like, optional
        Parameters; the defaults if None.

    Returns
    -------
    OperatingPoint
    """
    _planar(model)
    f_d = float(finite_array("normal_force", normal_force, ()))
    if f_d <= 0:
        raise ParameterError(f"normal_force: expected a pressing force > 0 N, got {f_d!r}")
    speed = float(finite_array("sliding_speed", sliding_speed, ()))
    n = model.n_joints
    q0 = finite_array("q_guess", q_guess, (n,))
    p = model.p_default() if p is None else model.parameter_set.validate(p)

    n_ref = np.asarray(_contact_frame(model, ca.DM(q0), p)[2]).ravel()
    q = ca.SX.sym("q", n)
    fn, _, normal, _, _ = _contact_frame(model, q, p)
    aligned = ca.cross(normal, ca.DM(n_ref))[2]
    # The force and its slope vanish out of contact: reach a small penetration first.
    pen = model.penetration(q, p)
    q_touch = _solve("touch", q, ca.vertcat(pen - _TOUCH_DEPTH, aligned), q0)
    q_star = _solve("posture", q, ca.vertcat(fn - f_d, aligned), q_touch)
    model.check_initial(q_star, p)
    _, point, normal, tangent, jac = (np.asarray(v, dtype=float)
                                      for v in _contact_frame(model, ca.DM(q_star), p))
    normal, tangent, point = normal.ravel(), tangent.ravel(), point.ravel()
    rows = np.vstack([normal @ jac, tangent @ jac])
    dq = np.linalg.lstsq(rows, np.array([0.0, speed]), rcond=None)[0]

    # Balance: theta (spring deflection), the bristle when sliding, and the torque.
    theta, u = ca.SX.sym("theta", n), ca.SX.sym("u", n)
    k = model.nx - 4 * n
    z = ca.SX.sym("z", k) if speed != 0 else ca.DM.zeros(k)
    x = ca.vertcat(ca.DM(q_star), ca.DM(dq), theta, ca.DM(dq), z)
    xdot = model.rhs(x, u, p)
    _, ddq, _, ddtheta, zdot = _state_parts(model, xdot)
    unknowns = ca.vertcat(theta, u, z) if speed != 0 else ca.vertcat(theta, u)
    residual = ca.vertcat(ddq, ddtheta, zdot) if speed != 0 else ca.vertcat(ddq, ddtheta)
    tau0 = model.holding_torque(q_star, p)
    stiff = np.array([p[model.parameter_set.index(f"joint{i}_stiffness")]
                      for i in range(1, n + 1)])
    # Sliding: start from the static deflection, above the steady one, where the bristle
    # is fully plastic and its rate has a non-zero slope (it is zero while elastic).
    z0 = np.sign(speed) * p[model.parameter_set.index("friction_mu_s")] / p[
        model.parameter_set.index("friction_sigma0")] * np.ones(k)
    guess = np.concatenate([q_star + tau0 / stiff, tau0, z0 if speed != 0 else []])
    sol = _solve("balance", unknowns, residual, guess)
    theta_s, u_s = sol[:n], sol[n:2 * n]
    z_s = sol[2 * n:] if speed != 0 else np.zeros(k)
    x_s = np.concatenate([q_star, dq, theta_s, dq, z_s])
    return OperatingPoint(x=x_s, u=u_s, p=p, normal_force=f_d, sliding_speed=speed,
                          contact_point=point, normal=normal, tangent=tangent, jacobian=jac)


def contact_io(model: FingerModel, point: OperatingPoint,
               actuator_damping: float = 0.0) -> ca.Function:
    """The nonlinear finger in the linear models' coordinates.

    Parameters
    ----------
    model : FingerModel
        A planar finger.
    point : OperatingPoint
        The operating point linearised about.
    actuator_damping : float
        Damping (N m s/rad) injected from the actuator rates, ``-D (dtheta - dtheta*)``
        added to the torque, as the hybrid controller's ``joint_damping`` does (there from a
        filtered difference of the angles; here ideal). 0 for the bare finger.

    Returns
    -------
    ca.Function
        ``contact_io(x, w) -> (xdot, y)`` with ``w = (u_n, u_t)`` (N) the input deviation
        from :attr:`OperatingPoint.u` and ``y = (f_n, s_t, v_t)`` (N, m, m/s).
    """
    _planar(model)
    x = ca.SX.sym("x", model.nx)
    w = ca.SX.sym("w", len(INPUT_NAMES))
    damping = float(finite_array("actuator_damping", actuator_damping, ()))
    if damping < 0:
        raise ParameterError(f"actuator_damping: expected >= 0 N m s/rad, got {damping!r}")
    dtheta = _state_parts(model, x)[3]
    dtheta_star = _state_parts(model, point.x)[3]
    u = (ca.DM(point.u) + ca.mtimes(ca.DM(point.input_map), w)
         - damping * (dtheta - ca.DM(dtheta_star)))
    out = model.outputs(x=x, u=u, p=point.p)
    t = ca.DM(point.tangent)
    y = ca.vertcat(out["normal_force"], ca.dot(t, out["contact_point"] - point.contact_point),
                   ca.dot(t, out["slip_velocity"]))
    return ca.Function("contact_io", [x, w], [model.rhs(x, u, point.p), y], ["x", "w"],
                       ["xdot", "y"])


def linearize_contact(model: FingerModel, normal_force: float = 1.0,
                      sliding_speed: float = 0.0, q_guess=NOMINAL_Q, p=None,
                      actuator_damping: float = 0.0) -> ContactLinearization:
    """Linearise the finger pressing the object (see the module docstring).

    Parameters
    ----------
    model, normal_force, sliding_speed, q_guess, p
        As for :func:`contact_operating_point`, which gives the operating point.
    actuator_damping : float
        Damping (N m s/rad) injected from the actuator rates, as for :func:`contact_io`;
        0 for the bare finger.

    Returns
    -------
    ContactLinearization
        ``.system`` (inputs ``u_n, u_t``, outputs ``f_n, s_t, v_t``), ``.normal_loop``
        (``u_n -> f_n``), ``.tangential_loop`` (``u_t -> s_t``) and ``.loop(out, in)``.
    """
    point = contact_operating_point(model, normal_force, sliding_speed, q_guess, p)
    io = contact_io(model, point, actuator_damping)
    x = ca.SX.sym("x", model.nx)
    w = ca.SX.sym("w", len(INPUT_NAMES))
    xdot, y = io(x, w)
    jac = ca.Function("jacobians", [x, w], [ca.jacobian(xdot, x), ca.jacobian(xdot, w),
                                           ca.jacobian(y, x), ca.jacobian(y, w)])
    a, b, c, d = (np.asarray(m, dtype=float) for m in jac(point.x, np.zeros(len(INPUT_NAMES))))
    system = control.ss(a, b, c, d, inputs=list(INPUT_NAMES), outputs=list(OUTPUT_NAMES),
                        states=list(model.state_names))
    return ContactLinearization(point, system)
