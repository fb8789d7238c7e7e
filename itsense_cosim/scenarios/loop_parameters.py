"""The parameter values of a scenario's loop, from the scenario's tables.

They are the plant's (``[plant]``, ``[object]`` and where ``object.placement`` puts the
object), the sensor model's (``[sensor]``) and the controller's (``[control]``, and its model
of the finger with the ``[model_error]`` table's errors). Values are in SI units.
"""

import numpy as np

from ..control.hybrid import MODEL_PREFIX, sensor_frame_tip
from ..errors import ScenarioError
from ..sensing.sensor_model import ForceTorqueSensor
from .scenario import Scenario
from .spec import (
    CONTROL_KEYS,
    CONTROL_SWITCHES,
    MODELLED_LATENCY,
    MOTIONS,
    OBJECT_KEYS,
    SENSOR_DERIVED,
)

__all__ = ["plant_overrides", "place_below_fingertip", "controller_vector", "model_errors",
           "sensor_from", "controller_tip"]


def plant_overrides(scenario: Scenario) -> dict:
    """Plant parameter values the ``scenario`` sets: ``[plant]`` by name and ``[object]``.

    The ``[object]`` keys are spread over the plant parameters they stand for (``position``
    over ``object_x``, ``object_y`` and ``object_z``, in m; angles in rad).

    Returns
    -------
    dict
        ``{plant parameter name: value}`` (SI units), to pass to
        :meth:`~itsense_cosim.plant.finger.FingerModel.param_vector`.
    """
    v = scenario.values
    out = dict(v["plant"])
    for key, names in OBJECT_KEYS.items():
        if key in v["object"]:
            value = v["object"][key]
            values = value if isinstance(value, tuple) else (value,)
            out.update(zip(names, values, strict=True))
    return out


def place_below_fingertip(model, p, q0, scenario: Scenario) -> np.ndarray:
    """Move the object so that its surface lies ``object.gap`` from the fingertip.

    The gap (m) is measured along ``control.approach_direction`` at the starting posture
    ``q0``: a cylinder's axis or a sphere's centre lies one radius further on, a plane passes
    through that point facing the tip.

    Parameters
    ----------
    model : FingerModel
        The plant's finger model.
    p : numpy.ndarray
        Plant parameter vector of ``model`` (SI units).
    q0 : numpy.ndarray
        Starting joint angles (rad).
    scenario : Scenario
        The scenario, for its ``[object]`` and ``[control]`` tables.

    Returns
    -------
    numpy.ndarray
        ``p`` with ``object_x``, ``object_y`` and ``object_z`` (m) set.

    Raises
    ------
    ScenarioError
        If the object is not a cylinder, sphere or plane, or the approach direction is zero.
    """
    v = scenario.values
    kind = v["object"]["kind"]
    where = f"{scenario.source}: object.placement"
    if kind not in ("cylinder", "sphere", "plane"):
        raise ScenarioError(f"{where}: 'below_fingertip' places cylinders, spheres and planes, "
                            f"not a {kind}")
    approach = np.asarray(v["control"]["approach_direction"], dtype=float)
    if np.linalg.norm(approach) == 0:
        raise ScenarioError(f"{scenario.source}: control.approach_direction: expected a "
                            "non-zero direction")
    approach = approach / np.linalg.norm(approach)
    origin = np.asarray(model.point_jacobian(q0, np.zeros(3), p)[0]).ravel()
    rot = np.column_stack([np.asarray(model.point_jacobian(q0, e, p)[0]).ravel() - origin
                           for e in np.eye(3)])
    tip = controller_tip(model, p)
    touch = origin + rot @ np.asarray(tip.support_point(rot.T @ approach)).ravel()
    surface = touch + v["object"]["gap"] * approach
    centre = surface + (v["object"]["radius"] if kind != "plane" else 0.0) * approach
    values = model.parameter_set.as_dict(p)
    values.update(object_x=centre[0], object_y=centre[1], object_z=centre[2])
    return model.parameter_set.vector(values)


