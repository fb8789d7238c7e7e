"""The hybrid force/position controller of the paper's Fig. 3 as a discrete-time block.

Each control period it locates the contact from the measured wrench by IT sensing, puts
the constraint frame in the base frame through the finger's kinematics at the measured
joint angles, and sums the torques of the normal-force law (eqs. 1-2), the position law in
the constraint frame (eqs. 3-4) and, when enabled, the friction compensation (eq. 5) and
its spin counterpart ``J_w^T (-q n)``, which cancels the IT-sensed spin torque ``q`` about
the normal ``n`` through the fingertip's angular-velocity Jacobian ``J_w``. The two
compensations are switched separately (``friction_compensation``, ``spin_compensation``):
the spin torque exists only for a spatial finger with a soft contact patch, and keeping the
switches apart lets a run measure what each one does; both share ``compensation_gain`` and
``compensation_filter``, since the same positive-feedback argument bounds both.

The exploratory motion ``delta`` is one of the paper's five positional degrees of freedom
of the constraint frame, chosen by ``motion``:

``0`` (slide)
    a translation of the contact point along ``axis x n`` in the tangent plane at
    ``tangential_speed``, mapped to the joints through the damped pseudo-inverse of the
    3 x n contact-point Jacobian ``J`` (eq. 3): the tip slips over the object.
``1`` (roll)
    a rotation of the fingertip at ``roll_rate`` about the tangent axis ``t x n``
    (``t = axis x n``) through the contact point, the turn that pure rolling would carry
    along ``t``, with no translation of the contact point demanded, mapped through the
    damped pseudo-inverse of the stacked 6 x n Jacobian ``[J; J_w]`` whose rotation rows are
    weighted by ``roll_length``. The rotation error is the tangent part of the demanded
    rotation less the measured one (``J_w`` times the change of the joint angles), so a spin
    about the normal is never demanded back.

    Pure rolling needs ``J dq = 0`` with a rotation: three equations in the n joint rates,
    so with three joints on a fixed object it exists only where ``J`` is singular. Elsewhere
    the roll is the least-squares compromise: the joint motion that turns the tip most per
    slip, a rotation about the point of the chain's reachable rotation axes nearest the
    contact, which slips by the distance from the contact to that point per radian. For two
    parallel flexion joints those axes meet the flexion plane on the line through the two
    joints, so the slip per radian is the contact's distance from that line: 57 mm at
    sphere_3d's flexed posture, zero when a nearly straight finger presses its pad. There
    ``J`` is singular along the line, so a slide along it has no first-order motion and can
    stall, while the stacked Jacobian keeps full rank and the roll stays well posed.
    Where that point lies beyond the contact from the object, the tip's material point slips
    against ``t`` and the contact may travel against ``t`` too. In the flexion plane the
    contact leaves a three-joint finger one motion, so there a roll and a slide follow the
    same path, at a rate set by a rotation instead of a speed.

It also runs the paper's experiment sequence (section 4): *approach* the object slowly
along a given direction under position control, *press* once the sensor reports contact
until the normal force has stayed near the desired value for a dwell time, then *explore*:
move the target along the surface at the tangential speed (or turn the tip at the roll
rate) while holding the normal force, and *hold* once a slide has covered
``explore_length``.
"""

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ..cosim.block import Block, Port
from ..plant.contact import tip_surface
from ..plant.parameters import Parameter
from ..sensing import contact_expressions
from .laws import (
    damped_pseudo_inverse,
    friction_compensation_torque,
    normal_force_error_torque,
    normal_force_torque,
    pid_update,
    spin_compensation_torque,
    tangent_projector,
)

__all__ = ["HybridController", "build_hybrid_controller", "controller_parameters",
           "model_parameters", "sensor_frame_tip", "PHASES", "MODEL_PREFIX"]

MODEL_PREFIX = "model_"
"""Prefix of the controller parameters that hold its model of a plant parameter."""

PHASES = ("approach", "press", "explore", "hold")
_ROBUST = ("robust design over the operating envelope (itsense_cosim.design.robust, "
           "design/pid_design.ipynb)")
_XYZ = ("x", "y", "z")


def controller_parameters() -> tuple:
    """The controller's parameters with units, defaults and the reasoning for them."""
    return (_gain_parameters() + _motion_parameters() + _sensing_parameters()
            + _TARE_PARAMETERS)


