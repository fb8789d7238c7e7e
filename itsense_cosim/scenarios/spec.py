"""The keys of a scenario file, their SI units, ranges and defaults.

Plant and controller keys are generated from the models' own parameter metadata, so each
parameter is described once. A scenario file is TOML with these tables:

``duration``, ``name``, ``description`` at the top; ``[object]`` (kind, radius, pose);
``[finger]`` (fingertip shape, starting posture); ``[plant]`` (every other plant parameter
by its name: link stiffness, friction, contact); ``[sensor]`` (noise model and seed, bias,
drift and calibration errors); ``[control]`` (rate and controller parameters);
``[model_error]`` (the controller's and estimators' model of the finger against the
plant's: all zero for a perfect model); ``[estimator]``; ``[simulation]``
(integration scheme and step; the plant native or as an FMU under the master).
"""

import math

from ..control.hybrid import controller_parameters
from ..cosim.master import ALGORITHMS
from ..estimation import METHODS
from ..plant.contact import OBJECT_KINDS, TIP_KINDS
from ..plant.finger import build_finger
from ..plant.integrators import RECOMMENDED_STEPS, SCHEMES
from ..plant.urdf import FINGERS, scenario_chain
from ..sensing.sensor_block import DEFAULT_MAX_LATENCY
from ..sensing.sensor_model import ForceTorqueSensor
from .exploration import STRATEGIES
from .schema import Field, Section

__all__ = ["scenario_schema", "OBJECT_KEYS", "CONTROL_KEYS", "CONTROL_SWITCHES", "PLANT_RUNS",
           "MOTIONS", "SENSOR_DERIVED", "MODELLED_LATENCY"]

PLANT_RUNS = ("native", "fmu")
"""How ``simulation.plant`` runs the plant: compiled into the loop, or as an FMU."""


MOTIONS = ("slide", "roll")
"""``control.motion``: the exploratory motion, in the order of the controller's ``motion``
parameter (0, 1)."""

CONTROL_SWITCHES = ("friction_compensation", "spin_compensation", "tare")
"""Controller parameters that are on/off switches (1 or 0), booleans in a scenario."""

SENSOR_DERIVED = {"tare_force_step": "force_resolution", "tare_torque_step": "torque_resolution"}
MODELLED_LATENCY = "model_sensor_latency"
"""The controller parameter set from ``sensor.latency`` and ``model_error.sensor_latency``."""
"""Controller parameters the runner sets from the ``[sensor]`` table (no ``[control]`` key):
the controller holds its tare in counts of the sensor's resolution (none without noise)."""

# [object] key -> plant parameter names it sets.
OBJECT_KEYS = {
    "radius": ("object_radius",),
    "position": ("object_x", "object_y", "object_z"),
    "orientation": ("object_yaw", "object_pitch", "object_roll"),
    "semi_axes": ("object_semi_axis_x", "object_semi_axis_y", "object_semi_axis_z"),
    "quadric_q": ("object_q11", "object_q22", "object_q33", "object_q12", "object_q23",
                  "object_q13"),
    "quadric_p": ("object_p1", "object_p2", "object_p3"),
}
OBJECT_UNITS = {"radius": "m", "position": "m", "orientation": "rad", "semi_axes": "m",
                "quadric_q": "1/m^2", "quadric_p": "1/m"}

# [control] keys that are vectors of controller parameters.
CONTROL_KEYS = {
    "approach_direction": ("approach_direction_x", "approach_direction_y",
                           "approach_direction_z"),
    "explore_axis": ("explore_axis_x", "explore_axis_y", "explore_axis_z"),
}


def _from_parameter(par, **changes) -> Field:
    lower = par.lower if math.isfinite(par.lower) else None
    upper = par.upper if math.isfinite(par.upper) else None
    spec = dict(kind="float", default=par.default, unit=par.unit, lower=lower, upper=upper,
                lower_open=not par.lower_inclusive, description=par.description)
    spec.update(changes)
    return Field(**spec)


