"""The sensorised finger on an object: CasADi Functions with named states and parameters.

State ``x`` (in this order, ``n`` joints, ``k`` bristle components):

    q (n, rad)  link angles        dq (n, rad/s)      link rates
    theta (n, rad) actuator angles dtheta (n, rad/s)  actuator rates
    z (k, m)    LuGre bristle deflection in tangent coordinates
    z_spin (rad) torsional bristle (spatial fingers only)

For a planar finger ``k = 1``: ``z`` lies along ``t = e_z x n`` (``n`` the object normal),
and there is no spin: the tip turns about ``e_z``, perpendicular to ``n``. For a spatial
finger ``k = 3``: ``z`` is a world vector; the friction acts through its projection on the
tangent plane, and its normal part (which appears only as the normal turns) relaxes with
``bristle_release_time``. A spatial finger also carries the torsional bristle ``z_spin`` of
the relative spin rate ``w = omega . n_tip`` about the fingertip's outward normal
``n_tip = -n`` (the object is at rest), with the Hertz-patch spin friction of
:func:`~itsense_cosim.plant.friction.spin_coefficients` (patch radius
``friction_patch_radius``): the tip feels the torque ``q n_tip`` (``q`` is output
``spin_torque``, the IT-sensing spin torque). Input ``u``: actuator torques
``tau_1 .. tau_n`` (N m).

Joint ``i`` is driven through a spring and damper between actuator and link,
``tau_s = K (theta - q) + D (dtheta - dq)``; the links obey
``M(q) ddq + bias(q, dq) = tau_s + J_c^T f`` and the actuators
``B ddtheta = u - D_a dtheta - tau_s``, with ``D_a`` the motor drivers' rate feedback
(``actuator{i}_damping``), where ``J_c^T f`` stands for ``J_c^T f + J_w^T q n_tip``:
``f`` is the contact force on the fingertip applied at the contact point (normal
Hunt-Crossley force plus LuGre friction), ``J_c`` the Jacobian of the tip's material point
there, ``J_w`` the tip's angular-velocity Jacobian and ``q n_tip`` the spin-friction torque
(zero for planar fingers).

The six-axis sensor reads the contact wrench in its frame: the fingertip shell's own weight
and inertia are taken as tared, as a calibrated sensor would, so the reading is exactly
``R^T f`` and ``R^T ((c - o) x f + q n_tip)``, the IT-sensing model ``m = c x f + q n``; a
planar hard-finger contact has ``q = 0``. When out of contact the bristles relax to zero with
time constant ``bristle_release_time``, so contact is regained without stored friction.
"""

import functools
import math
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from .._checks import finite_array
from ..compiled.structures import stored
from ..errors import ParameterError
from .chain import (
    NOMINAL_Q,
    NOMINAL_Q_SPATIAL,
    Chain,
    chain_expressions,
    chain_parameters,
    planar_two_link,
)
from .contact import (
    DEFAULT_QUADRIC_SIGN,
    OBJECT_KINDS,
    TIP_KINDS,
    contact_geometry,
    contact_parameters,
    normal_force,
    object_parameters,
    object_surface,
    tip_parameters,
    tip_surface,
)
from .friction import (
    FRICTION_MODELS,
    FrictionCoefficients,
    friction_parameters,
    friction_relations,
    lugre,
    spin_coefficients,
    spin_parameters,
)
from .parameters import Parameter, ParameterSet

__all__ = ["FingerModel", "build_finger", "NOMINAL_Q", "NOMINAL_Q_SPATIAL",
           "MAX_START_PENETRATION"]

MAX_START_PENETRATION = 5e-4
"""Largest penetration (m) accepted at the start: 11 N with the default contact."""


def _gravity_parameters():
    return [Parameter(f"gravity_{a}", "m/s^2", v, -math.inf, math.inf,
                      f"Gravity, world {a} component (the finger moves in the x-y plane, "
                      "y up).") for a, v in zip("xyz", (0.0, -9.81, 0.0), strict=True)]


