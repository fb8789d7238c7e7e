"""A six-axis force/torque sensor for discrete-time loops.

:class:`ForceTorqueSensor` holds the parameters (defaults: ATI Nano17, calibration
SI-12-0.12); :meth:`ForceTorqueSensor.new_state` makes the run-time :class:`SensorState`
(filter state, delay line, random generator), so a scenario resets by making a new state.

Signal chain per axis, at each sample instant ``k / sample_rate``:

1. first-order low-pass of the true wrench, ``tau y' = u - y`` with
   ``tau = 1 / (2 pi bandwidth)``, discretised exactly for the input held over a sample;
2. through the calibration error (``scale_error``, ``crosstalk``: see
   :attr:`ForceTorqueSensor.calibration`), plus bias, the force bias's drift
   (``force_drift`` times the sample's time since the first sample) and zero-mean Gaussian
   white noise (added after the filter so that the output noise equals the stated
   ``*_noise``, as a data sheet quotes it);
3. rounded to a multiple of the resolution;
4. delayed by ``latency`` whole samples; between samples the output is held.

Each sample is computed by the chain the control-rate block runs
(:func:`~itsense_cosim.sensing.sensor_chain.sensor_sample`), compiled; rounding takes
halves up.

Nano17 SI-12-0.12 figures: resolution 1/320 N and 1/64 N mm (1.5625e-5 N m), raw sample
rate 7.2 kHz. Chosen defaults: noise standard deviation one resolution count per axis
(the data sheet's resolution is quoted with counts of noise), a 500 Hz bandwidth (a
software filter well below the 3.6 kHz Nyquist frequency and above a 1 kHz control loop's
useful band) and one sample of latency (one conversion period, about 0.14 ms).
"""

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .._checks import finite_array, positive
from ..compiled.folds import compiled_fold, fold_states
from ..errors import ParameterError
from .sensor_chain import OPEN_BANDWIDTH, chain_values, chain_vector, sensor_sample

__all__ = ["ForceTorqueSensor", "SensorState"]

NANO17_FORCE_RESOLUTION = 1.0 / 320.0  # N
NANO17_TORQUE_RESOLUTION = 1.0 / 64.0 * 1e-3  # N m
# Samples whose time falls within this fraction of a period of a step end count as taken,
# so that dt = 1 / sample_rate gives one sample per call despite rounding.
_TIME_SLACK = 1e-9