def _gain_parameters() -> tuple:
    """The force and position laws' gains, damping and limits."""
    P = Parameter
    return (
        P("normal_force", "N", 1.0, 0.0, 50.0, "desired normal force f_d; 0.5-2 N is typical "
          "of exploration with a fingertip sensor", lower_inclusive=False),
        P("force_kp", "1", 0.0725, 0.0, 100.0, "proportional gain on e_tau = J^T e_n (eq. 2); "
          f"{_ROBUST}"),
        P("force_ki", "1/s", 36.3, 0.0, 1e5, f"integral gain of the force loop; {_ROBUST}"),
        P("force_kd", "s", 0.0, 0.0, 10.0, "derivative gain of the force loop"),
        P("force_tf", "s", 0.005, 0.0, 1.0, "derivative filter time constant, force loop"),
        P("position_kp", "N m/rad", 0.6, 0.0, 1e4, "proportional gain on delta_q (eq. 4); "
          f"{_ROBUST}"),
        P("position_schedule_force", "N", 1.0, 0.0, 50.0, "normal force above which the "
          "position law's proportional gain grows in proportion to f_d: friction, the load "
          "the position loop holds while the tip sticks, grows with the normal force, and a "
          "servo as soft at 3 N as at 1 N overshoots three times as far after a breakaway, "
          "which throws the tip off the contact (50 N: no schedule); "
          f"{_ROBUST}", lower_inclusive=False),
        P("position_schedule_limit", "1", 3.0, 1.0, 100.0, "largest factor of the position "
          "gain's force schedule: 3 reaches the envelope's 3 N from 1 N; beyond the envelope "
          "the gain stays, since a servo stiffened further on saturated torques drives the "
          "contact force far past f_d"),
        P("position_ki", "N m/rad/s", 11.0, 0.0, 1e6, "integral gain of the position loop; "
          f"{_ROBUST}"),
        P("position_kd", "N m s/rad", 0.0017, 0.0, 100.0, "derivative gain of the position "
          f"loop; {_ROBUST}"),
        P("position_tf", "s", 0.0002, 0.0, 1.0, "time constant of the filter of the "
          "actuator rates the position loop's derivative and the joint damping read: "
          "slower, its lag costs the damping's loop phase at the elastic modes; set on the "
          "margin map (design/margin_map.csv)"),
        P("joint_damping", "N m s/rad", 0.01, 0.0, 10.0, "damping injected at the control "
          "rate from the measured actuator rates, on top of the motor drivers' own "
          "(plant actuator{i}_damping, without the period's delay): the two together damp "
          "the elastic modes the force loop would ring on; split between them on the margin "
          "map (design/margin_map.csv)"),
        P("damping_latency", "s", 1.4e-3, 0.0, 1.0, "the sensor latency joint_damping is "
          "designed for: behind a longer one (model_sensor_latency) the damping grows as the "
          "cube root of the ratio, since the actuator rates it reads arrive without the "
          "sensor's delay and make up the phase the delayed force and position loops lose "
          "at the elastic finger's 20-90 Hz coupled modes", lower_inclusive=False),
        P("force_prediction", "1", 1.4, 0.0, 10.0, "horizon of the force prediction per "
          "second of model_sensor_latency beyond damping_latency: while exploring with "
          "friction compensation, the force law integrates the measured normal force plus "
          "the change the actuator rates bring to it over that horizon (the contact held "
          "along n, the joints' springs in series), faded in as the friction stiffens the "
          "contact (jamming_ratio_off, jamming_ratio_full); the proportional action reads "
          "the measured force alone, since a predicted one there damps the stiff joints' "
          "elastic modes the wrong way"),
        P("jamming_ratio_off", "1", 0.8, -10.0, 10.0, "jamming ratio (the contact's normal "
          "compliance through the joints' springs with the measured friction riding on the "
          "normal force, over that without) at and above which the force prediction is off; "
          "0 is the sprag, where moving the actuators no longer changes the force"),
        P("jamming_ratio_full", "1", 0.3, -10.0, 10.0, "jamming ratio at and below which "
          "the force prediction is fully on; below jamming_ratio_off"),
        P("model_sensor_latency", "s", 1e-3, 0.0, 1.0, "the sensor latency the controller "
          "knows: the scenario's sensor.latency plus model_error.sensor_latency"),
        P("integral_limit", "N m", 0.3, 0.0, 100.0, "clamp of each integral action "
          "(anti-windup)", lower_inclusive=False),
        P("torque_limit", "N m", 0.6, 0.0, 100.0, "actuator torque limit",
          lower_inclusive=False),
    )


def _motion_parameters() -> tuple:
    """The exploratory motion: its kind, speed, direction and extent."""
    P = Parameter
    return (
        P("tangential_speed", "m/s", 0.01, 0.0, 1.0, "exploration speed along the surface"),
        P("explore_length", "m", 1.0, 0.0, 10.0, "length of surface a slide explores; then "
          "the target holds and the force is kept (phase hold). The default is longer than "
          "any finger reaches", lower_inclusive=False),
        P("approach_speed", "m/s", 0.005, 0.0, 1.0, "speed of the approach before contact",
          lower_inclusive=False),
        *(P(f"approach_direction_{c}", "1", d, -1.0, 1.0, "direction of approach in the base "
            "frame (normalised)") for c, d in zip(_XYZ, (0.0, -1.0, 0.0), strict=True)),
        *(P(f"explore_axis_{c}", "1", d, -1.0, 1.0, "the tip moves along axis x n "
            "(right-hand rule); the default -z moves the default finger's tip towards its "
            "base, so the distal link trails the contact: pushed the other way it jams "
            "(sprag-slip) and vibrates")
          for c, d in zip(_XYZ, (0.0, 0.0, -1.0), strict=True)),
        P("motion", "1", 0.0, 0.0, 1.0, "exploratory motion: 0 slides the contact point "
          "along axis x n at tangential_speed, 1 rolls the fingertip about the tangent axis "
          "perpendicular to it at roll_rate"),
        P("roll_rate", "rad/s", 0.3, 0.0, 10.0, "rotation rate of the fingertip about the "
          "tangent axis through the contact while rolling (motion = 1)"),
        P("roll_lag_limit", "rad", 0.05, 0.0, 10.0, "largest rotation error of a roll: the "
          "commanded turn waits while the fingertip lags it by this much (170 ms of "
          "roll_rate's default), so a roll the finger cannot follow holds its torque instead "
          "of winding the position loop up", lower_inclusive=False),
        P("roll_length", "m", 0.02, 0.0, 1.0, "weight of the rotation rows of the stacked "
          "Jacobian against its translation rows while rolling: a rotation error of 1 rad "
          "counts as much as a slip of roll_length. Where the roll must slip s per radian "
          "the position PID sees the fraction L^2 / (L^2 + s^2) of the rotation error (the "
          "direction of the roll does not depend on L); twice the fingertip radius passes "
          "all of it where the finger can roll and 11 % at sphere_3d's flexed posture "
          "(s = 57 mm), which the integral still tracks", lower_inclusive=False),
    )


