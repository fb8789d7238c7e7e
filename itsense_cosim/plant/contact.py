"""Fingertip-object contact: geometry, penalty normal force, and their parameters.

Objects ("plane", "cylinder", "sphere", "ellipsoid", "quadric") and fingertips ("sphere",
"ellipsoid") are :mod:`itsense_cosim.geometry` surfaces whose radii and poses are SX
parameter symbols, so a scenario changes them without rebuilding the model. The object kind
is fixed when the model is built.

Object frame: position ``object_x, object_y, object_z`` (m), orientation
``Rz(object_yaw) Ry(object_pitch) Rx(object_roll)``. A plane's outward normal is the object
frame's +y (up, against the default gravity), a cylinder's axis its +z, an ellipsoid's
semi-axes lie along its axes. A general quadric is given directly in world coordinates as
``sign (r^T Q r + 2 p^T r - 1)``, the paper's eq. (6); its defaults describe the default
cylinder.

Contact geometry. For a sphere tip of radius R about centre c the penetration is exact:
``delta = R - d(c)`` with ``d`` the object's signed distance, the normal ``n`` the object's
outward normal at the point closest to c, the contact point (deepest point of the undeformed
tip, where the sensor sees the force act) ``c - R n``. For an ellipsoid tip, the deepest
point is the tip's support point in ``-n``; since ``n`` depends on that point, a fixed number
(:data:`ELLIPSOID_TIP_ITERATIONS`) of alternations "support point, then object normal at its
closest point" is used, which keeps the expression of fixed size. The alternation contracts
linearly, faster for a tip small against the object's radii of curvature: by about 0.2 per
step on a tilted ellipsoid, but only 0.46 along a cylinder's straight generators when its
axis is tilted against the fingertip; ten alternations leave 1e-7 m of contact-point error
there (5e-12 m on the ellipsoid) and under 1e-12 m of penetration error, which is second
order (``tests/test_plant_spatial.py``).

Normal force: Hunt & Crossley (ASME J. Appl. Mech. 42, 1975) with Hertz's exponent 3/2,
``fn = max(0, k delta^1.5 (1 + alpha delta'))`` for ``delta > 0`` and zero otherwise. The
force and its slope vanish continuously at first touch (no jump for the integrator), the
damping vanishes with the penetration (no sticky pull at separation), and the outer ``max``
removes the small pull Hunt-Crossley gives when separating faster than ``1 / alpha``.
"""

import math

import casadi as ca
import numpy as np

from .._checks import is_symbolic
from ..errors import ParameterError
from ..geometry import Cylinder, Ellipsoid, Plane, Quadric, Sphere
from .parameters import Parameter

__all__ = ["OBJECT_KINDS", "TIP_KINDS", "ELLIPSOID_TIP_ITERATIONS", "object_parameters",
           "tip_parameters", "contact_parameters", "object_surface", "object_rotation",
           "tip_surface", "contact_geometry", "normal_force", "DEFAULT_QUADRIC_SIGN"]

OBJECT_KINDS = ("plane", "cylinder", "sphere", "ellipsoid", "quadric")
TIP_KINDS = ("sphere", "ellipsoid")
ELLIPSOID_TIP_ITERATIONS = 10

# Placement of the default objects: the top of each lies 0.3 mm below the default fingertip
# (10 mm sphere) when the finger is at its nominal posture q = (-0.3, -1.2) rad, whose tip
# centre is at (0.0512, -0.0627) m, so the finger presses it from above.
_OBJECT_X, _OBJECT_Y = 0.051, -0.092
_RADIUS = 0.019  # the paper's 38 mm cylinder
_DEFAULT_CYLINDER = Cylinder(_RADIUS, (0.0, 0.0, 1.0), (_OBJECT_X, _OBJECT_Y, 0.0))
_DEFAULT_QUADRIC = _DEFAULT_CYLINDER.as_quadric()
DEFAULT_QUADRIC_SIGN = _DEFAULT_QUADRIC.sign
"""Sign of the default quadric's '= 1' form (its outside is where S > 0)."""


def _position(default_y):
    return [
        Parameter("object_x", "m", _OBJECT_X, -math.inf, math.inf,
                  "Object position (centre, axis point or plane point), world x."),
        Parameter("object_y", "m", default_y, -math.inf, math.inf,
                  "Object position, world y; the default puts its top just below the "
                  "default fingertip at the nominal posture."),
        Parameter("object_z", "m", 0.0, -math.inf, math.inf,
                  "Object position, world z (the finger's plane is z = 0)."),
    ]


def _orientation(names):
    return [Parameter(f"object_{n}", "rad", 0.0, -math.inf, math.inf,
                      f"Object orientation, {n} angle of Rz(yaw) Ry(pitch) Rx(roll).")
            for n in names]


