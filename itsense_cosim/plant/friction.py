"""LuGre friction with normal-force scaling, and its elasto-plastic anti-drift variant.

The bristle state ``z`` (m) is a vector in the tangent plane (one component for a planar
contact, two or three for a spatial one), ``v`` the slip velocity (m/s) in the same
coordinates, ``fn`` the normal force (N). With the Stribeck curve per unit normal force::

    g(v) = mu_c + (mu_s - mu_c) exp(-(|v| / v_s)^2)

the LuGre model (Canudas de Wit, Olsson, Astrom & Lischinsky, IEEE TAC 40(3), 1995) reads::

    z' = v - alpha(z, v) sigma0 |v| z / g(v)
    F  = fn (sigma0 z + sigma1 exp(-(|v| / v_d)^2) z' + sigma2 v)

where ``F`` is the force the surface exerts *against* the motion (the body feels ``-F``),
``sigma0`` (1/m), ``sigma1`` (s/m) and ``sigma2`` (s/m) are per unit normal force, so the
friction vanishes with the normal force and the presliding displacement ``mu_s / sigma0``
does not depend on it. The velocity-dependent bristle damping (``v_d``) is the usual way to
keep the model passive (Astrom & Canudas de Wit, IEEE CSM 28(6), 2008) without the large
viscous term ``sigma2 > sigma1 (mu_s - mu_c) / mu_c`` a constant ``sigma1`` would need.

``alpha = 1`` is plain LuGre. Plain LuGre drifts: an oscillating tangential load below the
breakaway force makes the bristle creep a little every cycle. The elasto-plastic variant
(Dupont, Hayward, Armstrong & Altpeter, IEEE TAC 47(5), 2002) makes the bristle purely
elastic (``alpha = 0``) while ``|z|`` is below a breakaway displacement ``z_ba`` or while it
is being unloaded (``z . v <= 0``), and blends to LuGre with a half sine up to the sliding
deflection ``z_ss = g(v) / sigma0``. Here ``z_ba = breakaway_ratio * mu_c / sigma0``, which
is below ``z_ss`` for every speed because ``g >= mu_c``.

``|v|`` is smoothed as ``sqrt(v.v + eps^2)`` with ``eps`` = :data:`SPEED_EPS` = 1e-6 m/s:
it keeps the Jacobian finite at ``v = 0`` (the integrators need it) and, being a thousandth
of a typical Stribeck velocity, changes sliding friction by nothing measurable; in sticking
it allows a creep of at most ``eps`` (1 um/s), far below what the loop or the sensor see.

Spin friction. A soft contact also resists the relative spin ``w`` (rad/s) about its
normal. :func:`spin_coefficients` turns the coefficients above into those of a torsional
bristle ``z`` (rad) for the same :func:`lugre` call, taking the bristles spread over a
circular Hertz patch of radius ``a``, pressure ``p(r) = p0 sqrt(1 - r^2 / a^2)``, each point
of the patch slipping at ``r w``:

- sliding torque: ``integral mu p r dA = mu fn (3 pi / 16) a`` (Coulomb spin torque of a
  Hertz contact in full slip; Johnson, Contact Mechanics, Cambridge University Press 1985,
  torsion of a Hertz contact, after Lubkin, J. Appl. Mech. 18, 1951), so the friction
  coefficients are scaled by the arm ``(3 pi / 16) a`` and the velocities divided by it;
- presliding stiffness: ``integral sigma0 p r^2 dA = sigma0 fn (2 / 5) a^2`` (N m/rad), the
  stiffness of bristles with ``sigma0`` per unit normal force under a Hertz pressure, so
  ``sigma0, sigma1, sigma2`` are scaled by ``(2 / 5) a^2``.

In steady spinning the torque is then ``fn (3 pi / 16) a g((3 pi / 16) a |w|)``.

Everything here is written for CasADi expressions (SX, MX or DM); evaluate numerically by
wrapping it in a ``ca.Function``, as :mod:`~itsense_cosim.plant.mass_spring` does.
"""

