"""Serial-chain fingers: kinematic description and symbolic dynamics in CasADi SX.

Frames. The base frame is the world frame, the finger base at its origin. Link ``i`` has a
frame at its joint, rotated from the previous link frame by ``q_i`` about the joint axis
(given in the previous link frame); the link extends ``length`` along its own x axis to the
next joint. The six-axis sensor frame ``S`` (the paper's fingertip-base frame) sits at the end
of the last link with the last link's orientation: its x axis points distally along the link,
its z axis is the last joint axis for a planar finger, so the paper's contact coordinates
(y_c, z_c) of Fig. 4 correspond to (y, x) here.

Dynamics. Each link's centre of mass lies ``com`` along its x axis; its inertia about the
centre of mass is a symmetric 3 x 3 matrix in the link frame (principal moments, or a full
matrix with products of inertia). The Coriolis, centrifugal and gravity torques and the
columns of the mass matrix come from the recursive Newton-Euler algorithm (Luh, Walker &
Paul, ASME J. Dyn. Syst. Meas. Control 102, 1980; Featherstone, Rigid Body Dynamics
Algorithms, 2008, ch. 5) with every quantity in its link's frame: the expressions then hold
only the relative joint angles, where world-frame Jacobians carry ``sin^2 + cos^2`` terms
that CasADi cannot cancel, so the expressions are several times smaller than Lagrange's
equations differentiated by CasADi. A planar two-link and a spatial three-joint finger come
from the same code.
Joint parameters (series elasticity) are described here too and used by the finger model.
"""

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .._checks import finite_array
from ..errors import ParameterError
from ..geometry import rotation_matrix
from .parameters import Parameter, ParameterSet

__all__ = ["CHAINS", "Joint", "Link", "Chain", "ChainExpressions", "planar_two_link",
           "spatial_three_joint", "chain_parameters", "chain_expressions", "NOMINAL_Q",
           "NOMINAL_Q_SPATIAL", "Fingertip"]

NOMINAL_Q = (-0.3, -1.2)
"""Nominal posture (rad) of the planar finger: fingertip pointing down, just above the
default objects (0.3 mm gap)."""

NOMINAL_Q_SPATIAL = (0.0, -0.258, -1.257)
"""Nominal posture (rad) of :func:`spatial_three_joint`: no abduction, the default
ellipsoidal fingertip pointing down, its centre over the default objects' axis (x = 51 mm)
and 0.28 mm above them (its 12 mm semi-axis along the sensor x axis needs a flatter posture
than the planar finger's 10 mm sphere)."""

_INERTIA_ENTRIES = (("xx", 0, 0), ("yy", 1, 1), ("zz", 2, 2), ("xy", 0, 1), ("yz", 1, 2),
                    ("xz", 0, 2))


@dataclass(frozen=True)
class Joint:
    """A revolute joint driven through a series elasticity.

    Parameters
    ----------
    axis : tuple of 3 floats
        Joint axis in the previous link frame (normalised here).
    stiffness : float
        Torsional spring between actuator and link (N m/rad), > 0.
    damping : float
        Damper in parallel with the spring (N m s/rad), >= 0.
    actuator_inertia : float
        Rotor inertia reflected through the gearbox (kg m^2), > 0.
    driver_damping : float
        Rate feedback of the actuator's motor driver (N m s/rad), >= 0: the driver's own
        velocity loop, which runs at tens of kHz and so acts on the rotor rate without the
        control period's delay (modelled continuous). It damps the elastic modes, where the
        1 kHz controller's damping arrives a period late.
    limits : tuple of 2 floats, optional
        Lowest and highest link angle (rad) of the description (a URDF ``<limit>``); the
        dynamics do not enforce them, :class:`Chain` checks its ``nominal_q`` against them.
    """

    axis: tuple = (0.0, 0.0, 1.0)
    stiffness: float = 5.0
    damping: float = 0.005
    actuator_inertia: float = 5e-5
    driver_damping: float = 0.015
    limits: tuple | None = None

    def __post_init__(self):
        a = finite_array("axis", self.axis, (3,))
        if np.linalg.norm(a) == 0:
            raise ParameterError("axis: expected a non-zero direction, got [0, 0, 0]")
        object.__setattr__(self, "axis", tuple((a / np.linalg.norm(a)).tolist()))
        if self.limits is not None:
            low, high = finite_array("limits", self.limits, (2,)).tolist()
            if not low < high:
                raise ParameterError(f"limits: expected lower < upper (rad), got [{low:g}, "
                                     f"{high:g}]")
            object.__setattr__(self, "limits", (low, high))