def _sensing_parameters() -> tuple:
    """The compensation, the sequence's thresholds and the constraint frame's filters."""
    P = Parameter
    return (
        P("friction_compensation", "1", 0.0, 0.0, 1.0, "1 to add tau_f = J^T f_f (eq. 5)"),
        P("spin_compensation", "1", 0.0, 0.0, 1.0, "1 to add J_w^T (-q n), which cancels "
          "the IT-sensed spin torque q about the normal n (low-passed and scaled like the "
          "friction compensation)"),
        P("compensation_gain", "1", 0.9, 0.0, 1.0, "fraction of the measured friction that is "
          "compensated: while the tip sticks the measured friction is the reaction to the "
          "applied force, so compensation is positive feedback of this gain, which must stay "
          "below 1 (and below the inverse resonance peak of the elastic finger)"),
        P("hold_compensation_gain", "1", 0.0, 0.0, 1.0, "compensation_gain once a slide "
          "holds (phase hold), where lower: the held tip sticks, so the compensation is only "
          "the positive feedback of the friction the servo itself applies, which leaves the "
          "loop about 1 / compensation_gain of gain margin, and there is no breakaway left to "
          "speed up"),
        P("hold_integration", "1", 0.0, 0.0, 1.0, "fraction of the position error the "
          "position law integrates once a slide holds (phase hold): static friction holds the "
          "tip short of its target, and an integral that kept winding against it would push "
          "until the tip breaks away and jolts the contact force (a hunting limit cycle, "
          "Armstrong and Amin 1996); 0 keeps the integral's push as the slide left it"),
        P("hold_fade", "s", 0.3, 0.0, 10.0, "time over which the compensation gain falls to "
          "hold_compensation_gain on entering hold, so the tangential load falls without a "
          "jolt", lower_inclusive=False),
        P("compensation_filter", "s", 0.014, 0.0, 1.0, "time constant of the low-pass on the "
          "measured friction before it is compensated: fed back unfiltered, the friction's own "
          "damping (bristle and viscous terms) is cancelled with it and the elastic modes "
          f"go unstable while sliding; {_ROBUST}"),
        P("contact_threshold", "N", 0.05, 0.0, 10.0, "normal force that counts as contact; "
          "about 15 Nano17 resolution counts", lower_inclusive=False),
        P("press_tolerance", "1", 0.05, 0.0, 1.0, "relative force error that counts as "
          "reached while pressing", lower_inclusive=False),
        P("press_dwell", "s", 0.1, 0.0, 10.0, "time the force must stay within tolerance "
          "before exploring"),
        P("press_filter", "s", 0.01, 0.0, 1.0, "time constant of the force average that "
          "the press tolerance is checked on, so that sensor noise does not restart the dwell"),
        P("frame_filter", "s", 0.03, 0.0, 1.0, "time constant of the average of the IT contact "
          f"point and normal that locate the constraint frame; {_ROBUST}"),
        P("deflection_compensation", "1", 1.0, 0.0, 1.0, "1 to locate the reported contact "
          "with the link angles estimated as theta - tau / K (the joints' quasi-static "
          "deflection), 0 with the actuator angles"),
        P("jacobian_damping", "m", 2e-3, 0.0, 1.0, "damping of the pseudo-inverse (eq. 3)"),
    )


# Taring, as a robot does before touching: the wrench read in free space during the first
# tare_time of the approach is averaged and subtracted from every later reading, so the
# sensor's offset (and its drift up to then) does not enter IT sensing or the force law.
# The tare is held in whole counts of the sensor's resolution, as a sensor's own bias
# command keeps it, so the tared readings stay on the sensor's grid and the average of
# free-space noise (a sixth of a count for the Nano17 over 40 ms) subtracts nothing.
# The plant's sensor wrench is the contact wrench alone (the fingertip's weight is lumped
# into the distal link's mass), so the tare leaves no posture-dependent gravity error.
_TARE_PARAMETERS = (
    Parameter("tare", "1", 1.0, 0.0, 1.0, "1 to tare the sensor in free space: the wrench "
              "averaged over the first tare_time of the approach is subtracted from every "
              "reading (the finger must start clear of the object by approach_speed * "
              "tare_time)"),
    Parameter("tare_time", "s", 0.04, 0.0, 10.0, "how long the tare averages the wrench "
              "at the start of the approach: 0.2 mm at approach_speed's default, inside the "
              "0.3 mm gap the scenarios start with"),
    Parameter("tare_force_step", "N", 0.0, 0.0, 1.0, "the force tare is held in whole "
              "multiples of this (the sensor's force resolution; 0: not rounded)"),
    Parameter("tare_torque_step", "N m", 0.0, 0.0, 1.0, "the torque tare is held in whole "
              "multiples of this (the sensor's torque resolution; 0: not rounded)"),
)


