"""The force/torque sensor's signal chain for one sample, written once as a CasADi Function.

The chain of :mod:`~itsense_cosim.sensing.sensor_model` (low-pass, calibration error, bias
and its drift, white noise, quantisation, delay) for one sample of a given period: the
control-rate block (:func:`~itsense_cosim.sensing.sensor_block.sensor_block`) is made of it,
and the numpy model samples at its own rate with it compiled
(:class:`~itsense_cosim.sensing.sensor_model.SensorState`,
:meth:`~itsense_cosim.sensing.sensor_model.ForceTorqueSensor.read_static`). Every figure of
the sensor is an entry of its parameter vector (:func:`chain_parameters`).
"""

import functools
import math

import casadi as ca
import numpy as np

from ..plant.parameters import Parameter

__all__ = ["AXES", "XYZ", "OPEN_BANDWIDTH", "axis_parameter", "chain_parameters", "chain_values",
           "chain_vector",
           "sensor_sample"]

XYZ = ("x", "y", "z")
"""The components of a force or torque."""

AXES = tuple(f"{kind}_{c}" for kind in ("force", "torque") for c in XYZ)
"""The six axes, forces first."""

_UNITS = {"force": "N", "torque": "N m"}

OPEN_BANDWIDTH = 1e9
"""Bandwidth (Hz) standing for 'no filter': its pole at any sample rate is exactly 0."""


def axis_parameter(axis: str, what: str) -> str:
    """The name of the parameter of ``what`` (noise, resolution, bias) on ``axis`` (``force_x``)."""
    kind, c = axis.split("_")
    return f"{kind}_{what}_{c}"


def chain_values(sensor, latency: float) -> dict:
    """The chain's parameter values of a sensor read with a latency.

    Parameters
    ----------
    sensor : ForceTorqueSensor
        Its noise, resolution, bias, drift, calibration and bandwidth are used.
    latency : float
        Delay (s) of the readings.

    Returns
    -------
    dict
        By parameter name (:func:`chain_parameters`), SI units.
    """
    values = {}
    for what, field in (("noise", ("force_noise", "torque_noise")),
                        ("resolution", ("force_resolution", "torque_resolution")),
                        ("bias", ("force_bias", "torque_bias"))):
        both = [*getattr(sensor, field[0]), *getattr(sensor, field[1])]
        values.update({axis_parameter(axis, what): float(v)
                       for axis, v in zip(AXES, both, strict=True)})
    values.update({f"force_drift_{c}": float(v)
                   for c, v in zip(XYZ, sensor.force_drift, strict=True)})
    values["scale_error"], values["crosstalk"] = sensor.scale_error, sensor.crosstalk
    values["bandwidth"] = min(sensor.bandwidth, OPEN_BANDWIDTH)
    values["latency"] = latency
    return values


_NAMES = (*(axis_parameter(axis, what) for what in ("noise", "resolution", "bias")
            for axis in AXES),
          *(f"force_drift_{c}" for c in XYZ), "scale_error", "crosstalk", "bandwidth",
          "latency")
"""The parameter vector's names, in order."""

_PER_AXIS = {"noise": ("white noise standard deviation", 0.0),
             "resolution": ("quantisation step (0: none)", 0.0),
             "bias": ("constant offset", -math.inf)}

_SCALARS = {
    "scale_error": ("1", -1.0, math.inf, "relative gain error of every axis", False),
    "crosstalk": ("1", -math.inf, math.inf, "each axis reads this times the sum of the two "
                  "other axes of its kind (force or torque) more", True),
    "bandwidth": ("Hz", 0.0, OPEN_BANDWIDTH, "first-order low-pass -3 dB frequency", False),
}


