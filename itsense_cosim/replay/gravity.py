"""Sensor bias and fingertip gravity load from wrenches recorded in free space.

At rest in free space the sensor reads its bias plus the fingertip's weight: with ``g_s =
R^T g`` the gravity in the sensor frame (``R`` world-from-sensor), ``f = b_f + m g_s`` and
``t = b_t + (m c) x g_s``, ``c`` the centre of mass in the sensor frame. Both are linear
in the unknowns, ``(m, b_f)`` and ``(m c, b_t)``, and solved by least squares over every
sample. The mass needs two orientations whose gravity differs in the sensor frame; the
centre of mass three whose gravity vectors in the sensor frame do not lie on one line (two
leave the component of ``m c`` along their difference unseen, as does turning about the
vertical, which keeps gravity in the sensor frame as it is).
"""

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from .log_files import as_log

__all__ = ["GravityCalibration", "calibrate_gravity", "STANDARD_GRAVITY"]

STANDARD_GRAVITY = (0.0, 0.0, -9.80665)
"""Gravity in the world frame (m/s^2), z up."""

# Singular values below this fraction of the largest leave an unknown undetermined: the
# fits' columns are scaled alike (gravity in m/s^2 against unit bias columns).
_RANK_TOL = 1e-6


@dataclass(frozen=True)
class GravityCalibration:
    """A fingertip's sensor bias and gravity load (sensor frame, SI units).

    Attributes
    ----------
    bias_force : ndarray (3,)
        Force the sensor reads with no load (N).
    bias_torque : ndarray (3,)
        Torque it reads with no load (N m).
    mass : float
        Mass beyond the sensor (kg), the fingertip's.
    center_of_mass : ndarray (3,)
        Its centre of mass (m).
    gravity : ndarray (3,)
        Gravity in the world frame (m/s^2) the fit assumed.
    force_residual_rms, force_residual_max : float
        Root-mean-square and largest norm of the force residuals (N).
    torque_residual_rms, torque_residual_max : float
        The same of the torque residuals (N m).
    mass_std : float
        Standard error of the mass (kg), from the residuals' scatter.
    center_of_mass_std : ndarray (3,)
        Standard errors of the centre of mass (m).
    samples : int
        Samples fitted.
    """

    bias_force: np.ndarray
    bias_torque: np.ndarray
    mass: float
    center_of_mass: np.ndarray
    gravity: np.ndarray
    force_residual_rms: float
    force_residual_max: float
    torque_residual_rms: float
    torque_residual_max: float
    mass_std: float
    center_of_mass_std: np.ndarray
    samples: int

    def to_toml(self, source: str = "") -> str:
        """The calibration as TOML, with the residuals as comments.

        A ``[sensor]`` table (``bias_force``, ``bias_torque``, the scenario keys of that
        name) and a ``[fingertip_load]`` table (mass, centre of mass, gravity) that
        :func:`~.log_replay.sense` reads. ``source``, the calibrated log's name, goes in the
        header comment.
        """
        def vector(v):
            """A TOML list of the numbers ``v``."""
            return "[" + ", ".join(f"{float(x):.9g}" for x in v) + "]"

        return "\n".join([
            f"# itsense-cosim calibrate --kind gravity{': ' + source if source else ''}",
            f"# {self.samples} samples; residuals: force rms {self.force_residual_rms:.3g} N "
            f"(max {self.force_residual_max:.3g} N), torque rms "
            f"{self.torque_residual_rms:.3g} N m (max {self.torque_residual_max:.3g} N m)",
            "[sensor]",
            f"bias_force = {vector(self.bias_force)}    # N, sensor frame",
            f"bias_torque = {vector(self.bias_torque)}    # N m, sensor frame",
            "",
            "[fingertip_load]",
            f"mass = {self.mass:.9g}    # kg, standard error {self.mass_std:.2g} kg",
            f"center_of_mass = {vector(self.center_of_mass)}    # m, sensor frame, standard "
            f"errors {vector(self.center_of_mass_std)} m",
            f"gravity = {vector(self.gravity)}    # m/s^2, world frame",
            "",
        ])