def model_parameters(finger) -> tuple:
    """The controller's model of ``finger``: parameters ``model_<name>`` mirroring the plant's.

    There is one for each plant parameter the finger's kinematics, fingertip or joint
    stiffnesses depend on, with the same unit, range and default as the plant's.
    """
    syms = finger.parameter_set.symbols()
    q, point = ca.SX.sym("q", finger.n_joints), ca.SX.sym("point", 3)
    used = ca.vertcat(*(ca.vec(e) for e in (*finger.point_jacobian(q, point, syms),
                                             *finger.frame_jacobian(q, syms))))
    tip_names = ("tip_offset", "tip_radius", *(f"tip_semi_axis_{a}" for a in _XYZ))
    stiffness = tuple(f"joint{i}_stiffness" for i in range(1, finger.n_joints + 1))
    out = []
    for i, par in enumerate(finger.parameters):
        if par.name in tip_names + stiffness or ca.depends_on(used, syms[i]):
            out.append(replace(par, name=f"{MODEL_PREFIX}{par.name}",
                               description=f"the controller's model of the plant's "
                               f"{par.name}: {par.description}"))
    return tuple(out)


def sensor_frame_tip(finger, value):
    """The fingertip surface in the sensor frame, as the IT sensing assumes it.

    Parameters
    ----------
    finger : FingerModel
        The finger whose fingertip kind is used.
    value : callable
        ``value`` gives a plant parameter's value by name, a number (SI units) or a symbol.
    """
    offset = value("tip_offset")
    center = ca.vertcat(offset, 0.0, 0.0) if isinstance(offset, ca.SX) else (offset, 0.0, 0.0)
    return tip_surface(finger.tip, value, center, None)


@dataclass(frozen=True)
class HybridController:
    """The controller block and what is needed to start it.

    Attributes
    ----------
    block : Block
        Inputs ``force`` (N) and ``torque`` (N m) as measured in the sensor frame and
        ``theta`` (rad), the measured joint angles; output ``tau`` (N m) and logged signals.
    initial_state : casadi.Function
        ``(theta, tau, p) -> x0``: the state at rest before the approach, its position
        integral set so that the first command is ``tau`` (bumpless start).
    """

    block: Block
    initial_state: ca.Function

    def x0(self, theta, tau, p=None) -> np.ndarray:
        """The state at rest before the approach, as :attr:`initial_state` gives it.

        Parameters
        ----------
        theta : array_like
            Measured joint angles (rad).
        tau : array_like
            Joint torques (N m) the first command should be.
        p : array_like, optional
            The block's parameter vector (SI units); its defaults if None.
        """
        p = self.block.default_parameters() if p is None else p
        return np.asarray(self.initial_state(theta, tau, p)).ravel()


@dataclass(frozen=True)
class _Model:
    """The controller's symbolic view of the finger during one period.

    It holds the parameters ``P`` and states ``X`` by name, and the kinematics of its model
    of the finger.
    """

    finger: object
    P: dict
    X: dict
    plant_p: ca.SX
    tip: object
    period: float

    @property
    def n(self) -> int:
        return self.finger.n_joints

    @property
    def stiffness(self):
        return ca.vertcat(*(self.P[f"{MODEL_PREFIX}joint{i}_stiffness"]
                            for i in range(1, self.n + 1)))

    def point_kinematics(self, q, point):
        """Base-frame position (m) and Jacobian (m/rad) of ``point`` in the sensor frame."""
        return self.finger.point_jacobian(q, point, self.plant_p)

    def frame(self, q):
        """Sensor origin (m), rotation and angular-velocity Jacobian at the angles ``q``."""
        origin, _ = self.point_kinematics(q, ca.DM.zeros(3))
        rotation, angular = self.finger.frame_jacobian(q, self.plant_p)
        return origin, rotation, angular

    def approach(self):
        """The unit approach direction."""
        approach = self.direction("approach_direction")
        return approach / ca.norm_2(approach)

    def direction(self, prefix):
        """The 3-vector of parameters ``<prefix>_x``, ``_y``, ``_z``."""
        return ca.vertcat(*(self.P[f"{prefix}_{c}"] for c in _XYZ))