@dataclass(frozen=True)
class Link:
    """A rigid link following a joint.

    Parameters
    ----------
    length : float
        Distance (m) along the link x axis to the next joint or the sensor, >= 0.
    mass : float
        Mass (kg), > 0.
    com : float
        Centre of mass (m) along the link x axis from the joint.
    inertia : 3 floats or 3 x 3 nested sequence
        Inertia (kg m^2) about the centre of mass in the link frame: three principal moments
        along the link axes, or the full symmetric positive definite matrix. Stored as the
        3 x 3 matrix (a tuple of rows).
    """

    length: float
    mass: float
    com: float
    inertia: tuple

    def __post_init__(self):
        raw = finite_array("inertia", self.inertia)
        if raw.shape not in ((3,), (3, 3)):
            raise ParameterError(f"inertia: expected 3 principal moments or a 3 x 3 matrix "
                                 f"(kg m^2), got shape {raw.shape}")
        matrix = np.diag(raw) if raw.ndim == 1 else raw
        if not np.allclose(matrix, matrix.T, rtol=1e-12, atol=0.0):
            raise ParameterError("inertia: expected a symmetric 3 x 3 matrix (kg m^2)")
        if np.linalg.eigvalsh(matrix).min() <= 0:
            raise ParameterError("inertia: expected a positive definite matrix (kg m^2), got "
                                 f"eigenvalues {np.linalg.eigvalsh(matrix).tolist()}")
        object.__setattr__(self, "inertia", tuple(tuple(row) for row in matrix.tolist()))


@dataclass(frozen=True)
class Fingertip:
    """A spherical fingertip as a finger description gives it (a URDF collision sphere).

    Parameters
    ----------
    radius : float
        Sphere radius (m), > 0.
    offset : float
        Centre distance (m) from the sensor origin along the sensor x axis, >= 0.
    """

    radius: float
    offset: float

    def __post_init__(self):
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ParameterError(f"tip radius: expected a finite value > 0 (m), got "
                                 f"{self.radius!r}")
        if not (math.isfinite(self.offset) and self.offset >= 0):
            raise ParameterError(f"tip offset: expected a finite value >= 0 (m) along the "
                                 f"sensor x axis, got {self.offset!r}")

    def overrides(self, kind: str = "sphere") -> dict:
        """Plant parameter values (m) of a ``kind`` fingertip ("sphere" or "ellipsoid").

        The radius for a sphere, the centre offset for both: an ellipsoid's semi-axes are
        the scenario's.
        """
        radius = {"tip_radius": self.radius} if kind == "sphere" else {}
        return {**radius, "tip_offset": self.offset}


@dataclass(frozen=True)
class Chain:
    """A serial finger: ``joints[i]`` drives ``links[i]``.

    Parameters
    ----------
    joints, links : tuple
        :class:`Joint` and :class:`Link` descriptions, base first.
    nominal_q : tuple of floats, optional
        Home posture (rad): the fingertip pointing down onto the default objects of
        :mod:`~itsense_cosim.plant.contact`; the default start of a run.
    tip : Fingertip, optional
        The fingertip the description gives (a URDF's collision sphere); its
        :meth:`Fingertip.overrides` are the plant's tip parameters for this finger.
    """

    joints: tuple
    links: tuple
    nominal_q: tuple | None = None
    tip: Fingertip | None = None

    def __post_init__(self):
        if len(self.joints) != len(self.links) or not self.joints:
            raise ParameterError("chain: expected as many joints as links (at least one)")
        if self.nominal_q is not None:
            q = finite_array("nominal_q", self.nominal_q, (len(self.joints),))
            object.__setattr__(self, "nominal_q", tuple(q.tolist()))
            for i, (angle, joint) in enumerate(zip(q, self.joints, strict=True), start=1):
                if joint.limits is not None and not joint.limits[0] <= angle <= joint.limits[1]:
                    raise ParameterError(f"nominal_q: joint {i} at {angle:g} rad, expected "
                                         f"within its limits {list(joint.limits)} rad")

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return len(self.joints)

    @property
    def is_planar(self) -> bool:
        """True when every joint axis is +-z: the finger moves in the world x-y plane."""
        return all(abs(abs(j.axis[2]) - 1.0) < 1e-12 for j in self.joints)