def _per_axis(name, value):
    arr = finite_array(name, value)
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise ParameterError(f"{name}: expected a scalar or 3 values (x, y, z), got shape "
                             f"{arr.shape}")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class ForceTorqueSensor:
    """Parameters of a six-axis force/torque sensor (defaults: ATI Nano17 SI-12-0.12).

    Per-axis fields accept a scalar (same on x, y, z) or three values; they are stored as
    tuples.

    Parameters
    ----------
    force_noise : float or (3,)
        Standard deviation of the white force noise (N), >= 0. Default 1/320 N.
    torque_noise : float or (3,)
        Standard deviation of the white torque noise (N m), >= 0. Default 1.5625e-5 N m.
    force_resolution : float or (3,)
        Quantisation step of the force (N), >= 0; 0 disables rounding. Default 1/320 N.
    torque_resolution : float or (3,)
        Quantisation step of the torque (N m), >= 0. Default 1/64 N mm = 1.5625e-5 N m.
    force_bias, torque_bias : float or (3,)
        Constant offsets (N, N m). Default 0.
    force_drift : float or (3,)
        Drift of the force bias (N/s): the force reads ``force_bias + force_drift t`` more,
        ``t`` the time since the first sample. Default 0.
    scale_error : float
        Relative gain error of every axis (a reading is ``1 + scale_error`` times the
        truth), > -1. Default 0.
    crosstalk : float
        Relative coupling between the axes of one kind: each force axis reads
        ``crosstalk`` times the sum of the two other force axes more, each torque axis
        likewise of the torques (a symmetric pattern, the worst case of a calibration
        matrix's off-diagonal terms of one size). Default 0.
    bandwidth : float
        -3 dB frequency of the first-order low-pass (Hz), > 0; ``inf`` disables it.
        Default 500 Hz.
    sample_rate : float
        Samples per second (Hz), > 0. Default 7200 Hz.
    latency : int
        Output delay in whole samples, >= 0. Default 1.
    """

    force_noise: tuple = NANO17_FORCE_RESOLUTION
    torque_noise: tuple = NANO17_TORQUE_RESOLUTION
    force_resolution: tuple = NANO17_FORCE_RESOLUTION
    torque_resolution: tuple = NANO17_TORQUE_RESOLUTION
    force_bias: tuple = 0.0
    torque_bias: tuple = 0.0
    force_drift: tuple = 0.0
    scale_error: float = 0.0
    crosstalk: float = 0.0
    bandwidth: float = 500.0
    sample_rate: float = 7200.0
    latency: int = 1

    def __post_init__(self):
        for name in ("force_noise", "torque_noise", "force_resolution", "torque_resolution",
                     "force_bias", "torque_bias", "force_drift"):
            values = _per_axis(name, getattr(self, name))
            if name.endswith(("noise", "resolution")) and min(values) < 0:
                raise ParameterError(f"{name}: expected values >= 0, got {values}")
            object.__setattr__(self, name, values)
        scale = float(finite_array("scale_error", self.scale_error, ()))
        if scale <= -1:
            raise ParameterError(f"scale_error: expected a relative error > -1, got {scale!r}")
        object.__setattr__(self, "scale_error", scale)
        object.__setattr__(self, "crosstalk",
                           float(finite_array("crosstalk", self.crosstalk, ())))
        bandwidth = float(self.bandwidth) if self.bandwidth == np.inf else positive(
            "bandwidth", self.bandwidth)
        object.__setattr__(self, "bandwidth", bandwidth)
        object.__setattr__(self, "sample_rate", positive("sample_rate", self.sample_rate))
        if isinstance(self.latency, bool) or not isinstance(self.latency, (int, np.integer)) \
                or self.latency < 0:
            raise ParameterError(f"latency: expected a whole number of samples >= 0, got "
                                 f"{self.latency!r}")
        object.__setattr__(self, "latency", int(self.latency))

    @classmethod
    def ideal(cls, **overrides) -> "ForceTorqueSensor":
        """A sensor without noise, quantisation, filter or delay (for tests and baselines)."""
        params = {"force_noise": 0.0, "torque_noise": 0.0, "force_resolution": 0.0,
                  "torque_resolution": 0.0, "bandwidth": np.inf, "latency": 0}
        params.update(overrides)
        return cls(**params)

    @property
    def calibration(self) -> np.ndarray:
        """The 6 x 6 matrix from the true wrench to the reading's.

        It is ``1 + scale_error`` times the identity plus ``crosstalk`` in the off-diagonal
        entries of the force and torque blocks.
        """
        block = np.eye(3) + self.crosstalk * (np.ones((3, 3)) - np.eye(3))
        return (1.0 + self.scale_error) * np.kron(np.eye(2), block)

    @property
    def filter_pole(self) -> float:
        """Discrete pole ``exp(-2 pi bandwidth / sample_rate)`` of the low-pass per sample."""
        return float(np.exp(-2.0 * np.pi * self.bandwidth / self.sample_rate))

    def new_state(self, seed=None) -> "SensorState":
        """Fresh run-time state; ``seed`` goes to ``numpy.random.default_rng``."""
        return SensorState(self, np.random.default_rng(seed))

    def read_static(self, forces, torques, rng) -> tuple[np.ndarray, np.ndarray]:
        """Readings of constant wrenches with the filter settled: bias, noise, rounding.

        Parameters
        ----------
        forces, torques : array_like (N, 3) or (3,)
            True forces (N) and torques (N m).
        rng : numpy.random.Generator
            Source of the noise.

        Returns
        -------
        (force_meas, torque_meas) : arrays shaped like the input (N, N m)
        """
        f = finite_array("forces", forces)
        m = finite_array("torques", torques)
        if f.shape[-1:] != (3,) or f.shape != m.shape or f.ndim > 2:
            raise ParameterError(f"forces, torques: expected equal shapes (3,) or (N, 3), got "
                                 f"{f.shape} and {m.shape}")
        wrench = np.concatenate([f, m], axis=-1)
        flat = wrench.reshape(-1, 6)
        # An open filter's pole is exactly 0: its output is the wrench, as settled.
        p = _chain_vector(self, 0.0, bandwidth=OPEN_BANDWIDTH)
        blocks = np.hstack([flat, rng.standard_normal(flat.shape), np.ones((len(flat), 1))])
        out = fold_states(_sample_fold(1.0 / self.sample_rate, 0, True), np.zeros(_SETTLED),
                          blocks, p)[_SETTLED - 6:, 1:]
        out = out.T.reshape(wrench.shape)
        return out[..., :3], out[..., 3:]


_SETTLED = 6 + 3 + 12
"""Size of the state of a fold without delay line (:func:`_sample_fold`)."""