def build_hybrid_controller(finger, period: float,
                            sensing_options: dict | None = None) -> HybridController:
    """Build the hybrid controller.

    Parameters
    ----------
    finger : FingerModel
        The controller's model of the finger: its kinematics (the base-frame position and
        Jacobian of points fixed in the sensor frame, the sensor rotation and angular-velocity
        Jacobian), the fingertip surface the IT sensing assumes, and the series stiffness of
        each joint. Every plant parameter these depend on becomes a controller parameter
        ``model_<name>`` (:func:`model_parameters`), which the runner sets to the plant's
        value: one compiled loop serves any finger geometry or stiffness, and a study of model
        errors sets them apart. The loop itself runs on the actuator angles (collocated with
        the torques, so the elasticity cannot destabilise it); the contact centroid and normal
        it reports in the base frame, which the surface estimator uses, are located with the
        link angles estimated as ``theta - tau / K`` from the previous command (the
        quasi-static deflection).
    period : float
        Control period (s).
    sensing_options : dict, optional
        Passed to :func:`itsense_cosim.sensing.contact_expressions`.
    """
    params = controller_parameters() + model_parameters(finger)
    p = ca.SX.sym("p", len(params))
    P = {par.name: p[i] for i, par in enumerate(params)}
    plant_p = ca.vertcat(*(P.get(f"{MODEL_PREFIX}{name}", default)
                           for name, default in zip(finger.parameter_names, finger.p_default(),
                                                    strict=True)))
    n = finger.n_joints
    layout = _state_layout(n)
    x = ca.SX.sym("x", sum(size for _, size, _ in layout))
    X, offset = {}, 0
    for name, size, _ in layout:
        X[name] = x[offset:offset + size]
        offset += size
    model = _Model(finger, P, X, plant_p,
                   sensor_frame_tip(finger, lambda name: P[f"{MODEL_PREFIX}{name}"]), period)
    force, torque = ca.SX.sym("force", 3), ca.SX.sym("torque", 3)
    theta = ca.SX.sym("theta", n)
    outputs, states = _period(model, force, torque, theta, sensing_options)
    x_next = _pack(layout, **states)
    in_names = ["x", "force", "torque", "theta", "p"]
    # Common subexpressions (the forward kinematics evaluated for several points) are
    # merged once here rather than evaluated again in every period.
    opts = {"cse": True}
    output_fn = ca.Function("controller_output", [x, force, torque, theta, p],
                            list(outputs.values()), in_names, list(outputs), opts)
    update_fn = ca.Function("controller_update", [x, force, torque, theta, p], [x_next],
                            in_names, ["x_next"], opts)
    joints = tuple(str(i + 1) for i in range(n))
    block = Block(
        name="controller",
        inputs=(Port("force", 3, "N", "measured force on the fingertip, sensor frame", _XYZ),
                Port("torque", 3, "N m", "measured torque about the sensor origin", _XYZ),
                Port("theta", n, "rad", "measured joint angles", joints)),
        outputs=_output_ports(joints),
        states=tuple(Port(name, size, unit) for name, size, unit in layout),
        parameters=params,
        output=output_fn,
        update=update_fn,
        feedthrough=True,
        info={"period": period},
    )
    return HybridController(block, _initial_state(model, layout, p))


def _state_layout(n: int) -> tuple:
    """The controller's states as ``(name, size, unit)``, in state-vector order."""
    return (("phase", 1, "1"), ("dwell", 1, "s"), ("force_mean", 1, "N"), ("target", 3, "m"),
            ("friction_mean", 3, "N"), ("spin_mean", 1, "N m"), ("roll_error", 3, "rad"),
            ("force_int", n, "N m s"), ("force_prev", n, "N m"), ("force_der", n, "N m/s"),
            ("pos_int", n, "rad s"), ("pos_prev", n, "rad"), ("pos_der", n, "rad/s"),
            ("theta_prev", n, "rad"), ("theta_rate", n, "rad/s"), ("tau_prev", n, "N m"),
            ("last_normal", 3, "1"), ("last_point", 3, "m"),
            ("tare_wrench", 6, "1"), ("tare_count", 1, "1"), ("explored", 1, "m"))


def _period(model: _Model, force, torque, theta, sensing_options):
    """One control period: the outputs by port name and the next states by name."""
    P, X = model.P, model.X
    # IT sensing and the laws read the tared wrench.
    force_t, torque_t, tare_wrench, tare_count = _tared(force, torque, X, P, model.period)
    contact = contact_expressions(force_t, torque_t, model.tip, **(sensing_options or {}))
    _, rot, jac_w = model.frame(theta)
    valid = contact["valid"] * (contact["normal_force"] > P["contact_threshold"])
    f_n = valid * contact["normal_force"]
    point_s, normal, position, jac = _constraint_frame(model, contact, valid, theta, rot)
    phases = _phases(model, f_n, valid)
    position_law = _position_law(model, phases, normal, position, jac, jac_w, theta)
    compensation = _compensation(model, phases, contact, valid, force_t, rot, normal, jac,
                                 jac_w)
    # Actuator rates by a filtered difference of the measured angles (encoders give angles).
    theta_rate = ((P["position_tf"] * X["theta_rate"] + theta - X["theta_prev"])
                  / (P["position_tf"] + model.period))
    predicted = valid * (phases["next_phase"] >= 2) * _force_prediction(
        model, normal, jac, theta_rate, compensation["friction_mean"], f_n)
    force_law = _force_law(model, phases, normal, jac, f_n, predicted)
    tau_v = -_joint_damping(P) * theta_rate
    limit = P["torque_limit"]
    tau = ca.fmin(ca.fmax(position_law.pop("tau_q") + force_law.pop("tau_n")
                          + compensation["friction_torque"]
                          + compensation["spin_compensation_torque"] + tau_v, -limit), limit)
    point_world, normal_world = _reported_contact(model, contact, valid, theta)
    states = dict(phase=phases["next_phase"], dwell=phases["dwell"],
                  force_mean=phases["force_mean"], target=position_law["target"],
                  friction_mean=compensation.pop("friction_mean"),
                  spin_mean=compensation.pop("spin_mean"), **force_law,
                  **{k: v for k, v in position_law.items() if k != "target"},
                  theta_prev=theta, theta_rate=theta_rate, tau_prev=tau, last_normal=normal,
                  last_point=point_s, tare_wrench=tare_wrench, tare_count=tare_count,
                  explored=phases["explored"])
    outputs = {
        "tau": tau,
        "phase": phases["next_phase"],
        "contact_valid": valid,
        "sensed_normal_force": f_n,
        "sensed_contact_point": point_world,
        "sensed_normal": normal_world,
        "friction_torque": compensation["friction_torque"],
        "sensed_spin_torque": compensation["sensed_spin_torque"],
        "spin_compensation_torque": compensation["spin_compensation_torque"],
        "target": position_law["target"],
    }
    return outputs, states


