"""The control laws of the paper's section 2, as expressions on CasADi (or DM) values.

Sign conventions: ``n`` is the fingertip's outward unit normal at the contact (it points
into the object); ``f_tip`` is the force the environment exerts on the fingertip (what the
sensor reads), so the normal force is ``f_n = -f_tip . n >= 0`` and the force the finger
applies to the object is ``-f_tip``. ``J`` is the 3 x n translational Jacobian of the
contact centroid with respect to the joint angles, so joint torques ``J^T F`` push the
object with force ``F``; ``J_w`` is the 3 x n angular-velocity Jacobian of the fingertip, so
``J_w^T M`` applies the torque ``M`` to it. ``q`` is the IT-sensed spin torque: the
environment exerts ``q n`` on the fingertip about the normal (the sensing model
``m = c x f + q n``).
"""

import casadi as ca

__all__ = [
    "normal_force_error_torque",
    "normal_force_torque",
    "tangent_projector",
    "damped_pseudo_inverse",
    "friction_compensation_torque",
    "spin_compensation_torque",
    "pid_update",
]


def normal_force_error_torque(J, n, f_n, f_d):
    """Eq. 1: the normal-force error ``e_n = (f_d - f_n) n`` mapped to joint torques (N m).

    The torques are ``e_tau = J^T e_n``.

    Parameters
    ----------
    J : SX or DM (3, n)
        Translational Jacobian of the contact centroid (m/rad).
    n : SX or DM (3, 1)
        Outward unit normal of the fingertip at the contact.
    f_n : SX or float
        Measured normal force (N).
    f_d : SX or float
        Desired normal force (N).
    """
    return ca.mtimes(J.T, (f_d - f_n) * n)


def normal_force_torque(J, n, f_d, pid_torque):
    """Eq. 2: feed-forward ``f_d J^T n`` plus the PID action on ``e_tau`` (N m).

    Parameters
    ----------
    J, n, f_d
        As for :func:`normal_force_error_torque`.
    pid_torque : SX or DM (n, 1)
        The PID's action on ``e_tau`` (N m).
    """
    return f_d * ca.mtimes(J.T, n) + pid_torque


def tangent_projector(n):
    """``I - n n^T``: keeps the part of a vector orthogonal to the unit normal ``n``."""
    return ca.DM.eye(3) - ca.mtimes(n, n.T)


def damped_pseudo_inverse(J, damping, weights=None):
    """``(J^T W^2 J + damping^2 I)^-1 J^T W^2``: eq. 3's ``J^-1``, bounded near singularities.

    It serves an m x n Jacobian of a planar, spatial or redundant finger.

    Parameters
    ----------
    J : SX or DM (m, n)
        The Jacobian; rows of mixed units (translation in m/rad, rotation in rad/rad) are
        made commensurate by ``weights``.
    damping : SX or float
        ``damping`` (m) trades tracking accuracy for bounded joint motion: below singular
        values of about ``damping`` the inverse rolls off instead of growing without bound.
    weights : SX or DM (m, 1), optional
        Row weights ``W = diag(weights)`` (m per row unit: 1 for a translation row, a length
        for a rotation row); all ones if None. A row of weight 0 takes no part.

    Returns
    -------
    SX or DM (n, m)
        The weighted damped least-squares inverse: ``delta_q`` minimises
        ``|W (J delta_q - delta)|^2 + damping^2 |delta_q|^2``.
    """
    n = J.shape[1]
    weighted = J.T if weights is None else ca.mtimes(J.T, ca.diag(weights**2))
    return ca.solve(ca.mtimes(weighted, J) + damping**2 * ca.DM.eye(n), weighted)


def friction_compensation_torque(J, f_tip, n):
    """Eq. 5: the joint torques (N m) that cancel the measured friction.

    They are ``tau_f = J^T f_f`` with ``f_f = f_c - (f_c . n) n`` the tangential part of the
    force the finger applies (``f_c = -f_tip``).

    Parameters
    ----------
    J : SX or DM (3, n)
        Translational Jacobian of the contact centroid (m/rad).
    f_tip : SX or DM (3, 1)
        Force (N) the environment exerts on the fingertip, as the sensor reads it.
    n : SX or DM (3, 1)
        Outward unit normal of the fingertip at the contact.
    """
    f_c = -f_tip
    f_f = f_c - ca.dot(f_c, n) * n
    return ca.mtimes(J.T, f_f)


def spin_compensation_torque(J_w, q, n):
    """The spin counterpart of eq. 5: the joint torques (N m) that cancel the spin torque.

    They are ``tau_s = J_w^T (-q n)``, ``-q n`` being the torque the finger applies about
    the normal (as ``f_c = -f_tip`` in eq. 5).

    Parameters
    ----------
    J_w : SX or DM (3, n)
        Angular-velocity Jacobian of the fingertip (1).
    q : SX or float
        IT-sensed spin torque (N m) the environment exerts about the normal.
    n : SX or DM (3, 1)
        Outward unit normal of the fingertip at the contact.
    """
    return ca.mtimes(J_w.T, -q * n)


def pid_update(error, state_int, state_prev, state_der, gains, period, limit, active,
               integrated=None):
    """One step of a discrete PID with filtered derivative and integrator clamping.

    Eq. 4 applies it to the joint errors ``delta_q``; the force loop (eq. 2) applies it to
    ``e_tau``.

    Parameters
    ----------
    error : SX
        The error at this step.
    state_int, state_prev, state_der : SX
        Integral of the error, previous error and filtered derivative.
    gains : tuple
        ``(kp, ki, kd, tf)``: proportional, integral, derivative gains and the derivative
        filter time constant (s).
    period : float or SX
        Control period (s).
    limit : SX
        Integrator clamp (anti-windup), in the units of ``ki * integral``.
    active : SX
        1 while the loop runs, 0 to hold it at rest (integral and derivative reset).
    integrated : SX, optional
        The error the integral accumulates, in the units of ``error``; ``error`` if None
        (the force law integrates the error of a predicted force).

    Returns
    -------
    action, integral, previous, derivative : SX
        The PID output and the next states. Backward-Euler integral and derivative
        ``d_k = (tf d_{k-1} + e_k - e_{k-1}) / (tf + T)``.
    """
    kp, ki, kd, tf = gains
    integral = state_int + period * (error if integrated is None else integrated)
    # Clamping the integral term (not the state) keeps the bound in torque units.
    bound = limit / ca.fmax(ki, 1e-12)
    integral = ca.fmin(ca.fmax(integral, -bound), bound)
    derivative = (tf * state_der + error - state_prev) / (tf + period)
    action = kp * error + ki * integral + kd * derivative
    # The previous error is kept while inactive so that switching on causes no derivative kick.
    return (active * action, active * integral, error, active * derivative)
