"""Stick-slip of the Canudas de Wit mass-spring: linear prediction against simulation.

Linearised sliding. A mass ``m`` dragged through a spring ``k`` at speed ``V > 0`` against
LuGre friction (normal force ``fn``) slides steadily with ``v = V``, bristle
``z = g(V) / sigma0`` and friction ``F = fn (g(V) + sigma2 V)`` (``g`` the Stribeck curve per
unit normal force, ``sigma`` per unit normal force as in :mod:`itsense_cosim.plant.friction`).
Write ``a = sigma0 V / g``, ``b = V g' / g`` and ``F' = g' + sigma2``. Since
``d/dv (|v| / g) = (1 - b) / g`` at ``V``, the bristle obeys ``dz' = b dv - a dz``; with
``dF = fn (sigma0 dz + sigma1 dz' + sigma2 dv)`` and ``m dv' = k ds - dF``, ``ds' = -dv``:

    m s^3 + (m a + fn (sigma2 + b sigma1)) s^2 + (k + fn a F') s + k a = 0

(the FIELD-NOTES form for ``fn = 1``; ``sigma1`` is the damping at ``V``,
``sigma1 exp(-(V / v_d)^2)``, whose own slope multiplies ``z' = 0``). Routh-Hurwitz: with
``c2 = fn (sigma2 + b sigma1)`` sliding is stable iff ``m a + c2 > 0``, ``k + fn a F' > 0``
and ``c2 k + (m a + c2) fn a F' > 0``, which bounds the stiffness (:func:`stable_stiffness`).

Bistability. The linear test is local. From rest the mass first sticks, and the slip that
follows swings the velocity by about ``(Fs - Fc) / sqrt(k m)`` around ``V``: if the swing
reaches zero the mass sticks again and a stick-slip cycle is entered although steady sliding
is stable (Table I itself, k = 2 N/m, V = 0.1 m/s, is such a point).
:mod:`~itsense_cosim.design.stick_slip_prediction` predicts the three regimes (sliding,
bistable, stick-slip) and :mod:`~itsense_cosim.design.stick_slip_map` maps them against
simulation.
"""

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .._checks import finite_array
from ..errors import ParameterError
from ..plant.friction import FrictionCoefficients
from ..plant.mass_spring import mass_spring_lugre

__all__ = ["sliding_characteristic", "sliding_poles", "stable_stiffness",
           "critical_velocity", "sticks_again", "StickSlipRun", "simulate_drag",
           "table_i_coefficients"]

_STICK_FRACTION = 0.1
"""A run sticks when the velocity falls below this fraction of V in its last half."""


def table_i_coefficients() -> FrictionCoefficients:
    """The benchmark's friction (Canudas de Wit et al. 1995, Table I), per newton."""
    b = mass_spring_lugre()
    return FrictionCoefficients(*(b.parameters[f"friction_{f}"].default
                                  for f in FrictionCoefficients._fields))


def _linear_terms(velocity, c, fn):
    v = float(finite_array("velocity", velocity, ()))
    if v <= 0:
        raise ParameterError(f"velocity: expected a sliding speed > 0 m/s, got {v!r}")
    e = math.exp(-((v / c.v_s) ** 2))
    g = c.mu_c + (c.mu_s - c.mu_c) * e
    dg = -2.0 * (c.mu_s - c.mu_c) * v / c.v_s**2 * e
    a = c.sigma0 * v / g
    b = v * dg / g
    sigma1 = c.sigma1 * math.exp(-((v / c.v_d) ** 2))
    return a, fn * (c.sigma2 + b * sigma1), fn * a * (dg + c.sigma2)


def sliding_characteristic(mass: float, stiffness: float, velocity: float,
                           coeffs: FrictionCoefficients, normal_force: float = 1.0):
    """Coefficients ``(a3, a2, a1, a0)`` of the sliding characteristic polynomial.

    Parameters
    ----------
    mass : float
        Sliding mass (kg).
    stiffness : float
        Drive spring (N/m).
    velocity : float
        Drive speed V (m/s), > 0.
    coeffs : FrictionCoefficients
        Friction per unit normal force.
    normal_force : float
        Normal force (N); 1 for the benchmark, whose coefficients are forces.
    """
    a, c2, a_df = _linear_terms(velocity, coeffs, normal_force)
    return np.array([mass, mass * a + c2, stiffness + a_df, stiffness * a])