def planar_two_link() -> Chain:
    """The planar two-link finger of the paper's Fig. 4, joint axes along +z.

    Dimensions are plausible for the Stanford/JPL (Salisbury) hand, whose fingers are of
    human scale (phalanges of a few centimetres), not measured from it: proximal link
    a = 50 mm, distal link b = 40 mm to the sensor frame. Masses: 30 g for an aluminium
    proximal link with its pulleys, 25 g for the distal link including a Nano17-class
    sensor (9.4 g) and the fingertip, whose weight moves its centre of mass distally (30 mm).
    Inertias: slender rods (m L^2 / 12 across the link, m r^2 / 2 along it, r = 8 mm).
    Joints: the hand is tendon driven, and tendon compliance makes the joints elastic;
    30 N m/rad with reflected rotor inertias of 5e-5 kg m^2 (a 1e-7 kg m^2 rotor through
    a 22:1 reduction) put the actuator-side elastic modes near 120 Hz, above the few-hertz
    band of stick-slip and of the friction compensation, yet inside the band a 1 kHz loop
    sees; so the compensation works, but not perfectly (the paper's remark). Softer joints
    (a few N m/rad, modes at 30-45 Hz) defeat it: the scenario sweeps show how. Damping
    5e-3 N m s/rad gives a damping ratio near 0.07, as for a lightly damped tendon drive.
    The motor drivers feed back 0.015 N m s/rad of rotor rate (:class:`Joint`), as a
    driver's velocity loop does; with the controller's 0.01 from the same rates at 1 kHz,
    the margin map put it there.
    """
    r = 0.008
    link1 = Link(0.050, 0.030, 0.025, (0.030 * r**2 / 2, 0.030 * 0.05**2 / 12,
                                       0.030 * 0.05**2 / 12))
    link2 = Link(0.040, 0.025, 0.030, (0.025 * r**2 / 2, 0.025 * 0.04**2 / 12,
                                       0.025 * 0.04**2 / 12))
    return Chain((Joint(stiffness=30.0), Joint(stiffness=30.0)), (link1, link2), NOMINAL_Q)


def _rod_inertia(mass, length, radius):
    """Principal inertia (kg m^2) of a slender rod along x about its centre."""
    across = mass * length**2 / 12 + mass * radius**2 / 4
    return np.diag([mass * radius**2 / 2, across, across])


def spatial_three_joint() -> Chain:
    """A spatial three-joint finger, one finger of a Stanford/JPL (Salisbury) hand.

    Convention: the finger base frame is the world frame of the planar finger (finger along
    +x at zero angles, flexion about +z, gravity along -y). Joint 1 (abduction) turns about
    the base **y** axis, the one perpendicular to both the finger and the flexion axes (the
    planar frame has no x or z axis that abducts); joints 2 and 3 (flexion) turn about the
    z axes of their previous link frames, parallel to each other. The abduction and first
    flexion axes intersect (a zero-length knuckle link), as in the Salisbury finger, whose
    first joint is perpendicular to the two parallel flexion joints; at ``q1 = 0`` the
    flexion links move exactly like :func:`planar_two_link`, and gravity never loads the
    abduction joint.

    Dimensions are plausible for the human-scale Stanford/JPL finger, not measured from it:
    the flexion links repeat the planar finger's (50 mm proximal, 30 g; 40 mm distal to the
    sensor frame, 25 g with a Nano17-class sensor and the fingertip, centre of mass 30 mm
    out); the knuckle is a 10 g pulley block at the abduction axis. Inertias: slender rods of
    8 mm radius about their centres (``m L^2 / 12 + m r^2 / 4`` across, ``m r^2 / 2`` along),
    the knuckle a 10 g cylinder of 8 mm radius about the abduction axis; products of inertia
    are zero because the links are symmetric about their axes, and the full 3 x 3 matrices
    are kept (the model keeps every entry the spatial motion excites). Joints: series
    elasticity 30 N m/rad, rotor inertias 5e-5 kg m^2, damping 5e-3 N m s/rad and the
    drivers' 0.015 N m s/rad, as the planar finger (tendon compliance of a tendon-driven
    hand, see :func:`planar_two_link`).
    """
    r = 0.008
    knuckle = Link(0.0, 0.010, 0.0, np.diag([0.010 * r**2 / 4, 0.010 * r**2 / 2,
                                              0.010 * r**2 / 4]))
    proximal = Link(0.050, 0.030, 0.025, _rod_inertia(0.030, 0.050, r))
    distal = Link(0.040, 0.025, 0.030, _rod_inertia(0.025, 0.040, r))
    joints = (Joint(axis=(0.0, 1.0, 0.0), stiffness=30.0), Joint(stiffness=30.0),
              Joint(stiffness=30.0))
    return Chain(joints, (knuckle, proximal, distal), NOMINAL_Q_SPATIAL)