def _tip_parameters(tip: str, chain: Chain) -> list:
    """The fingertip's parameters, defaulting to the chain's own tip where it has one (a
    URDF's collision sphere: its radius and centre offset)."""
    given = {} if chain.tip is None else chain.tip.overrides(tip)
    return [replace(par, default=given.get(par.name, par.default)) for par in tip_parameters(tip)]


def _release_parameter():
    return Parameter("bristle_release_time", "s", 1e-3, 0.0, math.inf,
                     "Time constant of the bristle relaxing out of contact: 1 ms, short "
                     "against contact losses seen by a 1 kHz loop, long against the plant "
                     "steps (5e-4 s at most).", lower_inclusive=False)


@dataclass(frozen=True)
class FingerModel:
    """A built finger model (see the module docstring for the equations).

    Attributes
    ----------
    rhs : ca.Function
        ``rhs(x, u, p) -> xdot``.
    outputs : ca.Function
        ``outputs(x, u, p) ->`` the named outputs of :attr:`output_names`.
    point_jacobian : ca.Function
        ``point_jacobian(q, point_sensor, p) -> (position_world, jacobian)``: the world
        position (m) of a point fixed in the sensor frame and its 3 x n Jacobian (m/rad).
    frame_jacobian : ca.Function
        ``frame_jacobian(q, p) -> (rotation, angular_jacobian)``: the world-from-sensor
        rotation of the fingertip frame and its 3 x n angular-velocity Jacobian ``J_w``
        (world frame, rad/s per rad/s), ``omega = J_w dq``: the ``J_w`` the spin torque acts
        through in the dynamics.
    static_torque : ca.Function
        ``static_torque(q, p) -> tau``: the actuator torque (N m) that holds posture ``q``
        at rest (gravity minus the contact force mapped by ``J_c^T``).
    clearance : ca.Function
        ``clearance(q, p) -> d``: signed distances (m) of the base, each joint and the
        sensor origin from the object.
    """

    chain: Chain
    tip: str
    obj: str
    friction: str
    parameter_set: ParameterSet
    state_names: tuple
    state_units: tuple
    input_names: tuple
    input_units: tuple
    output_names: tuple
    output_units: tuple
    rhs: ca.Function
    outputs: ca.Function
    point_jacobian: ca.Function
    frame_jacobian: ca.Function
    static_torque: ca.Function
    clearance: ca.Function
    penetration: ca.Function = field(repr=False)

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return self.chain.n_joints

    @property
    def parameters(self) -> list:
        """The :class:`Parameter` list in the order of ``p``."""
        return list(self.parameter_set.parameters)

    @property
    def parameter_names(self) -> tuple:
        """Names in the order of ``p``."""
        return self.parameter_set.names

    @property
    def nx(self) -> int:
        """Number of states."""
        return len(self.state_names)

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return len(self.input_names)

    def p_default(self) -> np.ndarray:
        """The default parameter vector."""
        return self.parameter_set.defaults()

    def param_vector(self, **overrides) -> np.ndarray:
        """Defaults with validated overrides, e.g. ``param_vector(object_radius=0.03)``."""
        return self.parameter_set.vector(overrides)

    def _p(self, p):
        return self.p_default() if p is None else self.parameter_set.validate(p)

    def check_initial(self, q0, p=None) -> None:
        """Check that the finger can start at link angles ``q0`` (rad) with parameters ``p``.

        Raises ParameterError if the object contains the finger base, a joint or the sensor,
        or if the tip penetrates it by more than :data:`MAX_START_PENETRATION`; ``p`` is the
        parameter vector (SI units), the defaults if None.
        """
        p = self._p(p)
        q = finite_array("q0", q0, (self.n_joints,))
        where = ["base"] + [f"joint {i}" for i in range(2, self.n_joints + 1)] + ["sensor"]
        for name, d in zip(where, np.asarray(self.clearance(q, p)).ravel(), strict=True):
            if d <= 0:
                raise ParameterError(
                    f"object_*: the object contains the finger {name} at q0 (signed "
                    f"distance {d:.4g} m, expected > 0); move or shrink the object"
                )
        pen = float(self.penetration(q, p))
        if pen > MAX_START_PENETRATION:
            raise ParameterError(
                f"q0: the fingertip starts {pen * 1e3:.3g} mm inside the object, expected a "
                f"penetration <= {MAX_START_PENETRATION * 1e3:g} mm"
            )

    def holding_torque(self, q0, p=None) -> np.ndarray:
        """Actuator torques (N m) that keep the finger at rest at ``q0`` (rad).

        ``p`` is the parameter vector (SI units), the defaults if None.
        """
        p = self._p(p)
        q = finite_array("q0", q0, (self.n_joints,))
        return np.asarray(self.static_torque(q, p)).ravel()

    @property
    def nominal_q(self) -> tuple:
        """The chain's home posture (rad), the default start.

        Raises ParameterError if the chain has none.
        """
        if self.chain.nominal_q is None:
            raise ParameterError("q0: expected link angles, the chain has no nominal_q")
        return self.chain.nominal_q

    def initial_state(self, q0=None, p=None) -> np.ndarray:
        """State at rest at link angles ``q0`` (rad; :attr:`nominal_q` if None).

        The actuator angles include the spring deflection that balances gravity and any
        initial contact force, so with :meth:`holding_torque` as input the finger stays put;
        rates and bristles are zero. Calls :meth:`check_initial`. ``p`` is the parameter
        vector (SI units), the defaults if None.
        """
        p = self._p(p)
        q = finite_array("q0", self.nominal_q if q0 is None else q0, (self.n_joints,))
        self.check_initial(q, p)
        n = self.n_joints
        stiff = np.array([p[self.parameter_set.index(f"joint{i}_stiffness")]
                          for i in range(1, n + 1)])
        theta = q + self.holding_torque(q, p) / stiff
        return np.concatenate([q, np.zeros(n), theta, np.zeros(n),
                               np.zeros(self.nx - 4 * n)])

    def output_dict(self, x, u, p=None) -> dict:
        """All outputs at one point as numpy arrays, keyed by name.

        Parameters
        ----------
        x : array_like
            State (SI units, see :attr:`state_names`).
        u : array_like
            Actuator torques (N m).
        p : array_like, optional
            Parameter vector (SI units); the defaults if None.
        """
        res = self.outputs(x=x, u=u, p=self._p(p))
        return {k: np.asarray(v).squeeze() for k, v in res.items()}

    # Last in the class body: the name would shadow numpy in the annotations above.
    @property
    def np(self) -> int:
        """Number of parameters."""
        return len(self.parameter_set)


