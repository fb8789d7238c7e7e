"""A spherical fingertip's centre (and radius) from contacts with a known point or plane.

With the sensor's pose ``(o, R)`` in each sample: pressed on a known point ``p`` the
contact lies at ``c = R^T (p - o)`` in the sensor frame, on the sphere ``|c - x| = r``;
pressed on a known plane ``n . y = d`` (``n`` the plane's unit normal towards the finger)
the sphere touches it, ``(R^T n) . x - r = d - n . o``. The plane is linear in ``(x, r)``;
the point is fitted geometrically (Gauss-Newton on the distances from the algebraic
solution). The pad's deformation under the pressing force is not modelled: press lightly.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from .log_files import as_log

__all__ = ["TipCalibration", "calibrate_tip"]

_RANK_TOL = 1e-6
_ITERATIONS = 50


@dataclass(frozen=True)
class TipCalibration:
    """A spherical fingertip in the sensor frame.

    Attributes
    ----------
    center : ndarray (3,)
        Centre (m).
    radius : float
        Radius (m): fitted, or the one given.
    radius_fitted : bool
        Whether the radius was estimated.
    residual_rms, residual_max : float
        Root-mean-square and largest distance residual (m).
    samples : int
        Samples in contact, fitted.
    skipped : int
        Samples not in contact (force at or below ``min_force``), left out.
    """

    center: np.ndarray
    radius: float
    radius_fitted: bool
    residual_rms: float
    residual_max: float
    samples: int
    skipped: int

    @property
    def spec(self) -> str:
        """The tip as ``sense`` and ``--tip`` read it."""
        return (f"sphere:radius={self.radius:.9g},center="
                + ",".join(f"{float(v):.9g}" for v in self.center))

    def to_toml(self, source: str = "") -> str:
        """The calibration as TOML, with the residuals as comments.

        ``[fingertip] tip = "<spec>"`` for :func:`~.log_replay.sense`, and the plant's
        ``tip_radius`` and ``tip_offset`` (the centre's x; a scenario's tip sits on the
        sensor's x axis) for a scenario's ``[plant]`` table. ``source``, the calibrated
        log's name, goes in the header comment.
        """
        return "\n".join([
            f"# itsense-cosim calibrate --kind tip{': ' + source if source else ''}",
            f"# {self.samples} samples in contact ({self.skipped} not, left out); distance "
            f"residuals rms {self.residual_rms:.3g} m (max {self.residual_max:.3g} m)",
            "[fingertip]",
            f'tip = "{self.spec}"',
            "",
            "[plant]",
            f"tip_radius = {self.radius:.9g}    # m{'' if self.radius_fitted else ', given'}",
            f"tip_offset = {float(self.center[0]):.9g}    # m; the centre's y and z: "
            f"{float(self.center[1]):.3g} m, {float(self.center[2]):.3g} m",
            "",
        ])


def calibrate_tip(log, radius: float, *, point=None, plane=None, fit_radius: bool = False,
                  min_force: float = 0.2, **read_options) -> TipCalibration:
    """Fit a spherical fingertip's centre (and with ``fit_radius`` its radius).

    Parameters
    ----------
    log : str, Path or WrenchLog
        Wrenches with a pose stream, pressing on the known point or plane.
    radius : float
        The fingertip's radius (m): kept, or the start of the fit with ``fit_radius``.
    point : array_like (3,), optional
        The known contact point (m, world frame).
    plane : (array_like (3,), float), optional
        The known plane ``n . y = d``: its normal towards the finger and ``d`` (m).
    fit_radius : bool
        Estimate the radius as well.
    min_force : float
        Force (N) a sample must exceed to count as in contact.
    **read_options
        :func:`~.log_files.read_log`'s: CSV units or bag topics.
    """
    log = as_log(log, **read_options)
    if (point is None) == (plane is None):
        raise ParameterError("calibrate_tip: expected one of point or plane")
    if not (isinstance(radius, (int, float)) and radius > 0):
        raise ParameterError(f"radius: expected a radius > 0 m, got {radius!r}")
    if not log.has_pose:
        raise ParameterError(f"{log.source}: the tip calibration needs the sensor pose: "
                             "expected pose columns px, py, pz, qw, qx, qy, qz")
    touching = np.linalg.norm(log.force, axis=1) > min_force
    if np.count_nonzero(touching) < 4:
        raise ParameterError(f"{log.source}: {np.count_nonzero(touching)} samples with a "
                             f"force above min_force {min_force:g} N, expected at least 4")
    origin, rotation = log.origin[touching], log.rotation[touching]
    if point is not None:
        contacts = np.einsum("nji,nj->ni", rotation, _vector("point", point) - origin)
        center, radius, residual = _sphere_through(contacts, float(radius), fit_radius,
                                                   log.source)
    else:
        center, radius, residual = _sphere_on_plane(origin, rotation, plane, float(radius),
                                                    fit_radius, log.source)
    return TipCalibration(center, radius, fit_radius, float(np.sqrt(np.mean(residual**2))),
                          float(np.abs(residual).max()), int(touching.sum()),
                          int((~touching).sum()))


def _vector(name, value) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ParameterError(f"{name}: expected 3 finite numbers (m), got {value!r}")
    return v


def _sphere_on_plane(origin, rotation, plane, radius, fit_radius, source):
    """Centre, radius and residuals (m) of the sphere touching ``plane`` in every pose."""
    try:
        normal, offset = plane
        normal, offset = _vector("plane normal", normal), float(offset)
    except (TypeError, ValueError):
        raise ParameterError(f"plane: expected (normal 3-vector, offset m), got {plane!r}") \
            from None
    normal = normal / np.linalg.norm(normal)
    a = np.einsum("nji,j->ni", rotation, normal)
    b = offset - origin @ normal
    if fit_radius:
        a = np.column_stack([a, -np.ones(len(a))])
    else:
        b = b + radius
    x = _lstsq(a, b, source, "the centre: press at orientations whose plane normals in "
                             "the sensor frame span all three directions")
    residual = a @ x - b
    return (x[:3], float(x[3]) if fit_radius else radius, residual)


def _sphere_through(points, radius, fit_radius, source):
    """Centre, radius and distance residuals (m) of the sphere through ``points``."""
    # Algebraic start: |c|^2 = 2 c . x + (r^2 - |x|^2), linear in x and that constant.
    a = np.column_stack([2 * points, np.ones(len(points))])
    start = _lstsq(a, np.sum(points**2, axis=1), source, "the centre: press at "
                   "orientations that place the point on the tip in all three directions")
    x = start[:3]
    r = float(np.sqrt(max(start[3] + x @ x, 0.0))) if fit_radius else radius
    for _ in range(_ITERATIONS):
        d = points - x
        dist = np.linalg.norm(d, axis=1)
        residual = dist - r
        jac = -d / dist[:, None]
        if fit_radius:
            jac = np.column_stack([jac, -np.ones(len(d))])
        step = np.linalg.lstsq(jac, -residual, rcond=None)[0]
        x = x + step[:3]
        r = r + (float(step[3]) if fit_radius else 0.0)
        if np.linalg.norm(step) < 1e-15:
            break
    return x, r, np.linalg.norm(points - x, axis=1) - r


def _lstsq(a, b, source, needs):
    scale = np.linalg.norm(a, axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    x, _, _, sv = np.linalg.lstsq(a / scale, b, rcond=None)
    if len(sv) < a.shape[1] or sv[-1] < _RANK_TOL * sv[0]:
        raise ParameterError(f"{source}: the poses leave undetermined {needs}")
    return x / scale