def chain_parameters(chain: Chain) -> list[Parameter]:
    """Named parameters of ``chain``, with the chain description's values as defaults.

    Per link ``i``: ``link<i>_length`` (m), ``link<i>_mass`` (kg), ``link<i>_com`` (m) and
    the six ``link<i>_inertia_*`` entries (kg m^2); per joint: ``joint<i>_stiffness``
    (N m/rad), ``joint<i>_damping`` (N m s/rad) and ``actuator<i>_inertia`` (kg m^2).
    """
    pars = []
    for i, (joint, link) in enumerate(zip(chain.joints, chain.links, strict=True), start=1):
        pars += [
            Parameter(f"link{i}_length", "m", link.length, 0.0, math.inf,
                      f"Length of link {i} to the next joint (or the sensor frame)."),
            Parameter(f"link{i}_mass", "kg", link.mass, 0.0, math.inf,
                      f"Mass of link {i} (see planar_two_link and spatial_three_joint for "
                      "the reasoning).", lower_inclusive=False),
            Parameter(f"link{i}_com", "m", link.com, -math.inf, math.inf,
                      f"Centre of mass of link {i} along its x axis from its joint."),
        ]
        for name, row, col in _INERTIA_ENTRIES:
            value = link.inertia[row][col]
            if row == col:
                pars.append(Parameter(f"link{i}_inertia_{name}", "kg m^2", value, 0.0,
                                      math.inf, f"Moment of inertia of link {i} about its "
                                      f"centre of mass along the link {name[0]} axis.",
                                      lower_inclusive=False))
            else:
                pars.append(Parameter(f"link{i}_inertia_{name}", "kg m^2", value, -math.inf,
                                      math.inf, f"Product of inertia I_{name} of link {i} "
                                      "about its centre of mass, link axes; the matrix must "
                                      "stay positive definite."))
        pars += [
            Parameter(f"joint{i}_stiffness", "N m/rad", joint.stiffness, 0.0, math.inf,
                      f"Series (tendon/gear) stiffness of joint {i}; sets the elastic mode.",
                      lower_inclusive=False),
            Parameter(f"joint{i}_damping", "N m s/rad", joint.damping, 0.0, math.inf,
                      f"Damping in parallel with the joint {i} spring."),
            Parameter(f"actuator{i}_inertia", "kg m^2", joint.actuator_inertia, 0.0,
                      math.inf, f"Actuator {i} rotor inertia reflected through the gearbox.",
                      lower_inclusive=False),
            Parameter(f"actuator{i}_damping", "N m s/rad", joint.driver_damping, 0.0,
                      math.inf, f"Rate feedback of actuator {i}'s motor driver, acting on the "
                      "rotor rate without the control period's delay."),
        ]
    return pars


@dataclass(frozen=True)
class ChainExpressions:
    """SX expressions of a chain in the link angles ``q`` and rates ``dq``.

    Attributes
    ----------
    joint_positions : list of SX (3, 1)
        World positions of the joints (m), base first.
    sensor_origin : SX (3, 1)
        World position of the sensor frame (m).
    sensor_rotation : SX (3, 3)
        World-from-sensor rotation.
    sensor_angular_velocity : SX (3, 1)
        World angular velocity of the last link and the sensor (rad/s).
    mass_matrix : SX (n, n)
    bias : SX (n, 1)
        Coriolis, centrifugal and gravity torques: ``M ddq + bias = tau`` (N m).
    kinetic, potential : SX
        Link kinetic and gravitational potential energy (J).
    """

    joint_positions: list
    sensor_origin: ca.SX
    sensor_rotation: ca.SX
    sensor_angular_velocity: ca.SX
    mass_matrix: ca.SX
    bias: ca.SX
    kinetic: ca.SX
    potential: ca.SX