def chain_parameters(defaults: dict, max_latency: float) -> tuple:
    """The chain's parameters in the order of its parameter vector.

    Parameters
    ----------
    defaults : dict
        Default value of each (:func:`chain_values`).
    max_latency : float
        Longest delay (s), the upper bound of ``latency``.

    Returns
    -------
    tuple of Parameter
    """
    pars = []
    for name in _NAMES:
        kind, what, c = (name.split("_") + ["", ""])[:3]
        if what in _PER_AXIS:
            field, lower = _PER_AXIS[what]
            spec = (_UNITS[kind], lower, math.inf, f"{field}, {kind}_{c} axis", True)
        elif what == "drift":
            spec = ("N/s", -math.inf, math.inf, f"drift of the force bias, force_{c} axis",
                    True)
        elif name == "latency":
            spec = ("s", 0.0, max_latency, "delay from the wrench to the reading the "
                    "controller gets, rounded to whole periods", True)
        else:
            spec = _SCALARS[name]
        unit, lower, upper, description, inclusive = spec
        pars.append(Parameter(name, unit, defaults[name], lower, upper, description,
                              lower_inclusive=inclusive))
    return tuple(pars)


def chain_vector(values: dict) -> np.ndarray:
    """The parameter vector of :func:`sensor_sample` from the values by name.

    Parameters
    ----------
    values : dict
        Every parameter's value by name (:func:`chain_values`), SI units.

    Returns
    -------
    numpy.ndarray
        In the order of :func:`chain_parameters`.
    """
    return np.array([values[name] for name in _NAMES], dtype=float)


@functools.cache
def sensor_sample(period: float, depth: int) -> ca.Function:
    """One sample of the chain, ``(x, force_true, torque_true, noise, p) -> outputs``.

    Parameters
    ----------
    period : float
        Time between samples (s).
    depth : int
        Samples the delay line holds: the longest latency in samples.

    Returns
    -------
    casadi.Function
        The state ``x`` is the filter output (6), the readings of the last ``depth``
        samples, newest first, and the force bias's drift so far (N, 3); the true force
        (N) and torque (N m) are held over the sample; ``noise`` holds six standard-normal
        samples; ``p`` is the parameter vector (:func:`chain_parameters`). The reading is
        ``(1 + scale_error) (w + crosstalk o)`` of the filtered wrench ``w``, ``o`` holding
        for each axis the sum of the two other axes of its kind, plus the bias, the drift
        on the forces and the noise, then rounded to the nearest multiple of the resolution
        (halves up): ``reading``. The outputs ``force`` and ``torque`` are the reading
        ``round(latency / period)`` samples back, ``x_next`` the state after the sample.
    """
    p = ca.SX.sym("p", len(_NAMES))
    P = dict(zip(_NAMES, ca.vertsplit(p), strict=True))

    def per_axis(what):
        return ca.vertcat(*(P[axis_parameter(a, what)] for a in AXES))

    x = ca.SX.sym("x", 6 * (1 + depth) + 3)
    drifted = x[-3:]
    f_true, m_true = ca.SX.sym("force_true", 3), ca.SX.sym("torque_true", 3)
    noise = ca.SX.sym("noise", 6)
    pole = ca.exp(-2 * math.pi * P["bandwidth"] * period)
    filtered = pole * x[:6] + (1 - pole) * ca.vertcat(f_true, m_true)
    others = ca.vertcat(*(ca.sum1(filtered[3 * b:3 * b + 3]) - filtered[3 * b + i]
                          for b in range(2) for i in range(3)))
    seen = (1 + P["scale_error"]) * (filtered + P["crosstalk"] * others)
    raw = seen + (per_axis("bias") + ca.vertcat(drifted, ca.DM.zeros(3))) \
        + per_axis("noise") * noise
    res = per_axis("resolution")
    step = ca.if_else(res > 0, res, 1.0)
    reading = ca.if_else(res > 0, ca.floor(raw / step + 0.5) * step, raw)
    lag = ca.floor(P["latency"] / period + 0.5)
    out = reading * (lag == 0)
    for i in range(1, depth + 1):
        out += x[6 * i:6 * i + 6] * (lag == i)
    x_next = ca.vertcat(filtered, reading, x[6:6 * depth]) if depth else filtered
    drift = ca.vertcat(*(P[f"force_drift_{c}"] for c in XYZ))
    x_next = ca.vertcat(x_next, drifted + period * drift)
    return ca.Function("sensor_sample", [x, f_true, m_true, noise, p],
                       [out[:3], out[3:], reading, x_next],
                       ["x", "force_true", "torque_true", "noise", "p"],
                       ["force", "torque", "reading", "x_next"])