def _object_section(kind: str, by_name: dict) -> Section:
    fields = {"kind": Field("str", "cylinder", choices=OBJECT_KINDS,
                            description="shape of the explored object"),
              "placement": Field("str", "position", choices=("position", "below_fingertip"),
                                 description="'position' puts the object at object.position; "
                                 "'below_fingertip' moves it so that its surface lies "
                                 "object.gap from the fingertip along the approach direction "
                                 "(handy when sweeping the radius)"),
              "gap": Field("float", 3e-4, "m", lower=0.0, upper=0.05,
                           description="gap from the fingertip with 'below_fingertip'")}
    for key, names in OBJECT_KEYS.items():
        if all(n in by_name for n in names):
            defaults = tuple(by_name[n].default for n in names)
            if len(names) == 1:
                fields[key] = _from_parameter(by_name[names[0]])
            else:
                fields[key] = Field("vector", defaults, OBJECT_UNITS[key], size=len(names),
                                    description=by_name[names[0]].description)
    return Section(fields, "the explored object; its pose is in the base frame")


def _sensor_section() -> Section:
    nano17 = ForceTorqueSensor()
    return Section({
        "seed": Field("int", 0, lower=0, description="seed of the noise generator"),
        "noise": Field("bool", True, description="false for an ideal sensor (no noise, "
                       "quantisation, filter or delay; the bias, drift and calibration keys "
                       "below still apply)"),
        "force_noise": Field("float", nano17.force_noise[0], "N", lower=0.0,
                             description="white noise standard deviation per force axis"),
        "torque_noise": Field("float", nano17.torque_noise[0], "N m", lower=0.0,
                              description="white noise standard deviation per torque axis"),
        "force_resolution": Field("float", nano17.force_resolution[0], "N", lower=0.0),
        "torque_resolution": Field("float", nano17.torque_resolution[0], "N m", lower=0.0),
        "bandwidth": Field("float", nano17.bandwidth, "Hz", lower=0.0, lower_open=True,
                           description="first-order low-pass -3 dB frequency"),
        "latency": Field("float", 1e-3, "s", lower=0.0, upper=1.0,
                         description="delay from wrench to controller, whole control "
                         "periods (conversion, transfer and computation)"),
        "max_latency": Field("float", DEFAULT_MAX_LATENCY, "s", lower=0.0, upper=1.0,
                             description="longest latency the compiled loop can represent: "
                             "latencies up to it need no recompilation"),
        "bias_force": Field("vector", (0.0, 0.0, 0.0), "N", lower=-10.0, upper=10.0,
                            description="constant offset of the force reading, sensor frame"),
        "bias_torque": Field("vector", (0.0, 0.0, 0.0), "N m", lower=-0.1, upper=0.1,
                             description="constant offset of the torque reading"),
        "bias_drift": Field("vector", (0.0, 0.0, 0.0), "N/s", lower=-1.0, upper=1.0,
                            description="drift of the force offset from the start of the run "
                            "(thermal drift)"),
        "scale_error": Field("float", 0.0, "1", lower=-0.5, upper=0.5, description="relative "
                             "gain error of every axis: a reading is 1 + scale_error times "
                             "the truth"),
        "crosstalk": Field("float", 0.0, "1", lower=-0.2, upper=0.2, description="relative "
                           "coupling: each axis also reads crosstalk times the sum of the two "
                           "other axes of its kind (force or torque)"),
    }, "six-axis force/torque sensor (defaults: ATI Nano17 SI-12-0.12)")


def _control_section() -> Section:
    params = {p.name: p for p in controller_parameters()}
    fields = {"rate": Field("float", 1000.0, "Hz", lower=10.0, upper=1e5,
                            description="control rate")}
    grouped = {n for names in CONTROL_KEYS.values() for n in names}
    for name, par in params.items():
        if name in grouped or name in SENSOR_DERIVED or name == MODELLED_LATENCY:
            continue
        if name in CONTROL_SWITCHES:
            fields[name] = Field("bool", bool(par.default), description=par.description)
        elif name == "motion":
            fields[name] = Field("str", MOTIONS[0], choices=MOTIONS, description="exploratory "
                                 "motion: 'slide' translates the contact point along the "
                                 "surface at tangential_speed (m/s); 'roll' turns the "
                                 "fingertip about the tangent axis through the contact at "
                                 "roll_rate (rad/s), demanding no slip (a least-squares roll: "
                                 "a three-joint finger on a fixed object cannot roll purely "
                                 "except at singular postures); spatial fingers only")
        else:
            fields[name] = _from_parameter(par)
    for key, names in CONTROL_KEYS.items():
        fields[key] = Field("vector", tuple(params[n].default for n in names), "1",
                            description=params[names[0]].description)
    fields["strategy"] = Field("str", "fixed", choices=STRATEGIES, description="exploration "
                               "strategy of the spatial finger: 'fixed' keeps explore_axis, "
                               "'raster' sweeps a square patch back and forth, 'active' "
                               "sweeps it until its quadric estimate is well conditioned, "
                               "then picks the direction that most excites the estimator")
    fields["explore_span"] = Field("float", 0.01, "m", lower=0.0, upper=0.1, lower_open=True,
                                   description="side of the raster's square patch, diameter "
                                   "of the active strategy's disc, about the first explored "
                                   "contact")
    fields["raster_spacing"] = Field("float", 0.0025, "m", lower=0.0, upper=0.1,
                                     lower_open=True, description="distance between two legs "
                                     "of the raster (also the active strategy's first ones)")
    return Section(fields, "hybrid force/position controller")