def _constraint_frame(model: _Model, contact, valid, theta, rot):
    """The constraint frame, averaged over ``frame_filter``.

    That is the contact point (sensor frame, m) and unit normal (base frame), and the
    point's base-frame position (m) and Jacobian (m/rad).
    """
    P, X = model.P, model.X
    approach = model.approach()
    # Before contact the controlled point is the tip point that will touch first.
    approach_point = model.tip.support_point(ca.mtimes(rot.T, approach))
    # The IT estimates carry the sensor noise, and unfiltered they dither the position loop
    # through its derivative term and the Jacobian, which is enough to break stiction.
    blend = model.period / (P["frame_filter"] + model.period)
    point_s = ca.if_else(X["phase"] == 0, approach_point, X["last_point"])
    point_s = ca.if_else(valid, point_s + blend * (contact["point"] - point_s), point_s)
    normal = X["last_normal"] + valid * blend * (ca.mtimes(rot, contact["normal"])
                                                 - X["last_normal"])
    normal = normal / ca.norm_2(normal)
    position, jac = model.point_kinematics(theta, point_s)
    return point_s, normal, position, jac


def _phases(model: _Model, f_n, valid) -> dict:
    """The experiment's sequence (section 4): approach, press, explore, hold.

    Approach -> press on contact; press -> explore once the force has stayed near f_d for
    ``press_dwell``; explore -> hold once a slide has covered ``explore_length``. The dwell
    (s) is the time spent near f_d while pressing, then the time spent holding.
    """
    P, X, period = model.P, model.X, model.period
    phase = X["phase"]
    force_mean = (P["press_filter"] * X["force_mean"] + period * f_n) / (P["press_filter"]
                                                                         + period)
    near = ca.fabs(force_mean - P["normal_force"]) <= P["press_tolerance"] * P["normal_force"]
    # The dwell also times the hold, over which the compensation fades (_compensation).
    dwell = ca.if_else((phase == 1) * near + (phase == 3), X["dwell"] + period, 0.0)
    next_phase = ca.if_else(phase == 0, ca.if_else(valid, 1, 0),
                            ca.if_else(phase == 1, ca.if_else(dwell >= P["press_dwell"], 2, 1),
                                       ca.if_else(X["explored"] >= P["explore_length"], 3, 2)))
    moving = next_phase == 2
    explored = X["explored"] + moving * (1 - P["motion"]) * P["tangential_speed"] * period
    return dict(next_phase=next_phase, dwell=dwell, force_mean=force_mean, explored=explored,
                in_contact=next_phase >= 1, moving=moving)


def _position_law(model: _Model, phases, normal, position, jac, jac_w, theta) -> dict:
    """Eqs. 3-4: the position law's PID torque ``tau_q`` (N m) with its next states.

    The target's offset in the tangent plane (or, rolling, the rotation error) goes through
    the damped pseudo-inverse to joint errors ``delta_q``, on which the PID acts; while
    holding, the integral takes ``hold_integration`` of them.
    """
    P, X, period = model.P, model.X, model.period
    in_contact, moving = phases["in_contact"], phases["moving"]
    # The target moves along the approach direction, then is held in the tangent plane and,
    # while exploring, advanced along axis x n. Its normal component is re-anchored to the
    # measured point so it never drifts into or away from the surface.
    proj = ca.if_else(in_contact, tangent_projector(normal), ca.DM.eye(3))
    tangent = ca.cross(model.direction("explore_axis"), normal)
    tangent = tangent / ca.fmax(ca.norm_2(tangent), 1e-12)
    approach = model.approach()
    # While rolling the target follows the contact (no translation is demanded: the
    # contact point legitimately moves as the tip rolls) and the rotation error drives.
    rolling = P["motion"] * moving
    target = ca.if_else(
        in_contact,
        position + ca.mtimes(proj, X["target"] - position)
        + ca.if_else(moving, P["tangential_speed"] * period, 0.0) * tangent,
        X["target"] + P["approach_speed"] * period * approach)
    target = ca.if_else(rolling, position, target)
    delta = ca.mtimes(proj, target - position)
    roll_error = _roll_error(model, rolling, proj, tangent, normal, jac_w, theta)
    weights = ca.vertcat(ca.DM.ones(3), rolling * P["roll_length"] * ca.DM.ones(3))
    inverse = damped_pseudo_inverse(ca.vertcat(jac, jac_w), P["jacobian_damping"], weights)
    delta_q = ca.mtimes(inverse, ca.vertcat(delta, roll_error))
    holding = phases["next_phase"] == 3
    tau_q, q_int, q_prev, q_der = pid_update(
        delta_q, X["pos_int"], X["pos_prev"], X["pos_der"],
        (P["position_kp"] * _force_schedule(P), P["position_ki"], P["position_kd"],
         P["position_tf"]), period, P["integral_limit"], 1.0,
        integrated=ca.if_else(holding, P["hold_integration"], 1.0) * delta_q)
    return dict(tau_q=tau_q, target=target, roll_error=roll_error, pos_int=q_int,
                pos_prev=q_prev, pos_der=q_der)


def _force_schedule(P):
    """The position law's proportional gain over its value at ``position_schedule_force``.

    ``max(1, f_d / position_schedule_force)``, at most ``position_schedule_limit``."""
    return ca.fmin(P["position_schedule_limit"],
                   ca.fmax(1.0, P["normal_force"] / P["position_schedule_force"]))