def _chain_vector(sensor, latency, **changes) -> np.ndarray:
    """The chain's parameter vector (:mod:`~.sensor_chain`) of ``sensor`` read with
    ``latency`` (s), some values changed."""
    return chain_vector({**chain_values(sensor, latency), **changes})


@functools.cache
def _sample_fold(period: float, depth: int, settled: bool = False):
    """:func:`~.sensor_chain.sensor_sample` over a stack of samples, compiled
    (:func:`~itsense_cosim.compiled.folds.compiled_fold`).

    A block is the true force and torque, the noise samples and whether the block is a
    sample (0: the padding); the fold's state is the chain's, its last output (force and
    torque) and its last reading. ``settled``: each sample from the filter settled at its
    wrench and no drift, whatever the state (the readings of constant wrenches).
    """
    sample = sensor_sample(period, depth)
    nx = sample.numel_in(0)
    state, block = ca.SX.sym("state", nx + 12), ca.SX.sym("block", 13)
    p = ca.SX.sym("p", sample.numel_in(4))
    x = ca.vertcat(block[:6], ca.DM.zeros(nx - 6)) if settled else state[:nx]
    force, torque, reading, x_next = sample(x, block[:3], block[3:6], block[6:12], p)
    new = ca.vertcat(x_next, force, torque, reading)
    step = ca.Function(f"sensor_fold_{depth}{'_settled' * settled}", [state, block, p],
                       [ca.if_else(block[12] > 0, new, state)])
    return compiled_fold(step, 1)


class SensorState:
    """Run-time values of one :class:`ForceTorqueSensor`: the chain's state and the time.

    Made by :meth:`ForceTorqueSensor.new_state`. The first call to :meth:`measure` starts
    the sensor settled at the wrench it is given. The samples are those of the chain the
    control-rate block runs (:func:`~.sensor_chain.sensor_sample`), at ``sample_rate``.

    Parameters
    ----------
    sensor : ForceTorqueSensor
        The sensor.
    rng : numpy.random.Generator
        Source of the noise.
    """

    def __init__(self, sensor: ForceTorqueSensor, rng: np.random.Generator):
        self.sensor = sensor
        self.rng = rng
        period = 1.0 / sensor.sample_rate
        self._fold = _sample_fold(period, sensor.latency)
        self._p = _chain_vector(sensor, sensor.latency * period)
        self._nx = sensor_sample(period, sensor.latency).numel_in(0)
        self._state = None  # the fold's: the chain's, its output, its reading
        self._since_sample = 0.0

    def _settle(self, u):
        """Start settled at the wrench ``u``: its reading at time 0, the filter at it and
        the delay line full of that reading."""
        nx, depth = self._nx, self.sensor.latency
        start = np.zeros(nx + 12)
        start[:6] = u
        block = np.concatenate([u, self.rng.standard_normal(6), [1.0]])
        after = fold_states(self._fold, start, block[None], self._p)[:, -1]
        first = after[-6:]
        after[6:6 + 6 * depth] = np.tile(first, depth)
        after[nx:nx + 6] = first
        self._state = after

    def measure(self, force, torque, dt) -> tuple[np.ndarray, np.ndarray]:
        """Advance by ``dt`` with the true wrench held and return the latest output.

        Parameters
        ----------
        force : array_like (3,)
            True force on the fingertip during the step (N).
        torque : array_like (3,)
            True torque about the sensor origin during the step (N m).
        dt : float
            Time since the previous call (s), >= 0.

        Returns
        -------
        (force_meas, torque_meas) : ndarray (3,), ndarray (3,)
            The output held since the last sample instant, ``latency`` samples old (N, N m).
        """
        u = np.concatenate([finite_array("force", force, (3,)),
                            finite_array("torque", torque, (3,))])
        dt = positive("dt", dt, allow_zero=True)
        if self._state is None:
            self._settle(u)
        period = 1.0 / self.sensor.sample_rate
        elapsed = self._since_sample + dt
        count = int(np.floor(elapsed / period + _TIME_SLACK))
        self._since_sample = max(elapsed - count * period, 0.0)
        if count:
            # Only the newest latency + 1 samples can reach the output: the noise is drawn
            # for those.
            blocks = np.zeros((count, 13))
            blocks[:, :6], blocks[:, 12] = u, 1.0
            kept = min(count, self.sensor.latency + 1)
            blocks[count - kept:, 6:12] = self.rng.standard_normal((kept, 6))
            self._state = fold_states(self._fold, self._state, blocks, self._p)[:, -1]
        out = self._state[self._nx:self._nx + 6]
        return out[:3].copy(), out[3:].copy()