def controller_vector(scenario: Scenario, ctrl, model, p_plant) -> np.ndarray:
    """The controller's parameter vector, from the ``[control]`` and ``[model_error]`` tables.

    It holds the ``[control]`` table's values, the tare steps (N, N m) from the ``[sensor]``
    resolutions (zero without noise), the modelled sensor latency (s), and the controller's
    model of the finger (``model_*``): the plant's parameters with the ``[model_error]``
    table's errors (:func:`model_errors`).

    Parameters
    ----------
    scenario : Scenario
        The scenario whose tables give the values.
    ctrl : Block
        The controller block; its ``parameters`` give the vector's order.
    model : FingerModel
        The plant's finger model.
    p_plant : numpy.ndarray
        Plant parameter vector of ``model`` (SI units).

    Returns
    -------
    numpy.ndarray
        One value per parameter of ``ctrl`` (SI units).

    Raises
    ------
    ScenarioError
        If a model error leaves a fingertip semi-axis <= 0 m or the modelled latency < 0 s.
    """
    c = dict(scenario.values["control"])
    c.pop("rate")
    for key, names in CONTROL_KEYS.items():
        c.update(zip(names, c.pop(key), strict=True))
    for name in CONTROL_SWITCHES:
        c[name] = float(c[name])
    c["motion"] = float(MOTIONS.index(c["motion"]))
    sensor = scenario.values["sensor"]
    c.update({name: sensor[key] if sensor["noise"] else 0.0
              for name, key in SENSOR_DERIVED.items()})
    for name, value in model_errors(scenario, model.parameter_set.as_dict(p_plant)).items():
        c[f"{MODEL_PREFIX}{name}"] = value
    c[MODELLED_LATENCY] = _modelled_latency(scenario)
    return np.array([float(c[par.name]) for par in ctrl.parameters])


def model_errors(scenario: Scenario, values: dict) -> dict:
    """The plant parameters as the controller models them, with the ``[model_error]`` errors.

    Link lengths and joint stiffnesses are scaled by one plus their relative error; the
    fingertip radius (each semi-axis) is moved by its error (m).

    Parameters
    ----------
    scenario : Scenario
        The scenario, for its ``[model_error]`` table.
    values : dict
        ``{plant parameter name: value}`` (SI units).

    Returns
    -------
    dict
        ``values`` with the errors applied.

    Raises
    ------
    ScenarioError
        If ``model_error.tip_radius`` leaves a modelled radius or semi-axis <= 0 m.
    """
    err = scenario.values["model_error"]
    out = dict(values)
    for name, value in values.items():
        if name.startswith("link") and name.endswith("_length"):
            out[name] = value * (1.0 + err["link_lengths"])
        elif name.startswith("joint") and name.endswith("_stiffness"):
            out[name] = value * (1.0 + err["joint_stiffness"])
        elif name == "tip_radius" or name.startswith("tip_semi_axis_"):
            out[name] = value + err["tip_radius"]
            if not out[name] > 0:
                raise ScenarioError(f"{scenario.source}: model_error.tip_radius: expected an "
                                    f"error leaving the modelled {name} > 0, got "
                                    f"{err['tip_radius']:g} m on {value:g} m")
    return out


def _modelled_latency(scenario: Scenario) -> float:
    """The sensor latency (s) the controller knows: ``sensor.latency`` plus
    ``model_error.sensor_latency``."""
    error = scenario.values["model_error"]["sensor_latency"]
    latency = scenario.values["sensor"]["latency"] + error
    if latency < 0:
        raise ScenarioError(f"{scenario.source}: model_error.sensor_latency: expected an error "
                            f"leaving the modelled latency >= 0 s, got {error:g} s on "
                            f"{scenario.values['sensor']['latency']:g} s")
    return latency


def sensor_from(scenario: Scenario) -> ForceTorqueSensor:
    """The force/torque sensor model of the ``scenario``'s ``[sensor]`` table.

    With ``noise = false`` the model has no noise and no quantisation; its bias, drift and
    calibration errors are kept either way.

    Returns
    -------
    ForceTorqueSensor
        The sensor model (SI units: N, N m, Hz).
    """
    s = scenario.values["sensor"]
    errors = dict(force_bias=s["bias_force"], torque_bias=s["bias_torque"],
                  force_drift=s["bias_drift"], scale_error=s["scale_error"],
                  crosstalk=s["crosstalk"])
    if not s["noise"]:
        return ForceTorqueSensor.ideal(bandwidth=s["bandwidth"], **errors)
    return ForceTorqueSensor(force_noise=s["force_noise"], torque_noise=s["torque_noise"],
                             force_resolution=s["force_resolution"],
                             torque_resolution=s["torque_resolution"],
                             bandwidth=s["bandwidth"], **errors)


def controller_tip(model, p):
    """The fingertip surface in the sensor frame, as the IT sensing assumes it.

    Parameters
    ----------
    model : FingerModel
        The finger whose fingertip kind is used.
    p : numpy.ndarray
        Plant parameter vector of ``model`` (SI units) giving the tip's size and offset (m).

    Returns
    -------
    Surface
        The fingertip surface (:func:`~itsense_cosim.control.hybrid.sensor_frame_tip`).
    """
    return sensor_frame_tip(model, model.parameter_set.as_dict(p).__getitem__)
