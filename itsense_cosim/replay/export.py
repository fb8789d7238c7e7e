"""A simulated run's sensor readings as a wrench log, for a replay.

The wrench is what the controller read (the time series' ``measured_force_*`` and
``measured_torque_*``: noise, quantisation, bias and latency included, before its tare).
The pose is where the controller placed the sensor when it located its contacts: its
model's forward kinematics at the link angles it estimates, the actuator angles less the
springs' deflection under its previous command. A replay with that pose reproduces the
run's base-frame contacts; ``pose="true"`` gives the plant's true sensor pose instead.
"""

import numpy as np

from ..control.hybrid import MODEL_PREFIX
from ..errors import ParameterError
from ..scenarios.loop import build_loop
from .csv_log import write_wrench_csv
from .wrench_log import WrenchLog

__all__ = ["run_log", "export_wrench_csv", "export_wrench_bag", "sensor_pose", "POSES"]

POSES = ("controller", "true", "none")


def run_log(result, pose: str = "controller") -> WrenchLog:
    """A run's measured wrench, and its sensor pose, as a WrenchLog.

    Parameters
    ----------
    result : SimulationResult
        A run (:func:`~itsense_cosim.simulate`).
    pose : {"controller", "true", "none"}
        The pose stream: the controller's estimate (default), the plant's truth, or none.
    """
    if pose not in POSES:
        raise ParameterError(f"pose: expected one of {', '.join(POSES)}, got {pose!r}")
    ts = result.timeseries
    force = ts[[f"measured_force_{a}" for a in "xyz"]].to_numpy()
    torque = ts[[f"measured_torque_{a}" for a in "xyz"]].to_numpy()
    origin, rotation = (None, None) if pose == "none" else sensor_pose(result, pose)
    return WrenchLog(ts["time"].to_numpy(), force, torque, origin, rotation,
                     f"{result.scenario.name} (simulated)")


def export_wrench_csv(result, path, pose: str = "controller") -> None:
    """Write a run's measured wrench and sensor pose as a CSV wrench log.

    The numbers read back exactly (:func:`~.csv_log.write_wrench_csv`), so a replay reads
    the very readings of the run.

    Parameters
    ----------
    result : SimulationResult
        A run (:func:`~itsense_cosim.simulate`).
    path : str or pathlib.Path
        The CSV file to write.
    pose : {"controller", "true", "none"}
        The pose columns, as in :func:`run_log`.
    """
    write_wrench_csv(run_log(result, pose), path)


def export_wrench_bag(result, path, pose: str = "controller", storage: str = "mcap") -> None:
    """Write a run's measured wrench and sensor pose as a ROS 2 bag folder.

    Parameters
    ----------
    result : SimulationResult
        A run (:func:`~itsense_cosim.simulate`).
    path : str or pathlib.Path
        The bag folder to write (replaced if it exists).
    pose : {"controller", "true", "none"}
        The pose stream, as in :func:`run_log`.
    storage : {"mcap", "sqlite3"}
        The bag's storage format (:func:`~.ros_bag.write_wrench_bag`).
    """
    from .ros_bag import write_wrench_bag

    write_wrench_bag(path, run_log(result, pose), storage=storage)


def sensor_pose(result, pose: str = "controller") -> tuple[np.ndarray, np.ndarray]:
    """The sensor's origin (N, 3; m) and world-from-sensor rotation (N, 3, 3) in a run.

    Every control period of ``result``; with ``pose`` ``"controller"`` as the controller
    estimated them (its model of the finger at the angles it located contacts with), with
    ``"true"`` as they were.
    """
    loop = build_loop(result.scenario)
    model, ts = loop.model, result.timeseries
    if pose == "true":
        links = ts[_joint_columns(loop, "q")].to_numpy()
        params = loop.p_plant
    else:
        links, params = _controller_links(loop, ts)
    count = len(links)
    origin, _ = model.point_jacobian.map(count)(links.T, np.zeros((3, count)), params)
    rotation, _ = model.frame_jacobian.map(count)(links.T, params)
    rotation = np.asarray(rotation).reshape(3, count, 3).transpose(1, 0, 2)
    return np.asarray(origin).T, rotation


def _controller_links(loop, ts) -> tuple[np.ndarray, np.ndarray]:
    """The link angles (rad, (N, n)) and model parameters the controller located with.

    The angles are those it located its contacts with, the parameters those of its model
    of the finger, as the controller builds them."""
    model = loop.model
    n = model.n_joints
    ctrl = loop.blocks[2]
    names = [par.name for par in ctrl.parameters]
    values = dict(zip(names, loop.p[-len(names):], strict=True))
    # The controller's model takes its model_* parameters and the finger's defaults for the
    # rest (which its kinematics do not depend on).
    params = np.array([values.get(f"{MODEL_PREFIX}{name}", default) for name, default in
                       zip(model.parameter_names, model.p_default(), strict=True)])
    stiffness = np.array([values[f"{MODEL_PREFIX}joint{i}_stiffness"]
                          for i in range(1, n + 1)])
    theta = ts[_joint_columns(loop, "theta")].to_numpy()
    tau = ts[_joint_columns(loop, "tau")].to_numpy()
    q0 = np.asarray(loop.scenario.values["finger"]["initial_joint_angles"], dtype=float)
    # Each period's command acts from the next on; before the first, the holding torque.
    tau_prev = np.vstack([model.holding_torque(q0, loop.p_plant), tau[:-1]])
    return theta - values["deflection_compensation"] * tau_prev / stiffness, params


def _joint_columns(loop, port: str) -> list:
    """The time-series columns of a per-joint port, in joint order.

    Their suffixes are the port's labels: ``theta_1`` on the planar finger, ``theta_x`` on
    the spatial one."""
    names = [name for name, *_ in loop.columns if name.startswith(f"{port}_")]
    if len(names) != loop.model.n_joints:
        raise ParameterError(f"result: expected {loop.model.n_joints} {port}_* columns, got "
                             f"{names}")
    return names