def _model_error_section() -> Section:
    return Section({
        "link_lengths": Field("float", 0.0, "1", lower=-0.5, upper=0.5, description="relative "
                              "error of the controller's kinematic model: its link lengths "
                              "are the plant's times 1 + link_lengths"),
        "joint_stiffness": Field("float", 0.0, "1", lower=-1.0, lower_open=True, upper=10.0,
                                 description="relative error of the controller's joint "
                                 "stiffnesses (its deflection compensation)"),
        "tip_radius": Field("float", 0.0, "m", lower=-0.005, upper=0.005, description="error "
                            "added to the fingertip radius (each semi-axis of an ellipsoidal "
                            "tip) that IT sensing and the controller's model use"),
        "contact_stiffness": Field("float", 0.0, "1", lower=-1.0, lower_open=True, upper=10.0,
                                   description="relative error of the pad stiffness the "
                                   "estimators' penetration correction uses"),
        "sensor_latency": Field("float", 0.0, "s", lower=-1.0, upper=1.0, description="error "
                                "of the sensor latency the controller knows, added to "
                                "sensor.latency (the modelled latency must stay >= 0)"),
    }, "errors of the model the controller and the estimators have of the finger (0: exact)")


def _schema_chain(finger: dict, folder):
    """The chain ``finger`` names; an unknown built-in name is left to validation."""
    if not finger.get("urdf"):
        name = finger.get("chain")
        return FINGERS[name if name in FINGERS else "planar_two_link"]()
    return scenario_chain(finger, folder)


def scenario_schema(raw: dict | None = None, folder=None) -> Section:
    """The schema for a scenario: every table and key with its unit, range and default.

    Parameters
    ----------
    raw : dict, optional
        The scenario as read, before validation. Its finger (built-in ``finger.chain`` or
        ``finger.urdf``), ``finger.tip``, ``object.kind`` and ``simulation.scheme`` decide
        which plant parameters exist and their defaults; an absent or invalid value takes
        the default (a planar two-link finger with a spherical tip on a cylinder, RK4).
    folder : str or pathlib.Path, optional
        Folder that ``finger.urdf`` is relative to (the scenario file's).

    Returns
    -------
    Section
        The top-level section, whose tables are listed in this module's docstring.
    """
    raw = raw or {}
    obj, finger, sim = (raw.get(t) if isinstance(raw.get(t), dict) else {}
                        for t in ("object", "finger", "simulation"))
    obj_kind = obj.get("kind") if obj.get("kind") in OBJECT_KINDS else "cylinder"
    tip_kind = finger.get("tip") if finger.get("tip") in TIP_KINDS else "sphere"
    scheme = sim.get("scheme") if sim.get("scheme") in SCHEMES else "rk4"
    model = build_finger(_schema_chain(finger, folder), tip=tip_kind, obj=obj_kind)
    by_name = {p.name: p for p in model.parameters}
    mapped = {n for names in OBJECT_KEYS.values() for n in names}
    plant_fields = {name: _from_parameter(p) for name, p in by_name.items()
                    if name not in mapped}
    return Section({
        "name": Field("str", "", description="scenario name (defaults to the file name)"),
        "description": Field("str", "", description="what the scenario shows"),
        "duration": Field("float", 10.0, "s", lower=0.0, upper=3600.0, lower_open=True,
                          description="simulated time"),
        "object": _object_section(obj_kind, by_name),
        "finger": _finger_section(model),
        "plant": Section(plant_fields, "finger, contact and friction parameters by name"),
        "sensor": _sensor_section(),
        "control": _control_section(),
        "model_error": _model_error_section(),
        "estimator": _estimator_section(),
        "simulation": _simulation_section(scheme),
    })