def _radius():
    return Parameter("object_radius", "m", _RADIUS, 0.0, math.inf,
                     "Object radius: the paper's 38 mm diameter cylinder.",
                     lower_inclusive=False)


def object_parameters(kind: str) -> list[Parameter]:
    """Parameters of an object of ``kind`` (see the module docstring)."""
    if kind == "plane":
        return _position(_OBJECT_Y + _RADIUS) + _orientation(("yaw", "pitch", "roll"))
    if kind == "cylinder":
        return [_radius()] + _position(_OBJECT_Y) + _orientation(("yaw", "pitch", "roll"))
    if kind == "sphere":
        return [_radius()] + _position(_OBJECT_Y)
    if kind == "ellipsoid":
        axes = [Parameter(f"object_semi_axis_{a}", "m", v, 0.0, math.inf,
                          f"Object semi-axis along its {a} axis; the default is a cylinder-"
                          "sized oval seen from above.", lower_inclusive=False)
                for a, v in zip("xyz", (0.03, _RADIUS, 0.03), strict=True)]
        return axes + _position(_OBJECT_Y) + _orientation(("yaw", "pitch", "roll"))
    if kind == "quadric":
        q, p = np.asarray(_DEFAULT_QUADRIC.Q), np.asarray(_DEFAULT_QUADRIC.p)
        pars = [Parameter(f"object_q{i + 1}{j + 1}", "1/m^2", float(q[i, j]), -math.inf,
                          math.inf, "Quadric matrix entry (world frame); default: the "
                          "default cylinder.") for i, j in _QUADRIC_ENTRIES]
        pars += [Parameter(f"object_p{i + 1}", "1/m", float(p[i]), -math.inf, math.inf,
                           "Quadric linear coefficient (world frame); default: the default "
                           "cylinder.") for i in range(3)]
        return pars
    raise ParameterError(f"obj: expected one of {OBJECT_KINDS}, got {kind!r}")