def _roll_error(model: _Model, rolling, proj, tangent, normal, jac_w, theta):
    """The rotation still owed to a roll along ``tangent`` (rad).

    It is bounded by ``roll_lag_limit``, and zero unless ``rolling``.
    """
    P, X = model.P, model.X
    # Rolling along the tangent t turns the tip about t x n (n points into the object); the
    # rotation measured over the period is J_w times the joints' change.
    roll_axis = ca.cross(tangent, normal)
    roll_error = rolling * ca.mtimes(
        proj, X["roll_error"] + P["roll_rate"] * model.period * roll_axis
        - ca.mtimes(jac_w, theta - X["theta_prev"]))
    # The norm is smoothed at 1e-12 rad: a finger that is not rolling has no error, and the
    # loop-design tools differentiate the step there (|r| has no derivative at 0).
    return roll_error * ca.fmin(1.0, P["roll_lag_limit"]
                                / ca.sqrt(ca.sumsqr(roll_error) + 1e-24))


def _force_law(model: _Model, phases, normal, jac, f_n, predicted) -> dict:
    """Eqs. 1-2: the force law's torque ``tau_n`` (N m) with the PID's next states.

    That is the feed-forward ``f_d J^T n`` plus the PID action on ``J^T e_n``, in contact
    only. The integral accumulates the error of ``f_n + predicted`` (N), the measured normal
    force and its predicted change (:func:`_force_prediction`).
    """
    P, X = model.P, model.X
    in_contact = phases["in_contact"]
    e_tau = normal_force_error_torque(jac, normal, f_n, P["normal_force"])
    pid_f, f_int, f_prev, f_der = pid_update(
        e_tau, X["force_int"], X["force_prev"], X["force_der"],
        (P["force_kp"], P["force_ki"], P["force_kd"], P["force_tf"]),
        model.period, P["integral_limit"], in_contact,
        integrated=e_tau - predicted * ca.mtimes(jac.T, normal))
    tau_n = in_contact * normal_force_torque(jac, normal, P["normal_force"], pid_f)
    return dict(tau_n=tau_n, force_int=f_int, force_prev=f_prev, force_der=f_der)


def _force_prediction(model: _Model, normal, jac, theta_rate, friction, f_n):
    """The change (N) of the normal force the latency beyond ``damping_latency`` hides.

    With the contact held along ``n`` and the joints' springs ``K`` in series, the
    actuator rates move the force at ``J^T n . dtheta/dt / (n^T J K^-1 J^T n)``;
    ``force_prediction`` times the latency beyond ``damping_latency`` of that, with friction
    compensation only, faded in by :func:`_jamming_ratio` of the measured ``friction`` (N,
    base frame) and normal force ``f_n`` (N) between ``jamming_ratio_off`` and
    ``jamming_ratio_full``. ``theta_rate`` is the filtered actuator rates (rad/s).
    """
    P = model.P
    horizon = P["force_prediction"] * ca.fmax(
        0.0, P["model_sensor_latency"] - P["damping_latency"])
    along = ca.mtimes(jac.T, normal)
    compliance = ca.fmax(ca.dot(along, along / model.stiffness), 1e-300)
    ratio = _jamming_ratio(model, normal, jac, friction, f_n)
    fade = ca.fmin(1.0, ca.fmax(0.0, (P["jamming_ratio_off"] - ratio)
                                / (P["jamming_ratio_off"] - P["jamming_ratio_full"])))
    return (P["friction_compensation"] * fade * horizon * ca.dot(along, theta_rate)
            / compliance)


def _jamming_ratio(model: _Model, normal, jac, friction, f_n):
    """``n^T C w / n^T C n``: the friction's share in the contact's normal compliance.

    ``C = J K^-1 J^T`` is the compliance the joints' springs give the contact point (m/N)
    and ``w = n - friction / f_n`` the direction the finger pushes the object in, the
    measured ``friction`` (N, base frame) riding on the normal force ``f_n`` (N, floored at
    ``contact_threshold``). Below 1 the friction stiffens the normal direction (the actuators
    change the force faster), at 0 the finger jams (sprag), below it the force runs away.
    """
    P = model.P
    along = ca.mtimes(jac.T, normal)
    push = ca.mtimes(jac.T, normal - friction / ca.fmax(f_n, P["contact_threshold"]))
    return (ca.dot(along, push / model.stiffness)
            / ca.fmax(ca.dot(along, along / model.stiffness), 1e-300))


def _joint_damping(P):
    """The damping (N m s/rad) injected from the actuator rates: ``joint_damping`` times
    ``(model_sensor_latency / damping_latency) ** (1/3)`` where that ratio exceeds 1. ``P``
    maps the controller's parameter names to their (symbolic) values."""
    ratio = ca.fmax(1.0, P["model_sensor_latency"] / P["damping_latency"])
    return P["joint_damping"] * ratio ** (1.0 / 3.0)