import math
from typing import NamedTuple

import casadi as ca

from ..errors import ParameterError
from .parameters import Parameter, Relation

__all__ = [
    "SPEED_EPS",
    "FRICTION_MODELS",
    "FrictionCoefficients",
    "friction_parameters",
    "friction_relations",
    "spin_parameters",
    "spin_coefficients",
    "HERTZ_SPIN_ARM",
    "HERTZ_SPIN_GYRATION",
    "stribeck",
    "bristle_rate",
    "lugre",
]

SPEED_EPS = 1e-6
"""Smoothing speed (m/s) of ``|v|``; see the module docstring."""

_BRISTLE_EPS = 1e-12
"""Smoothing length (m) of ``|z|`` in the elasto-plastic blend: far below any deflection."""

FRICTION_MODELS = ("lugre", "elastoplastic")

HERTZ_SPIN_ARM = 3.0 * math.pi / 16.0
"""Coulomb spin torque of a Hertz patch of radius ``a`` over ``mu fn a`` (1)."""

HERTZ_SPIN_GYRATION = 2.0 / 5.0
"""Pressure-weighted mean of ``r^2`` over a Hertz patch, over ``a^2`` (1)."""


class FrictionCoefficients(NamedTuple):
    """Coefficients of :func:`lugre` (floats or CasADi symbols).

    Attributes
    ----------
    mu_c, mu_s : Coulomb and static friction coefficients (1), ``mu_s >= mu_c > 0``.
    v_s : Stribeck velocity (m/s).
    sigma0 : bristle stiffness per unit normal force (1/m).
    sigma1 : bristle damping per unit normal force (s/m).
    sigma2 : viscous friction per unit normal force (s/m).
    v_d : speed (m/s) over which the bristle damping fades; ``inf`` keeps it constant.
    breakaway_ratio : ``z_ba`` as a fraction of ``mu_c / sigma0`` (elasto-plastic only).
    """

    mu_c: object
    mu_s: object
    v_s: object
    sigma0: object
    sigma1: object
    sigma2: object
    v_d: object = math.inf
    breakaway_ratio: object = 0.7


def friction_parameters(prefix: str = "friction") -> list[Parameter]:
    """The finger-pad friction parameters with their defaults and reasoning.

    ``prefix`` starts their names.

    Returns
    -------
    list of Parameter
        Named ``{prefix}_mu_c``, ``{prefix}_mu_s``, ``{prefix}_v_s``, ``{prefix}_sigma0``,
        ``{prefix}_sigma1``, ``{prefix}_sigma2``, ``{prefix}_v_d``,
        ``{prefix}_breakaway_ratio``, in the order of :class:`FrictionCoefficients`.
    """
    return [
        Parameter(f"{prefix}_mu_c", "1", 0.7, 0.0, math.inf,
                  "Coulomb (kinetic) friction coefficient of the finger pad; 20 % below "
                  "mu_s, inside the 10-30 % reported for pads on rigid objects.",
                  lower_inclusive=False),
        Parameter(f"{prefix}_mu_s", "1", 0.9, 0.0, math.inf,
                  "Static friction coefficient; finger pads on rigid objects measure "
                  "about 0.6-1.0.", lower_inclusive=False),
        Parameter(f"{prefix}_v_s", "m/s", 1e-3, 0.0, math.inf,
                  "Stribeck velocity: the friction falls from static to kinetic over about "
                  "1 mm/s, as in Canudas de Wit et al. 1995 (Table I).",
                  lower_inclusive=False),
        Parameter(f"{prefix}_sigma0", "1/m", 4500.0, 0.0, math.inf,
                  "Bristle stiffness per unit normal force: presliding displacement "
                  "mu_s/sigma0 = 0.2 mm, the order of the tangential compliance of a "
                  "rubber-skinned fingertip.", lower_inclusive=False),
        Parameter(f"{prefix}_sigma1", "s/m", 10.0, 0.0, math.inf,
                  "Bristle damping per unit normal force: 2 sqrt(sigma0 m / fn) = 13 s/m "
                  "is critical for m = 10 g at fn = 1 N; 10 s/m gives a damping ratio near "
                  "0.75 for the presliding mode."),
        Parameter(f"{prefix}_sigma2", "s/m", 0.1, 0.0, math.inf,
                  "Viscous friction per unit normal force: 0.1 s/m adds 1 % of fn at "
                  "0.1 m/s, small against Coulomb friction as on a dry pad."),
        Parameter(f"{prefix}_v_d", "m/s", 1e-3, 0.0, math.inf,
                  "Speed over which the bristle damping fades (sigma1 exp(-(v/v_d)^2)); "
                  "equal to v_s, which keeps the model passive with a small sigma2.",
                  lower_inclusive=False),
        Parameter(f"{prefix}_breakaway_ratio", "1", 0.7, 0.0, 1.0,
                  "Elasto-plastic breakaway displacement as a fraction of mu_c/sigma0: "
                  "below it the bristle is purely elastic (no drift). Dupont et al. 2002 "
                  "only need it below 1.", lower_inclusive=False),
    ]