def calibrate_gravity(log, gravity=STANDARD_GRAVITY, **read_options) -> GravityCalibration:
    """Fit the sensor bias and the fingertip's mass and centre of mass by least squares.

    Parameters
    ----------
    log : str, Path or WrenchLog
        Wrenches recorded at rest in free space at several orientations, with the pose
        stream giving each sample's orientation (a CSV log or ROS bag as
        :func:`~.log_files.read_log` reads it, or a log already read).
    gravity : array_like (3,)
        Gravity in the world frame (m/s^2).
    **read_options
        :func:`~.log_files.read_log`'s: CSV units or bag topics.

    Returns
    -------
    GravityCalibration

    Raises
    ------
    ParameterError
        For a log without a pose, or orientations that leave the mass or the centre of
        mass undetermined.
    """
    log = as_log(log, **read_options)
    g = np.asarray(gravity, dtype=float)
    if g.shape != (3,) or not np.all(np.isfinite(g)) or not np.linalg.norm(g) > 0:
        raise ParameterError(f"gravity: expected a non-zero 3-vector in m/s^2, got {gravity!r}")
    if not log.has_pose:
        raise ParameterError(f"{log.source}: the gravity calibration needs each sample's "
                             "orientation: expected pose columns px, py, pz, qw, qx, qy, qz")
    g_s = np.einsum("nji,j->ni", log.rotation, g)
    n = len(log)
    eye = np.broadcast_to(np.eye(3), (n, 3, 3))
    force_rows = np.concatenate([g_s[:, :, None], eye], axis=2).reshape(3 * n, 4)
    torque_rows = np.concatenate([-_skew(g_s), eye], axis=2).reshape(3 * n, 6)
    x, f_res, f_cov = _solve(force_rows, log.force.ravel(), log.source,
                             "the mass: record at least two orientations that put gravity along "
                             "different sensor axes (turning about the vertical does not)")
    y, t_res, t_cov = _solve(torque_rows, log.torque.ravel(), log.source,
                             "the centre of mass: record at least three orientations whose "
                             "gravity in the sensor frame is not on one line")
    mass, moment = float(x[0]), y[:3]
    if not mass > 0:
        raise ParameterError(f"{log.source}: the fitted mass is {mass:.3g} kg, expected > 0: "
                             "are the forces the ones the environment exerts on the fingertip?")
    # Delta method: c = h / m with h and m from independent fits.
    com = moment / mass
    com_var = np.diag(t_cov)[:3] / mass**2 + com**2 * f_cov[0, 0] / mass**2
    f_norm = np.linalg.norm(f_res.reshape(n, 3), axis=1)
    t_norm = np.linalg.norm(t_res.reshape(n, 3), axis=1)
    return GravityCalibration(
        bias_force=x[1:], bias_torque=y[3:], mass=mass, center_of_mass=com, gravity=g,
        force_residual_rms=float(np.sqrt(np.mean(f_norm**2))),
        force_residual_max=float(f_norm.max()),
        torque_residual_rms=float(np.sqrt(np.mean(t_norm**2))),
        torque_residual_max=float(t_norm.max()), mass_std=math.sqrt(f_cov[0, 0]),
        center_of_mass_std=np.sqrt(com_var), samples=n)


def _skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices (N, 3, 3): ``_skew(a) @ b == a x b``."""
    zero = np.zeros(len(v))
    x, y, z = v.T
    return np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1),
                     np.stack([-y, x, zero], -1)], -2)


def _solve(a: np.ndarray, b: np.ndarray, source: str, needs: str):
    """Least-squares ``x`` of ``a x = b``, its residuals and its covariance.

    The covariance comes from the residuals' scatter; a rank-deficient ``a`` raises
    ParameterError saying what ``needs``."""
    scale = np.linalg.norm(a, axis=0)
    x, _, _, sv = np.linalg.lstsq(a / scale, b, rcond=None)
    if len(sv) < a.shape[1] or sv[-1] < _RANK_TOL * sv[0]:
        raise ParameterError(f"{source}: the orientations leave undetermined {needs}")
    x = x / scale
    residual = b - a @ x
    dof = max(len(b) - a.shape[1], 1)
    cov = np.linalg.inv(a.T @ a) * float(residual @ residual) / dof
    return x, residual, cov