def build_finger(chain: Chain | None = None, tip: str = "sphere", obj: str = "cylinder",
                 friction: str = "elastoplastic",
                 quadric_sign: float = DEFAULT_QUADRIC_SIGN) -> FingerModel:
    """Build (or fetch from the cache) the finger model.

    Parameters
    ----------
    chain : Chain, optional
        Kinematic description; :func:`~itsense_cosim.plant.chain.planar_two_link` if None.
        A chain with a joint axis off ``+-z`` (e.g.
        :func:`~itsense_cosim.plant.chain.spatial_three_joint`) gets the spatial contact:
        a 3-vector bristle and the spin-friction state.
    tip : {"sphere", "ellipsoid"}
        Fingertip shape (convex by construction).
    obj : {"plane", "cylinder", "sphere", "ellipsoid", "quadric"}
        Object kind; its size and pose are parameters.
    friction : {"elastoplastic", "lugre"}
        Friction model (the elasto-plastic variant does not drift under small oscillations).
    quadric_sign : {+1, -1}
        For ``obj="quadric"``: which side of ``r^T Q r + 2 p^T r = 1`` is outside.

    Returns
    -------
    FingerModel
    """
    if tip not in TIP_KINDS:
        raise ParameterError(f"tip: expected a convex fingertip, one of {TIP_KINDS}, "
                             f"got {tip!r}")
    if obj not in OBJECT_KINDS:
        raise ParameterError(f"obj: expected one of {OBJECT_KINDS}, got {obj!r}")
    if friction not in FRICTION_MODELS:
        raise ParameterError(f"friction: expected one of {FRICTION_MODELS}, got {friction!r}")
    return _build(chain or planar_two_link(), tip, obj, friction, float(quadric_sign))