_QUADRIC_ENTRIES = ((0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (0, 2))


def tip_parameters(kind: str) -> list[Parameter]:
    """Shape parameters of a fingertip of ``kind`` (of :data:`TIP_KINDS`).

    ``tip_offset`` places the tip's centre on the sensor x axis.
    """
    offset = Parameter("tip_offset", "m", 0.008, 0.0, math.inf,
                       "Tip centre distance from the sensor origin along the sensor x axis: "
                       "a hemispherical shell mounted on a Nano17-sized sensor.")
    if kind == "sphere":
        return [Parameter("tip_radius", "m", 0.010, 0.0, math.inf,
                          "Fingertip sphere radius; the literature uses 8.5-20 mm.",
                          lower_inclusive=False), offset]
    if kind == "ellipsoid":
        return [Parameter(f"tip_semi_axis_{a}", "m", v, 0.0, math.inf,
                          f"Fingertip semi-axis along the sensor {a} axis (a zero or negative "
                          "value would make the tip degenerate).", lower_inclusive=False)
                for a, v in zip("xyz", (0.012, 0.010, 0.010), strict=True)] + [offset]
    raise ParameterError(f"tip: expected a convex fingertip, one of {TIP_KINDS}, got {kind!r}")


def contact_parameters() -> list[Parameter]:
    """Hunt-Crossley normal-contact parameters."""
    return [
        Parameter("contact_stiffness", "N/m^1.5", 1e6, 0.0, math.inf,
                  "Hertzian stiffness k of fn = k delta^1.5: 0.1 mm at 1 N, a local "
                  "stiffness 1.5 k sqrt(delta) = 1.5e4 N/m there, as for a rigid plastic "
                  "fingertip on a rigid object.", lower_inclusive=False),
        Parameter("contact_damping", "s/m", 10.0, 0.0, math.inf,
                  "Hunt-Crossley dissipation alpha: damping alpha fn = 10 N s/m at 1 N, a "
                  "damping ratio near 0.3 for the contact mode of the default finger."),
    ]


def object_rotation(sym) -> ca.SX:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` from the object's angle symbols.

    ``sym`` gives the SX symbol of a plant parameter by name.
    """
    def rz(a):
        c, s = ca.cos(a), ca.sin(a)
        return ca.blockcat([[c, -s, 0], [s, c, 0], [0, 0, 1]])

    def ry(a):
        c, s = ca.cos(a), ca.sin(a)
        return ca.blockcat([[c, 0, s], [0, 1, 0], [-s, 0, c]])

    def rx(a):
        c, s = ca.cos(a), ca.sin(a)
        return ca.blockcat([[1, 0, 0], [0, c, -s], [0, s, c]])

    return ca.mtimes([rz(sym("object_yaw")), ry(sym("object_pitch")), rx(sym("object_roll"))])


def object_surface(kind: str, sym, quadric_sign: float = DEFAULT_QUADRIC_SIGN):
    """The object of ``kind`` as a geometry Surface of SX parameter symbols.

    Parameters
    ----------
    kind : str
        One of :data:`OBJECT_KINDS`.
    sym : callable
        ``sym(name)`` gives the SX symbol of the plant parameter ``name``.
    quadric_sign : float
        +1 or -1, the sign of a quadric object's ``= 1`` form that makes it positive outside.

    Returns
    -------
    itsense_cosim.geometry.Surface
    """
    if kind == "quadric":
        q = ca.SX(3, 3)
        for i, j in _QUADRIC_ENTRIES:
            q[i, j] = sym(f"object_q{i + 1}{j + 1}")
            q[j, i] = q[i, j]
        return Quadric(q, ca.vertcat(*(sym(f"object_p{i}") for i in (1, 2, 3))), quadric_sign)
    pos = ca.vertcat(sym("object_x"), sym("object_y"), sym("object_z"))
    if kind == "sphere":
        return Sphere(sym("object_radius"), pos)
    rot = object_rotation(sym)
    if kind == "plane":
        return Plane(rot[:, 1], pos)
    if kind == "cylinder":
        return Cylinder(sym("object_radius"), rot[:, 2], pos)
    if kind == "ellipsoid":
        axes = ca.vertcat(*(sym(f"object_semi_axis_{a}") for a in "xyz"))
        return Ellipsoid(axes, pos, rot)
    raise ParameterError(f"obj: expected one of {OBJECT_KINDS}, got {kind!r}")


def tip_surface(kind: str, sym, center, rotation):
    """The fingertip as a Surface about ``center`` with the sensor's ``rotation``.

    Parameters
    ----------
    kind : str
        One of :data:`TIP_KINDS`.
    sym
        As for :func:`object_surface`.
    center : casadi.SX
        Tip centre in world coordinates (m), shape (3, 1).
    rotation : casadi.SX
        Sensor orientation in the world, a 3 x 3 rotation matrix.

    Returns
    -------
    Sphere or Ellipsoid
    """
    if kind == "sphere":
        return Sphere(sym("tip_radius"), center)
    if kind == "ellipsoid":
        axes = [sym(f"tip_semi_axis_{a}") for a in "xyz"]
        return Ellipsoid(ca.vertcat(*axes) if is_symbolic(axes[0]) else axes, center, rotation)
    raise ParameterError(f"tip: expected a convex fingertip, one of {TIP_KINDS}, got {kind!r}")


def contact_geometry(tip, obj, center):
    """Deepest tip point, object outward normal there, and penetration (m).

    Parameters
    ----------
    tip : Sphere or Ellipsoid
        Fingertip surface (about ``center``).
    obj : Surface
        The object.
    center : SX (3, 1)
        Tip centre in world coordinates (m).

    Returns
    -------
    point : SX (3, 1)
        Contact point on the undeformed tip (m, world).
    normal : SX (3, 1)
        Object outward unit normal (world).
    penetration : SX
        ``> 0`` in contact, minus the gap otherwise (m).
    """
    normal = obj.closest_normal(center)
    if isinstance(tip, Sphere):
        point = center - tip.radius * normal
        return point, normal, tip.radius - obj.signed_distance(center)
    for _ in range(ELLIPSOID_TIP_ITERATIONS):
        point = tip.support_point(-normal)
        normal = obj.closest_normal(point)
    point = tip.support_point(-normal)
    return point, normal, -obj.signed_distance(point)


def normal_force(penetration, rate, stiffness, damping):
    """Hunt-Crossley normal force (N) for ``penetration`` (m) and its ``rate`` (m/s).

    Parameters
    ----------
    penetration : casadi.SX
        Penetration depth (m), positive in contact.
    rate : casadi.SX
        Its rate (m/s).
    stiffness : casadi.SX or float
        Hertzian stiffness ``k`` of ``fn = k delta^1.5`` (N/m^1.5).
    damping : casadi.SX or float
        Hunt-Crossley dissipation ``alpha`` (s/m).
    """
    # depth * sqrt(depth) is much cheaper than pow(depth, 1.5), the costliest call of the
    # right-hand side, but its derivative at zero depth is 0 * inf: a NaN in the Jacobians
    # of CVODES and ROS2. Under the square root, 1e-300 m makes it finite (1e-150 times
    # the stiffness) and changes no force above 1e-284 m of depth by one bit; a select
    # would do the same but keeps GCC from vectorising the lanes.
    depth = ca.fmax(penetration, 0.0)
    return ca.fmax(0.0, stiffness * depth * ca.sqrt(depth + 1e-300) * (1.0 + damping * rate))