def spin_parameters(prefix: str = "friction") -> list[Parameter]:
    """The contact patch radius that sets the spin friction (see the module docstring).

    ``prefix`` starts its name, ``{prefix}_patch_radius``.
    """
    return [Parameter(f"{prefix}_patch_radius", "m", 3e-3, 0.0, math.inf,
                      "Radius a of the contact patch for spin friction (Coulomb spin torque "
                      "mu_c fn (3 pi / 16) a): about 3 mm for a rubber-skinned fingertip of "
                      "10 mm radius at 1 N (a patch of some 30 mm^2), the skin that sigma0's "
                      "0.2 mm presliding displacement describes.", lower_inclusive=False)]


def spin_coefficients(c: FrictionCoefficients, patch_radius) -> FrictionCoefficients:
    """Torsional coefficients for :func:`lugre` on a spin rate (rad/s) and bristle (rad).

    Parameters
    ----------
    c : FrictionCoefficients
        The translational coefficients of the contact.
    patch_radius : float or casadi expression
        Contact patch radius ``a`` (m).

    Returns
    -------
    FrictionCoefficients
        ``mu_c, mu_s`` in m (torque per unit normal force), ``v_s, v_d`` in rad/s,
        ``sigma0`` in m/rad, ``sigma1, sigma2`` in m s/rad; ``lugre`` then returns the
        bristle rate (rad/s) and the spin friction torque (N m) against the spin.
    """
    arm = HERTZ_SPIN_ARM * patch_radius
    gyration = HERTZ_SPIN_GYRATION * patch_radius**2
    return FrictionCoefficients(c.mu_c * arm, c.mu_s * arm, c.v_s / arm, c.sigma0 * gyration,
                                c.sigma1 * gyration, c.sigma2 * gyration, c.v_d / arm,
                                c.breakaway_ratio)


def friction_relations(prefix: str = "friction") -> list[Relation]:
    """``mu_s >= mu_c``: stiction is at least the kinetic friction.

    ``prefix`` starts the parameters' names, as for :func:`friction_parameters`.
    """
    return [Relation(f"{prefix}_mu_s", f"{prefix}_mu_c", "static friction >= Coulomb")]


def _speed(v, eps):
    return ca.sqrt(ca.dot(v, v) + eps**2)


def stribeck(speed, c: FrictionCoefficients):
    """Sliding friction per unit normal force ``g(|v|)`` (1) at slip ``speed`` (m/s).

    ``c`` holds the friction coefficients (:class:`FrictionCoefficients`).
    """
    return c.mu_c + (c.mu_s - c.mu_c) * ca.exp(-((speed / c.v_s) ** 2))


