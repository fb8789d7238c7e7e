"""The force/torque sensor as a discrete-time block running at the control rate.

The signal chain of :class:`~itsense_cosim.sensing.sensor_model.ForceTorqueSensor`
(first-order low-pass, calibration error, bias and its drift, white noise, quantisation,
delay: :func:`~itsense_cosim.sensing.sensor_chain.sensor_sample`), sampled once per control
period so that it composes with the controller and the plant into one CasADi Function. The
noise enters as an input of standard-normal samples, drawn by the runner from the scenario's
seed, which keeps the Function deterministic and the run reproducible.

Every figure of the sensor is a run-time parameter, the delay included: the block keeps a
delay line as long as ``max_latency`` and reads it ``round(latency / period)`` periods back,
so a sweep over noise, bandwidth or latency reuses one compiled loop.
"""

import math

import casadi as ca
import numpy as np

from ..cosim.block import Block, Port
from ..errors import ParameterError
from .sensor_chain import XYZ, chain_parameters, chain_values, sensor_sample
from .sensor_model import ForceTorqueSensor

__all__ = ["sensor_block", "sensor_parameters", "sensor_initial_state", "DEFAULT_MAX_LATENCY"]

DEFAULT_MAX_LATENCY = 0.02
"""Longest delay (s) a sensor block can represent unless built for more."""


def sensor_parameters(block: Block, sensor: ForceTorqueSensor, latency: float) -> np.ndarray:
    """The parameter vector of a sensor block for a sensor read with a latency.

    Parameters
    ----------
    block : Block
        A block of :func:`sensor_block`.
    sensor : ForceTorqueSensor
        The sensor whose noise, resolution, bias, drift, calibration and bandwidth are used.
    latency : float
        Delay (s) of the readings, at most the block's ``max_latency``.

    Returns
    -------
    numpy.ndarray
        The block's parameter vector (SI units), checked against the parameters' ranges.
    """
    values = chain_values(sensor, latency)
    out = []
    for par in block.parameters:
        out.append(par.check(values[par.name]))
    return np.array(out)


def sensor_initial_state(block: Block, p: np.ndarray) -> np.ndarray:
    """The state of ``block`` with parameters ``p`` streaming in free space before the run.

    The filter is settled at a zero wrench and the delay line holds its reading, the bias
    (quantised, without noise); all zero for a sensor without bias.
    """
    depth = block.info["delay_depth"]
    # The reading of a zero wrench without noise from a state at rest.
    x = np.zeros(block.nx)
    reading = np.asarray(sensor_sample(block.info["period"], depth)(
        x, np.zeros(3), np.zeros(3), np.zeros(6), np.asarray(p, dtype=float))[2]).ravel()
    return np.concatenate([np.zeros(6), np.tile(reading, depth), np.zeros(3)])


def sensor_block(period: float, max_latency: float = DEFAULT_MAX_LATENCY) -> Block:
    """A :class:`Block` reading the true wrench and the noise samples.

    Parameters
    ----------
    period : float
        Control period (s).
    max_latency : float
        Longest delay (s) the block can represent; its ``latency`` parameter may not exceed
        it.

    Notes
    -----
    Inputs ``force_true`` (N), ``torque_true`` (N m) in the sensor frame and ``noise`` (six
    standard-normal samples); outputs ``force`` and ``torque`` as read. State: the filter
    output (6), the readings of the last ``round(max_latency / period)`` periods, newest
    first, and the force bias's drift so far (N, 3; constant without drift, so a loop at
    rest is at an equilibrium). With a zero
    latency the reading of this period passes straight through, so the block declares
    direct feedthrough.

    The reading is ``(1 + scale_error) (w + crosstalk o)`` of the filtered wrench ``w``,
    ``o`` holding for each axis the sum of the two other axes of its kind, plus the bias,
    the drift (``force_drift`` times the time since the first reading) on the forces, and
    the noise, then quantised.
    """
    if not (math.isfinite(max_latency) and max_latency >= 0):
        raise ParameterError(f"max_latency: expected a delay >= 0 s, got {max_latency!r}")
    depth = int(round(max_latency / period))
    params = chain_parameters(chain_values(ForceTorqueSensor(), min(1e-3, depth * period)),
                              depth * period)
    sample = sensor_sample(period, depth)
    names = ["x", "force_true", "torque_true", "noise", "p"]
    args = [ca.SX.sym(name, sample.sparsity_in(i)) for i, name in enumerate(names)]
    force, torque, _, x_next = sample(*args)
    output = ca.Function("sensor_output", args, [force, torque], names, ["force", "torque"])
    update = ca.Function("sensor_update", args, [x_next], names, ["x_next"])
    states = (Port("filtered", 6, "1", "low-pass output: force (N) then torque (N m)"),)
    if depth:
        states += (Port("delay_line", 6 * depth, "1", "past readings, newest first"),)
    states += (Port("drift", 3, "N", "the force bias's drift since the first reading"),)
    return Block(
        name="sensor",
        inputs=(Port("force_true", 3, "N", "true force on the fingertip, sensor frame", XYZ),
                Port("torque_true", 3, "N m", "true torque about the sensor origin", XYZ),
                Port("noise", 6, "1", "standard-normal samples for the six axes")),
        outputs=(Port("force", 3, "N", "measured force, sensor frame", XYZ),
                 Port("torque", 3, "N m", "measured torque, sensor frame", XYZ)),
        states=states,
        parameters=params,
        output=output,
        update=update,
        feedthrough=True,
        info={"delay_depth": depth, "period": period},
    )