def _compensation(model: _Model, phases, contact, valid, force_t, rot, normal, jac,
                  jac_w) -> dict:
    """Eq. 5 and its spin counterpart: the friction and spin compensation torques (N m).

    They are ``tau_f = J^T f_f`` and ``J_w^T (-q n)`` of the measured friction and spin
    torque, low-passed over ``compensation_filter`` and scaled by ``compensation_gain``,
    from the exploration on; holding, the gain falls to ``hold_compensation_gain`` over
    ``hold_fade``.
    """
    P, X, period = model.P, model.X, model.period
    exploring = phases["next_phase"] >= 2
    gain = P["compensation_gain"] - (phases["next_phase"] == 3) * ca.fmin(
        1.0, phases["dwell"] / P["hold_fade"]) * ca.fmax(
        0.0, P["compensation_gain"] - P["hold_compensation_gain"])
    f_tip_world = ca.mtimes(rot, force_t)
    friction_now = valid * (f_tip_world - ca.dot(f_tip_world, normal) * normal)
    friction_mean = ((P["compensation_filter"] * X["friction_mean"] + period * friction_now)
                     / (P["compensation_filter"] + period))
    tau_f = (P["friction_compensation"] * gain * exploring
             * friction_compensation_torque(jac, friction_mean, normal))
    spin_now = valid * contact["spin_torque"]
    spin_mean = ((P["compensation_filter"] * X["spin_mean"] + period * spin_now)
                 / (P["compensation_filter"] + period))
    tau_s = (P["spin_compensation"] * gain * exploring
             * spin_compensation_torque(jac_w, spin_mean, normal))
    return dict(friction_torque=tau_f, spin_compensation_torque=tau_s,
                sensed_spin_torque=spin_now, friction_mean=friction_mean,
                spin_mean=spin_mean)


def _reported_contact(model: _Model, contact, valid, theta):
    """The IT contact centroid (m) and normal in the base frame, located with the link angles.

    The link angles are the actuator angles less the springs' deflection under the last
    command (the encoders are on the actuator side). Zero without a valid contact.
    """
    links = theta - model.P["deflection_compensation"] * model.X["tau_prev"] / model.stiffness
    link_origin, link_rot, _ = model.frame(links)
    point = ca.if_else(valid, link_origin + ca.mtimes(link_rot, contact["point"]),
                       ca.DM.zeros(3))
    normal = ca.if_else(valid, ca.mtimes(link_rot, contact["normal"]), ca.DM.zeros(3))
    return point, normal


def _output_ports(joints: tuple) -> tuple:
    """The controller's output ports, in output order."""
    n = len(joints)
    return (
        Port("tau", n, "N m", "commanded actuator torques", joints),
        Port("phase", 1, "1", "0 approach, 1 press, 2 explore, 3 hold"),
        Port("contact_valid", 1, "1", "1 when IT sensing reports a valid contact"),
        Port("sensed_normal_force", 1, "N", "normal force from IT sensing"),
        Port("sensed_contact_point", 3, "m", "IT contact centroid in the base frame (link "
             "angles estimated)", _XYZ),
        Port("sensed_normal", 3, "1", "IT fingertip normal in the base frame (link angles "
             "estimated)", _XYZ),
        Port("friction_torque", n, "N m", "friction compensation torque tau_f", joints),
        Port("sensed_spin_torque", 1, "N m", "spin torque q about the fingertip normal from "
             "IT sensing"),
        Port("spin_compensation_torque", n, "N m", "spin compensation torque J_w^T (-q n)",
             joints),
        Port("target", 3, "m", "target point of the position loop", _XYZ),
    )


def _initial_state(model: _Model, layout, p) -> ca.Function:
    """``(theta, tau, p) -> x0``: at rest before the approach, commanding ``tau``."""
    n = model.n
    theta0, tau0 = ca.SX.sym("theta0", n), ca.SX.sym("tau0", n)
    approach = model.approach()
    _, rot0, _ = model.frame(theta0)
    point0 = model.tip.support_point(ca.mtimes(rot0.T, approach))
    start, _ = model.point_kinematics(theta0, point0)
    # The finger starts at rest holding its posture (against gravity): the integral starts
    # where it produces the holding torque, so switching the controller on moves nothing.
    pos_int0 = tau0 / ca.fmax(model.P["position_ki"], 1e-12)
    x0 = _pack(layout, target=start, pos_int=pos_int0, theta_prev=theta0, tau_prev=tau0,
               last_normal=approach, last_point=point0)
    return ca.Function("controller_initial_state", [theta0, tau0, p], [x0],
                       ["theta", "tau", "p"], ["x0"])


def _tared(force, torque, X, P, period):
    """The measured wrench less the tare, and the tare's next state.

    While ``tare`` is on, the approach has not touched and fewer than ``tare_time`` periods
    are averaged, each reading joins the running mean, which is subtracted in whole tare
    steps (the first reading, with an offset, reads zero but for the rounding).
    """
    wrench = ca.vertcat(force, torque)
    averaging = (P["tare"] * (X["phase"] == 0)
                 * (X["tare_count"] < ca.floor(P["tare_time"] / period + 0.5)))
    count = X["tare_count"] + averaging
    mean = X["tare_wrench"] + averaging * (wrench - X["tare_wrench"]) / ca.fmax(count, 1.0)
    step = ca.vertcat(*([P["tare_force_step"]] * 3), *([P["tare_torque_step"]] * 3))
    unit = ca.if_else(step > 0, step, 1.0)
    tared = wrench - ca.if_else(step > 0, ca.floor(mean / unit + 0.5) * unit, mean)
    return tared[:3], tared[3:], mean, count


def _pack(layout, **values):
    """The state vector in ``layout`` order; states not given start at zero."""
    parts = []
    for name, size, _ in layout:
        parts.append(values.pop(name) if name in values else ca.DM.zeros(size))
    if values:
        raise KeyError(f"not controller states: {sorted(values)}")
    return ca.vertcat(*parts)