@functools.lru_cache(maxsize=16)
@stored("finger")
def _build(chain, tip, obj, friction, quadric_sign) -> FingerModel:
    """The finger model of ``chain`` with fingertip ``tip`` against ``obj``.

    It holds the parameters, symbolic states and the named Functions of its dynamics and
    outputs.
    """
    n = chain.n_joints
    spatial = not chain.is_planar
    fric = friction_parameters()
    full = ParameterSet(_gravity_parameters() + chain_parameters(chain)
                        + _tip_parameters(tip, chain) + object_parameters(obj)
                        + contact_parameters() + fric
                        + (spin_parameters() if spatial else []) + [_release_parameter()],
                        friction_relations())
    sym = full.symbol
    k = 3 if spatial else 1
    q, dq = ca.SX.sym("q", n), ca.SX.sym("dq", n)
    th, dth = ca.SX.sym("theta", n), ca.SX.sym("dtheta", n)
    z = ca.SX.sym("z", k)
    z_spin = ca.SX.sym("z_spin", 1 if spatial else 0)
    u = ca.SX.sym("u", n)
    x = ca.vertcat(q, dq, th, dth, z, z_spin)
    gravity = ca.vertcat(*(sym(f"gravity_{a}") for a in "xyz"))
    ce = chain_expressions(chain, full, q, dq, gravity)
    c = _contact_kinematics(ce, tip, obj, sym, quadric_sign, q, dq)
    f = _contact_forces(c, sym, z, z_spin, [sym(par.name) for par in fric], friction, spatial)
    f_world = f.normal_force * c.normal + f.friction
    tau_contact = (ca.mtimes(c.jac_origin.T, f_world)
                   + ca.mtimes(c.jac_omega.T, ca.cross(c.lever, f_world)
                               + f.spin_torque * f.tip_normal))
    stiff, damp, rotor, driver = (
        ca.vertcat(*(sym(f"{prefix}{i}_{kind}") for i in range(1, n + 1)))
        for prefix, kind in (("joint", "stiffness"), ("joint", "damping"),
                             ("actuator", "inertia"), ("actuator", "damping")))
    spring = stiff * (th - q) + damp * (dth - dq)
    ddq = ca.solve(ce.mass_matrix, spring + tau_contact - ce.bias)
    xdot = ca.vertcat(dq, ddq, dth, (u - driver * dth - spring) / rotor, f.zdot, f.zsdot)

    # Inertia entries the motion cannot excite (all but zz of a planar finger, all but the
    # abduction-axis moment of a knuckle) are left out of p.
    unused = [par.name for par in full.parameters if "_inertia_" in par.name
              and not ca.depends_on(xdot, sym(par.name))]
    params = full.subset([nm for nm in full.names if nm not in unused])
    energy = (ce.kinetic + ce.potential + 0.5 * ca.dot(rotor, dth * dth)
              + 0.5 * ca.dot(stiff, (th - q) ** 2)
              # depth^2 sqrt(depth): pow would be the costliest call of the plant's outputs.
              + sym("contact_stiffness") * ca.fmax(c.penetration, 0.0) ** 2
              * ca.sqrt(ca.fmax(c.penetration, 0.0)) / 2.5)
    outs = _output_table(ce, c, f, f_world, (q, dq, th, dth, z), spring, energy)
    rest = ca.vertcat(dq, z, z_spin)
    static = ca.substitute(ce.bias - tau_contact, rest, ca.DM.zeros(rest.numel()))
    clear = ca.vertcat(*(c.surface.signed_distance(j) for j in ce.joint_positions),
                       c.surface.signed_distance(ce.sensor_origin))
    return _finger_model(chain, tip, obj, friction, params, ce, c,
                         dict(x=x, u=u, q=q, xdot=xdot, static=static, clear=clear),
                         outs, spatial)


@dataclass(frozen=True)
class _ContactKinematics:
    """The contact's geometry and the tip's material velocity there (base frame)."""

    center: ca.SX
    surface: object
    point: ca.SX
    normal: ca.SX
    penetration: ca.SX
    lever: ca.SX
    jac_origin: ca.SX
    jac_omega: ca.SX
    velocity: ca.SX
    slip: ca.SX
    omega: ca.SX