def _finger_section(model) -> Section:
    """``[finger]``: which finger, its fingertip and its posture at rest (from ``model``)."""
    return Section({
        "chain": Field("str", "planar_two_link", choices=tuple(FINGERS),
                       description="the finger: the paper's planar two-link finger, a "
                       "spatial three-joint one (abduction and two flexions) or the "
                       "shipped URDF four_joint (abduction and three flexions); unused "
                       "with finger.urdf"),
        "urdf": Field("str", "", description="a URDF file of a serial finger, relative "
                      "to the scenario file (needs finger.tip_link; joint elasticity, "
                      "damping and rotor inertia are the plant's joint<i>_* keys)"),
        "tip_link": Field("str", "", description="finger.urdf: the fingertip link, whose "
                          "collision sphere is the fingertip"),
        "sensor_frame": Field("str", "", description="finger.urdf: the link or fixed "
                              "joint of the force/torque sensor (default: the tip link)"),
        "base_link": Field("str", "", description="finger.urdf: the chain's base link "
                           "(default: the URDF's root)"),
        "tip": Field("str", "sphere", choices=TIP_KINDS, description="fingertip shape"),
        "initial_joint_angles": Field("vector", tuple(model.nominal_q), "rad",
                                      size=model.n_joints, description="link angles at "
                                      "rest at the start, before the approach"),
    })


def _estimator_section() -> Section:
    """``[estimator]``: the online method the summary reports and its contact preparation."""
    return Section({
        "method": Field("str", "lsq", choices=METHODS,
                        description="online estimator whose estimate the summary reports"),
        "shape": Field("str", "general", choices=("general", "sphere"),
                       description="'sphere' constrains Q = q I (a circle in a planar "
                       "exploration), for objects known to be round"),
        "compare": Field("bool", False, description="also run every other online "
                         "method, for the comparison plot"),
        "record_every": Field("int", 100, lower=1, description="estimator updates "
                              "between two records of the estimate history"),
        "average": Field("int", 1, lower=1, description="consecutive valid contacts "
                         "averaged into one estimator update: the least-squares fits' "
                         "bias grows with the noise variance, which this divides"),
        "penetration_correction": Field("bool", True, description="move each IT contact "
                                        "point out along the normal by the pad's static "
                                        "penetration (f_n / k)^(2/3), k the plant's "
                                        "contact_stiffness (a calibrated pad): IT sensing "
                                        "locates the contact on the undeformed fingertip, "
                                        "which lies inside the object (0.1 mm at 1 N with "
                                        "the default pad, most of the radius error "
                                        "without it)"),
    })


def _simulation_section(scheme: str) -> Section:
    """``[simulation]``, whose default plant step is the recommended one of ``scheme``."""
    return Section({
        # RK4 stays the default: DOPRI5 is faster on smooth runs but bisects at every
        # reversal the sensor noise causes, and ROS2 is for stiff contacts and bristles.
        "scheme": Field("str", "rk4", choices=SCHEMES, description="plant scheme: rk4 "
                        "(explicit), dopri5 (explicit, bisected where its error estimate "
                        "exceeds the tolerance: fastest for a given accuracy where the "
                        "motion is smooth), or ros2 (linearly implicit, L-stable) for "
                        "stiff contact or friction parameters"),
        "plant_step": Field("float", RECOMMENDED_STEPS[scheme], "s", lower=0.0,
                            upper=0.01, lower_open=True, description="plant integration "
                            "step (the longest for dopri5); the control period must be "
                            "a whole multiple of it. Default: the scheme's recommended "
                            "step, 5e-4 s for dopri5, 2e-4 s for rk4, 1e-4 s for the others"),
        "plant": Field("str", "native", choices=PLANT_RUNS, description="'native': the "
                       "plant is compiled into the loop; 'fmu': it runs as a "
                       "Co-Simulation FMU under the co-simulation master"),
        "fmu": Field("str", "", description="plant FMU file (relative to the working "
                     "folder) for plant = 'fmu'; empty: one exported from the plant "
                     "model, scheme and plant_step, cached and reused"),
        "fmi_version": Field("int", 2, lower=2, upper=3, description="FMI version of "
                             "the exported plant FMU (2 or 3)"),
        "algorithm": Field("str", "jacobi", choices=ALGORITHMS, description="master "
                           "algorithm; 'jacobi' reproduces the native loop sample by "
                           "sample, 'gauss-seidel' lets each unit read the outputs its "
                           "drivers have after their step"),
    })