_SINE_TERMS = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(12))
"""Taylor coefficients of sin up to x^23: within 4e-16 of it on [-pi/2, pi/2]."""


def _half_wave_sine(x):
    """``sin(x)`` for ``x`` clamped to [-pi/2, pi/2], as a polynomial (Estrin's scheme).

    The elasto-plastic blend needs the sine only between ``z_ba`` and ``z_ss``, but an SX
    ``if_else`` evaluates both branches, so libm's sin would run at every evaluation of the
    right-hand side. The polynomial is the same arithmetic in
    CasADi's virtual machine and in the compiled loop; clamped, it stays finite (and so do
    its derivatives) where the blend is not used.
    """
    x = ca.fmin(ca.fmax(x, -0.5 * math.pi), 0.5 * math.pi)
    x2 = x * x
    x4 = x2 * x2
    x8 = x4 * x4
    pairs = [a + b * x2 for a, b in zip(_SINE_TERMS[::2], _SINE_TERMS[1::2], strict=True)]
    quads = [a + b * x4 for a, b in zip(pairs[::2], pairs[1::2], strict=True)]
    return x * (quads[0] + quads[1] * x8 + quads[2] * (x8 * x8))


def _plasticity(z, v, speed, g, c: FrictionCoefficients):
    """Dupont's alpha(z, v) in [0, 1]; zero while the bristle is elastic."""
    z_abs = ca.sqrt(ca.dot(z, z) + _BRISTLE_EPS**2)
    z_ss = g / c.sigma0
    z_ba = c.breakaway_ratio * c.mu_c / c.sigma0
    blend = 0.5 * _half_wave_sine(ca.pi * (z_abs - 0.5 * (z_ss + z_ba)) / (z_ss - z_ba)) + 0.5
    magnitude = ca.if_else(z_abs <= z_ba, 0.0, ca.if_else(z_abs >= z_ss, 1.0, blend))
    return ca.if_else(ca.dot(z, v) > 0, magnitude, 0.0)


def bristle_rate(z, v, c: FrictionCoefficients, model: str = "elastoplastic",
                 eps: float = SPEED_EPS):
    """The bristle dynamics ``z'`` (m/s) for bristle ``z`` (m) and slip ``v`` (m/s).

    Parameters
    ----------
    z : casadi expression, shape (k, 1)
        Bristle deflection (m) in tangent-plane coordinates.
    v : casadi expression, shape (k, 1)
        Slip velocity (m/s) of the body relative to the surface, same coordinates.
    c : FrictionCoefficients
        Coefficients (floats or symbols).
    model : {"elastoplastic", "lugre"}
        Anti-drift variant or plain LuGre.
    eps : float
        Smoothing speed of ``|v|`` (m/s).
    """
    if model not in FRICTION_MODELS:
        raise ParameterError(f"model: expected one of {FRICTION_MODELS}, got {model!r}")
    speed = _speed(v, eps)
    g = stribeck(speed, c)
    alpha = 1.0 if model == "lugre" else _plasticity(z, v, speed, g, c)
    return v - alpha * c.sigma0 * speed / g * z


def lugre(z, v, fn, c: FrictionCoefficients, model: str = "elastoplastic",
          eps: float = SPEED_EPS):
    """Bristle rate and friction force of the (elasto-plastic) LuGre model.

    Parameters
    ----------
    z, v, c, model, eps
        As for :func:`bristle_rate`.
    fn : casadi expression
        Normal force (N), ``>= 0``.

    Returns
    -------
    zdot : casadi expression, shape (k, 1)
        Bristle rate (m/s).
    force : casadi expression, shape (k, 1)
        Friction force (N) against the motion: the body feels ``-force``.
    """
    zdot = bristle_rate(z, v, c, model, eps)
    speed = _speed(v, eps)
    damping = c.sigma1 * ca.exp(-((speed / c.v_d) ** 2))
    force = fn * (c.sigma0 * z + damping * zdot + c.sigma2 * v)
    return zdot, force