def _contact_kinematics(ce, tip, obj, sym, quadric_sign, q, dq) -> _ContactKinematics:
    """The contact's geometry and the velocity (m/s) of the tip's material point there.

    The geometry is the deepest point of the fingertip in the object, its normal and the
    penetration (m).
    """
    origin, rot = ce.sensor_origin, ce.sensor_rotation
    center = origin + sym("tip_offset") * rot[:, 0]
    surface = object_surface(obj, sym, quadric_sign)
    contact, normal, pen = contact_geometry(tip_surface(tip, sym, center, rot), surface, center)
    # The tip is rigid: its material point at the contact moves with v_o + omega x (c - o)
    # and a force f there acts on the joints as J_o^T f + J_w^T ((c - o) x f). Written so,
    # the contact Jacobian is cheaper than a point Jacobian there.
    lever = contact - origin
    jac_origin = ca.jacobian(origin, q)
    jac_omega = ca.jacobian(ce.sensor_angular_velocity, dq)
    v_c = ca.mtimes(jac_origin, dq) + ca.cross(ce.sensor_angular_velocity, lever)
    slip = v_c - ca.dot(v_c, normal) * normal
    return _ContactKinematics(center, surface, contact, normal, pen, lever, jac_origin,
                              jac_omega, v_c, slip, ce.sensor_angular_velocity)


@dataclass(frozen=True)
class _ContactForces:
    """The contact's forces and torque, with the bristle states' rates.

    The normal force (N), friction force (N, base frame) and spin torque (N m).
    """

    normal_force: ca.SX
    friction: ca.SX
    spin_torque: ca.SX
    spin_rate: ca.SX
    tip_normal: ca.SX
    zdot: ca.SX
    zsdot: ca.SX
    in_contact: ca.SX


def _contact_forces(c: _ContactKinematics, sym, z, z_spin, coefficients, friction,
                    spatial) -> _ContactForces:
    """Hunt-Crossley normal force and LuGre friction, tangential and for a spatial finger spin.

    The bristles relax over ``bristle_release_time`` out of contact.
    """
    # The Hunt-Crossley rate is the approach speed of the tip's material point along the
    # normal: the time derivative of the penetration wherever the distance is exact (the
    # deepest point is stationary on the tip), much cheaper than differentiating the
    # contact geometry.
    normal = c.normal
    fn = normal_force(c.penetration, -ca.dot(normal, c.velocity), sym("contact_stiffness"),
                      sym("contact_damping"))
    coeffs = FrictionCoefficients(*coefficients)
    in_contact = c.penetration > 0
    release = sym("bristle_release_time")
    if spatial:
        tangent = ca.SX.eye(3) - ca.mtimes(normal, normal.T)
        z_rate, f_tangent = lugre(ca.mtimes(tangent, z), c.slip, fn, coeffs, friction)
        zdot = ca.if_else(in_contact, z_rate - normal * ca.dot(normal, z) / release,
                          -z / release)
        f_friction = -ca.mtimes(tangent, f_tangent)
    else:
        t = ca.cross(ca.DM([0.0, 0.0, 1.0]), normal)
        z_rate, f_coord = lugre(z, ca.dot(t, c.velocity), fn, coeffs, friction)
        zdot = ca.if_else(in_contact, z_rate, -z / release)
        f_friction = -t * f_coord
    tip_normal = -normal
    spin_rate = ca.dot(c.omega, tip_normal)
    if spatial:
        spin_c = spin_coefficients(coeffs, sym("friction_patch_radius"))
        spin_zrate, spin_friction = lugre(z_spin, spin_rate, fn, spin_c, friction)
        zsdot = ca.if_else(in_contact, spin_zrate, -z_spin / release)
        spin_torque = -spin_friction
    else:
        zsdot = ca.SX(0, 1)
        spin_torque = ca.SX(0.0)
    return _ContactForces(fn, f_friction, spin_torque, spin_rate, tip_normal, zdot, zsdot,
                          in_contact)