def sliding_poles(mass: float, stiffness: float, velocity: float,
                  coeffs: FrictionCoefficients, normal_force: float = 1.0) -> np.ndarray:
    """Poles (1/s) of steady sliding (see the module docstring).

    Parameters
    ----------
    mass : float
        Sliding mass (kg).
    stiffness : float
        Drive spring (N/m).
    velocity : float
        Drive speed V (m/s), > 0.
    coeffs : FrictionCoefficients
        Friction per unit normal force.
    normal_force : float
        Normal force (N); 1 for the benchmark, whose coefficients are forces.

    Returns
    -------
    numpy.ndarray
        The three roots of :func:`sliding_characteristic` (1/s).
    """
    return np.roots(sliding_characteristic(mass, stiffness, velocity, coeffs, normal_force))


def stable_stiffness(mass: float, velocity: float, coeffs: FrictionCoefficients,
                     normal_force: float = 1.0) -> tuple:
    """Interval ``(k_low, k_high)`` (N/m) of drive stiffness with stable steady sliding.

    ``k_low`` is the critical stiffness when the friction adds damping (``c2 > 0``); when
    it removes damping (``c2 <= 0``) stability needs a spring *below* ``k_high``. An empty
    interval, returned as ``(inf, inf)``, means sliding at ``velocity`` is unstable for any k.

    Parameters
    ----------
    mass : float
        Sliding mass (kg).
    velocity : float
        Drive speed V (m/s), > 0.
    coeffs : FrictionCoefficients
        Friction per unit normal force.
    normal_force : float
        Normal force (N); 1 for the benchmark, whose coefficients are forces.
    """
    a, c2, a_df = _linear_terms(velocity, coeffs, normal_force)
    a2 = mass * a + c2
    if a2 <= 0:
        return (math.inf, math.inf)
    # Hurwitz: k + a_df > 0 and c2 k + a2 a_df > 0 (the latter is the binding one for c2 > 0)
    low = max(0.0, -a_df)
    if c2 > 0:
        return (max(low, -a2 * a_df / c2), math.inf)
    if c2 == 0:
        return (low, math.inf) if a_df > 0 else (math.inf, math.inf)
    high = a2 * a_df / -c2
    return (low, high) if high > low else (math.inf, math.inf)


def critical_velocity(mass: float, stiffness: float, coeffs: FrictionCoefficients,
                      normal_force: float = 1.0, v_range=(1e-6, 10.0)) -> float:
    """Smallest speed (m/s) above which steady sliding is stable up to ``v_range[1]``.

    Returns ``v_range[0]`` when sliding is stable over the whole range, ``inf`` when it is
    unstable at its top.

    Parameters
    ----------
    mass : float
        Sliding mass (kg).
    stiffness : float
        Drive spring (N/m).
    coeffs : FrictionCoefficients
        Friction per unit normal force.
    normal_force : float
        Normal force (N); 1 for the benchmark, whose coefficients are forces.
    v_range : tuple of float
        The speeds (m/s) searched, ``(low, high)``, 0 < low < high.
    """
    def growth(v):
        return sliding_poles(mass, stiffness, v, coeffs, normal_force).real.max()

    vs = np.geomspace(*v_range, 400)
    unstable = np.array([growth(v) >= 0 for v in vs])
    if unstable[-1]:
        return math.inf
    if not unstable.any():
        return float(vs[0])
    i = int(np.flatnonzero(unstable)[-1])
    lo, hi = vs[i], vs[i + 1]
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if growth(mid) >= 0 else (lo, mid)
    return hi


def sticks_again(mass: float, stiffness: float, velocity: float,
                 coeffs: FrictionCoefficients, normal_force: float = 1.0) -> bool:
    """Whether the first slip from rest ends in a new stick (the global test).

    At breakaway the spring force is ``Fs`` and the mass at rest. During the slip, with the
    friction at its kinetic value plus viscous friction (``g = mu_c`` once ``|v| >> v_s``,
    the bristle in its steady state), the relative velocity ``w = v - V`` obeys
    ``m w'' + fn sigma2 w' + k w = 0`` with ``w(0) = -V`` and ``w'(0) = fn (mu_s - mu_c) / m``.
    Its first extremum is a maximum; the mass sticks again if the minimum half a damped
    period later reaches ``w = -V`` (zero velocity). Without damping it always does, as in
    the ideal cycle of :func:`~itsense_cosim.plant.ideal_stick_slip`. The Stribeck dip and
    the bristle dynamics are neglected, so the test is approximate near its boundary.

    Parameters
    ----------
    mass : float
        Sliding mass (kg).
    stiffness : float
        Drive spring (N/m).
    velocity : float
        Drive speed V (m/s), > 0.
    coeffs : FrictionCoefficients
        Friction per unit normal force.
    normal_force : float
        Normal force (N); 1 for the benchmark, whose coefficients are forces.
    """
    v = float(finite_array("velocity", velocity, ()))
    omega = math.sqrt(stiffness / mass)
    zeta = normal_force * coeffs.sigma2 / (2.0 * math.sqrt(stiffness * mass))
    if zeta >= 1.0:
        return False
    wd = omega * math.sqrt(1.0 - zeta**2)
    decay = zeta * omega
    a = -v
    b = (normal_force * (coeffs.mu_s - coeffs.mu_c) / mass + decay * a) / wd
    # w' = 0 where (b wd - decay a) cos(wd t) = (a wd + decay b) sin(wd t)
    t1 = math.atan2(b * wd - decay * a, a * wd + decay * b) % math.pi / wd
    t2 = t1 + math.pi / wd
    w2 = math.exp(-decay * t2) * (a * math.cos(wd * t2) + b * math.sin(wd * t2))
    return w2 <= -v