def chain_expressions(chain: Chain, params: ParameterSet, q: ca.SX, dq: ca.SX,
                      gravity: ca.SX) -> ChainExpressions:
    """Forward kinematics and Lagrangian dynamics of ``chain``, as SX expressions.

    The mass matrix and bias come from recursive Newton-Euler: the bias at zero
    acceleration, column ``j`` of the mass matrix at unit acceleration of joint ``j`` with
    no rate and no gravity.

    Parameters
    ----------
    chain : Chain
        The serial chain: joint axes and links.
    params : ParameterSet
        Holds the symbols of :func:`chain_parameters` (lengths, masses, inertias).
    q, dq : casadi.SX (n, 1)
        Link angles (rad) and rates (rad/s).
    gravity : casadi.SX (3, 1)
        Gravitational acceleration in the world frame (m/s^2).

    Returns
    -------
    ChainExpressions
    """
    sym = params.symbol
    n = chain.n_joints
    rot = ca.SX.eye(3)
    origin = ca.SX.zeros(3, 1)
    joints = []
    axes = ca.SX.zeros(3, n)
    potential = 0
    for i, joint in enumerate(chain.joints):
        axes[:, i] = ca.mtimes(rot, ca.DM(joint.axis))
        rot = ca.mtimes(rot, rotation_matrix(np.array(joint.axis), q[i]))
        joints.append(origin)
        x_axis = rot[:, 0]
        com = origin + sym(f"link{i + 1}_com") * x_axis
        potential -= sym(f"link{i + 1}_mass") * ca.dot(gravity, com)
        origin = origin + sym(f"link{i + 1}_length") * x_axis
    zeros = ca.SX.zeros(n, 1)
    bias = _newton_euler(chain, sym, q, dq, zeros, gravity)
    no_gravity = ca.SX.zeros(3, 1)
    mass_matrix = ca.horzcat(*(_newton_euler(chain, sym, q, zeros, ca.DM.eye(n)[:, j],
                                             no_gravity) for j in range(n)))
    kinetic = 0.5 * ca.dot(dq, ca.mtimes(mass_matrix, dq))
    return ChainExpressions(joints, origin, rot, ca.mtimes(axes, dq), mass_matrix, bias,
                            kinetic, potential)


def _newton_euler(chain: Chain, sym, q, dq, ddq, gravity) -> ca.SX:
    """Joint torques (N m) giving accelerations ``ddq`` at ``(q, dq)`` under ``gravity``.

    Velocities and accelerations are propagated out from the base and the link forces back
    in, each in its link's frame; gravity enters as an upward acceleration of the base.
    """
    x_hat = ca.DM([1.0, 0.0, 0.0])
    omega, alpha, accel = ca.SX.zeros(3, 1), ca.SX.zeros(3, 1), -gravity
    joint_offset = 0.0
    rotations, forces, moments = [], [], []
    for i, joint in enumerate(chain.joints):
        axis = ca.DM(joint.axis)
        rot = rotation_matrix(np.array(joint.axis), q[i])
        r = joint_offset * x_hat
        accel = ca.mtimes(rot.T, accel + ca.cross(alpha, r)
                          + ca.cross(omega, ca.cross(omega, r)))
        carried = ca.mtimes(rot.T, omega)
        omega = carried + axis * dq[i]
        alpha = ca.mtimes(rot.T, alpha) + axis * ddq[i] + ca.cross(carried, axis * dq[i])
        com = sym(f"link{i + 1}_com") * x_hat
        inertia = ca.SX(3, 3)
        for name, row, col in _INERTIA_ENTRIES:
            inertia[row, col] = sym(f"link{i + 1}_inertia_{name}")
            inertia[col, row] = inertia[row, col]
        force = sym(f"link{i + 1}_mass") * (accel + ca.cross(alpha, com)
                                            + ca.cross(omega, ca.cross(omega, com)))
        moments.append(ca.mtimes(inertia, alpha) + ca.cross(omega, ca.mtimes(inertia, omega))
                       + ca.cross(com, force))
        rotations.append(rot)
        forces.append(force)
        joint_offset = sym(f"link{i + 1}_length")
    torques = [None] * chain.n_joints
    force, moment = ca.SX.zeros(3, 1), ca.SX.zeros(3, 1)
    for i in reversed(range(chain.n_joints)):
        if i + 1 < chain.n_joints:
            outward = ca.mtimes(rotations[i + 1], force)
            moment = (moments[i] + ca.mtimes(rotations[i + 1], moment)
                      + ca.cross(sym(f"link{i + 1}_length") * x_hat, outward))
            force = forces[i] + outward
        else:
            force, moment = forces[i], moments[i]
        torques[i] = ca.dot(ca.DM(chain.joints[i].axis), moment)
    return ca.vertcat(*torques)


CHAINS = {"planar_two_link": planar_two_link, "spatial_three_joint": spatial_three_joint}
"""The chains built in this module by name; :data:`~itsense_cosim.plant.urdf.FINGERS`, what
a scenario's ``finger.chain`` selects, adds the shipped URDF fingers."""