def _output_table(ce, c: _ContactKinematics, f: _ContactForces, f_world, states, spring,
                  energy) -> list:
    """The plant's outputs as ``(name, expression, unit)``, the sensor's wrench first."""
    q, dq, th, dth, z = states
    origin, rot = ce.sensor_origin, ce.sensor_rotation
    torque_contact = ca.cross(c.point - origin, f_world) + f.spin_torque * f.tip_normal
    return [
        ("force_sensor", ca.mtimes(rot.T, f_world), "N"),
        ("torque_sensor", ca.mtimes(rot.T, torque_contact), "N m"),
        ("q", q, "rad"), ("dq", dq, "rad/s"), ("theta", th, "rad"), ("dtheta", dth, "rad/s"),
        ("bristle", z, "m"),
        ("sensor_origin", origin, "m"), ("sensor_rotation", rot, "1"),
        ("tip_center", c.center, "m"),
        ("contact_point", c.point, "m"), ("contact_normal", c.normal, "1"),
        ("penetration", c.penetration, "m"), ("normal_force", f.normal_force, "N"),
        ("friction_force", f.friction, "N"), ("slip_velocity", c.slip, "m/s"),
        ("spin_torque", f.spin_torque, "N m"), ("spin_rate", f.spin_rate, "rad/s"),
        ("in_contact", ca.if_else(f.in_contact, 1.0, 0.0), "1"),
        ("spring_torque", spring, "N m"), ("energy", energy, "J"),
    ]


def _finger_model(chain, tip, obj, friction, params, ce, c, e, outs, spatial) -> FingerModel:
    """Freeze the expressions ``e`` and outputs ``outs`` into the model's Functions."""
    n = chain.n_joints
    k = 3 if spatial else 1
    p = params.symbols()
    x, u, q = e["x"], e["u"], e["q"]
    io = ["x", "u", "p"]
    origin, rot = ce.sensor_origin, ce.sensor_rotation
    point_s = ca.SX.sym("point_sensor", 3)
    point_w = origin + ca.mtimes(rot, point_s)

    def names(prefix, unit):
        return tuple(f"{prefix}{i}" for i in range(1, n + 1)), (unit,) * n

    groups = [names("q", "rad"), names("dq", "rad/s"), names("theta", "rad"),
              names("dtheta", "rad/s"), (tuple(f"z{i}" for i in range(1, k + 1)), ("m",) * k)]
    if spatial:
        groups.append((("z_spin",), ("rad",)))
    inputs = names("tau_", "N m")
    # The kinematics is built for several points (contact, sensor, tip centre): merging the
    # common subexpressions cuts the rhs's sine and cosine evaluations from 49 to 11.
    opts = {"cse": True}
    return FingerModel(
        chain=chain, tip=tip, obj=obj, friction=friction, parameter_set=params,
        state_names=sum((g[0] for g in groups), ()), state_units=sum((g[1] for g in groups), ()),
        input_names=inputs[0], input_units=inputs[1],
        output_names=tuple(o[0] for o in outs), output_units=tuple(o[2] for o in outs),
        rhs=ca.Function("rhs", [x, u, p], [e["xdot"]], io, ["xdot"], opts),
        outputs=ca.Function("outputs", [x, u, p], [o[1] for o in outs], io,
                            [o[0] for o in outs], opts),
        # The controller's J: the Jacobian of a point fixed in the sensor frame.
        point_jacobian=ca.Function("point_jacobian", [q, point_s, p],
                                   [point_w, ca.jacobian(point_w, q)],
                                   ["q", "point_sensor", "p"], ["position_world", "jacobian"]),
        # omega is linear in dq, so its Jacobian depends on q alone.
        frame_jacobian=ca.Function("frame_jacobian", [q, p], [rot, c.jac_omega],
                                   ["q", "p"], ["rotation", "angular_jacobian"]),
        static_torque=ca.Function("static_torque", [q, p], [e["static"]], ["q", "p"], ["tau"]),
        clearance=ca.Function("clearance", [q, p], [e["clear"]], ["q", "p"], ["distance"]),
        penetration=ca.Function("penetration", [q, p], [c.penetration], ["q", "p"],
                                ["penetration"]),
    )