@dataclass(frozen=True)
class StickSlipRun:
    """A simulated drag and what was measured on its last half.

    Attributes
    ----------
    t : numpy.ndarray
        Times (s).
    x : numpy.ndarray, shape (len(t), 3)
        States (spring elongation m, velocity m/s, bristle m).
    sticks : bool
        The velocity fell below 10 % of V in the last half (a stick phase).
    period : float
        Mean time (s) between stick onsets in the last half; nan when fewer than two
        cycles were seen there (then ``sticks`` may still be True).
    force_min, force_max : float
        Spring force range (N) over the last half.
    """

    t: np.ndarray
    x: np.ndarray
    sticks: bool
    period: float
    force_min: float
    force_max: float


def _measure(t, x, stiffness, velocity):
    v = x[:, 1]
    last_half = t >= t[-1] / 2
    sticks = bool(v[last_half].min() < _STICK_FRACTION * velocity)
    slow = v < _STICK_FRACTION * velocity
    onsets = t[1:][slow[1:] & ~slow[:-1] & last_half[1:]]
    period = float(np.diff(onsets).mean()) if onsets.size >= 3 else math.nan
    force = stiffness * x[last_half, 0]
    return sticks, period, float(force.min()), float(force.max())


def simulate_drag(stiffness: float, velocity: float, horizon: float, x0=None,
                  n_samples: int = 4001, model: str = "lugre", **overrides) -> StickSlipRun:
    """Simulate the benchmark (CVODES, rtol 1e-7) from ``x0`` (rest if None).

    Parameters
    ----------
    stiffness, velocity : float
        Drive spring (N/m) and speed (m/s).
    horizon : float
        Simulated time (s).
    x0 : array_like, optional
        Initial (spring elongation m, velocity m/s, bristle m); rest ``(0, 0, 0)`` if None.
    n_samples : int
        Output samples over the horizon.
    model : {"lugre", "elastoplastic"}
        The friction model of the mass-spring benchmark.
    **overrides
        Other benchmark parameters, e.g. ``mass=2.0``.
    """
    bench, integ = _integrator_for(model, int(n_samples))
    p = bench.param_vector(spring_stiffness=stiffness, drive_velocity=velocity, **overrides)
    return _run(integ, p, stiffness, velocity, horizon, x0, int(n_samples))


@functools.lru_cache(maxsize=8)
def _integrator_for(model, n_samples):
    """CVODES over a horizon scaled to [0, 1], so one object serves every horizon."""
    bench = mass_spring_lugre(model)
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", len(bench.parameters))
    horizon = ca.SX.sym("horizon")
    grid = np.linspace(0.0, 1.0, n_samples)[1:]
    dae = {"x": x, "p": ca.vertcat(horizon, p), "ode": horizon * bench.rhs(x, 0.0, p)}
    opts = {"reltol": 1e-7, "abstol": 1e-10, "max_num_steps": 10**7}
    return bench, ca.integrator("drag", "cvodes", dae, 0.0, grid, opts)


def _run(integ, p, stiffness, velocity, horizon, x0, n_samples):
    t_end = float(finite_array("horizon", horizon, ()))
    if t_end <= 0:
        raise ParameterError(f"horizon: expected a simulated time > 0 s, got {t_end!r}")
    start = np.zeros(3) if x0 is None else finite_array("x0", x0, (3,))
    xs = np.asarray(integ(x0=start, p=np.concatenate([[t_end], p]))["xf"]).T
    x = np.vstack([start, xs])
    t = np.linspace(0.0, t_end, n_samples)
    return StickSlipRun(t, x, *_measure(t, x, stiffness, velocity))
