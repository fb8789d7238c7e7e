"""Loop-at-a-time stability margins of the composed closed loop along a run.

The loop (plant, sensor, controller) is linearised about states of a noise-free run, sliding
included: at rest pressing, sticking and sliding alike, frozen at each state (the posture
and the target move slowly against the loop's modes). There it is broken at the plant input
along a direction ``d`` of joint torque, the others left closed: with an injection ``u``
added as ``tau = tau_c + d u`` and ``s = d . tau_c`` read from the controller, the closed loop's
``G(z) = s / u`` gives the broken loop's return ratio ``L = -G / (1 + G)`` (``s = -L (s +
u)``), exact for any loop structure, integrators and filters included, with no equilibrium to
find. The directions are those of the two laws: ``J^T n``, the torque that presses (the force
loop, eqs. 1-2), and ``J^+ t``, the torque the position law applies for an error along the
exploration direction ``t`` (eqs. 3-4); the friction compensation (eq. 5), the sensor's
filter and latency and the constraint frame's filter are inside both.

Classical margins come from python-control's ``stability_margins`` on the frequency response
of ``L``; the symmetric disk margin ``alpha = 1 / max |S - 1/2|`` (``S = 1 / (1 + L)``)
bounds simultaneous gain and phase changes. The frozen loop's spectral radius tells whether
the state is locally stable at all; margins of an unstable one are not reported as such.
"""

import math
from dataclasses import dataclass

import casadi as ca
import control
import numpy as np
from threadpoolctl import threadpool_limits

from ..cosim import compose
from ..errors import LinearisationError, ParameterError
from ..scenarios.stepping import CHUNK_PERIODS, sensor_noise
from .composed_loop import INJECTED, controller_frame, injection_block, noise_free, port_offsets
from .reduction import structural_states

__all__ = ["BrokenLoop", "LoopMargins", "broken_loop", "margins_at", "run_states",
           "least_damped", "return_ratios", "channel_directions", "gain_margins_both_ways",
           "CHANNELS", "MODE_FLOOR_HZ"]

CHANNELS = ("force", "position")
"""The directions the loop is broken in: ``J^T n`` (force law) and ``J^+ t`` (position law)."""

MODE_FLOOR_HZ = 2.0
"""Modes below this (Hz) are the slow drift of the exploration (target, integrals, posture),
not vibration: :func:`least_damped` passes over them."""

_FREQUENCIES = 1500
"""Points of the frequency grid, log-spaced from 0.1 rad/s to Nyquist."""


@dataclass(frozen=True)
class BrokenLoop:
    """The loop with a joint-torque injection at the plant input, and its Jacobians.

    Attributes
    ----------
    jacobians : casadi.Function
        ``(x, p) -> (A, B, C)``: ``x_next`` against the state and the injected torque ``u``
        (N m), and the controller's commanded torque ``tau_c`` (N m) against the state.
    """

    jacobians: ca.Function


def broken_loop(loop) -> BrokenLoop:
    """The composed loop of ``loop``'s blocks with an injection between controller and plant."""
    plant, sensor, ctrl = loop.blocks
    n = loop.model.n_joints
    injection = injection_block(np.zeros(n), np.eye(n), "N m")
    composed = compose("broken_loop", (plant, sensor, ctrl, injection), INJECTED,
                       external=["sensor.noise", "injection.u"])
    x = ca.MX.sym("x", loop.block.nx)
    u = ca.MX.sym("u", n)
    p = ca.MX.sym("p", loop.p.size)
    x_next, y = composed.info["step"](x, ca.DM.zeros(loop.block.inputs[0].size), u, p)
    tau_c = y[port_offsets(composed.outputs)["controller_tau"]]
    jac = ca.Function("broken_loop_jacobians", [x, u, p],
                      [ca.jacobian(x_next, x), ca.jacobian(x_next, u), ca.jacobian(tau_c, x)],
                      ["x", "u", "p"], ["A", "B", "C"])
    fn = ca.Function("broken_loop_at_rest", [x, p], jac(x, ca.DM.zeros(n), p),
                     ["x", "p"], ["A", "B", "C"])
    return BrokenLoop(fn)


def run_states(loop, times, noisy: bool = False) -> np.ndarray:
    """States of ``loop`` run from its start, at the simulated ``times`` (s).

    Noise-free unless ``noisy``, which runs the scenario's sensor as it ships (its noise
    from the scenario's seed): its breakaways reach states a noise-free run does not.

    Parameters
    ----------
    loop : itsense_cosim.scenarios.Loop
        A built loop.
    times : array_like
        Simulated times (s) of the states wanted, at least one control period each.
    noisy : bool
        Run with the scenario's sensor noise.

    Returns
    -------
    numpy.ndarray, shape (len(times), nx)
    """
    wanted = np.round(np.asarray(times, dtype=float) / loop.period).astype(int)
    if wanted.size == 0 or wanted.min() < 1:
        raise ParameterError("times: expected times of at least one control period")
    n = int(math.ceil(wanted.max() / CHUNK_PERIODS)) * CHUNK_PERIODS
    noise = sensor_noise(loop, n).T[:, :n] if noisy else np.zeros((6, n))
    p = loop.p if noisy else noise_free(loop)
    x, found = np.array(loop.x0, dtype=float), {}
    for done in range(0, n, CHUNK_PERIODS):
        xs, _ = loop.advance(x, noise[:, done:done + CHUNK_PERIODS], p)
        for k in wanted[(wanted > done) & (wanted <= done + CHUNK_PERIODS)]:
            found[k] = xs[:, k - done - 1]
        x = xs[:, -1]
    return np.array([found[k] for k in wanted])


@dataclass(frozen=True)
class LoopMargins:
    """Margins of the loop broken along one channel at one state.

    Attributes
    ----------
    channel : str
        ``"force"`` or ``"position"`` (:data:`CHANNELS`).
    gain_margin_db, phase_margin_deg : float
        Classical margins of ``L`` (dB, deg) as python-control's ``stability_margins``
        gives them (the gain margin the nearer of a rise and a fall, a fall negative);
        ``inf`` where the response never crosses.
    phase_crossover_hz, gain_crossover_hz : float
        Where they are taken (Hz).
    disk_margin : float
        Symmetric disk margin ``alpha``: gain changes within ``[(2 - a)/(2 + a), (2 + a)/(2 -
        a)]`` together with phase changes within ``2 atan(a / 2)`` keep the loop stable.
    spectral_radius : float
        Largest ``|eig(A)|`` of the closed loop there; above 1 the state is locally unstable
        and the margins describe no stable loop.
    mode_hz, mode_damping : float
        Frequency (Hz) and damping ratio of the closed loop's least damped mode above
        :data:`MODE_FLOOR_HZ` (:func:`least_damped`).
    gain_rise_db, gain_fall_db : float
        How far the loop gain may rise and fall (dB, both positive) before the loop turns
        unstable (:func:`gain_margins_both_ways`).
    """

    channel: str
    gain_margin_db: float
    phase_margin_deg: float
    phase_crossover_hz: float
    gain_crossover_hz: float
    disk_margin: float
    spectral_radius: float
    mode_hz: float
    mode_damping: float
    gain_rise_db: float
    gain_fall_db: float

    @property
    def disk_phase_deg(self) -> float:
        """Phase change (deg) the disk margin guarantees together with its gain change."""
        return math.degrees(2 * math.atan(self.disk_margin / 2))


def least_damped(eigenvalues, period: float) -> tuple[float, float]:
    """Frequency (Hz) and damping ratio of the least damped oscillation of a discrete loop.

    Among the discrete-time ``eigenvalues`` of a loop sampled at ``period`` (s), modes below
    :data:`MODE_FLOOR_HZ` are left out; ``(nan, inf)`` when there is none. A negative ratio
    is a growing mode.
    """
    lam = np.asarray(eigenvalues, dtype=complex)
    lam = lam[np.abs(lam) > 1e-12]
    s = np.log(lam) / period
    hz = np.abs(s) / (2 * math.pi)
    fast = hz > MODE_FLOOR_HZ
    if not fast.any():
        return math.nan, math.inf
    zeta = -s.real[fast] / np.abs(s[fast])
    k = int(np.argmin(zeta))
    return float(hz[fast][k]), float(zeta[k])


def return_ratios(a, b, c, directions, omega, period: float) -> np.ndarray:
    """Return ratios of a discrete closed loop broken at its plant input, one direction at a time.

    Parameters
    ----------
    a, b, c : numpy.ndarray
        The closed loop with an injection ``u`` (N m) added to the controller's command:
        ``x+ = a x + b u``, the command ``tau_c = c x`` (N m).
    directions : numpy.ndarray, shape (n, k)
        Unit joint-torque directions ``d`` to break the loop along.
    omega : numpy.ndarray
        Frequencies (rad/s).
    period : float
        Sampling period (s).

    Returns
    -------
    numpy.ndarray, shape (len(omega), k)
        ``L = -G / (1 + G)`` with ``G = d . tau_c / u`` for ``u`` along ``d``.
    """
    z = np.exp(1j * np.asarray(omega) * period)
    # One batched solve on one BLAS thread: for matrices this small, threads shared with
    # another process spend their time spinning and waiting.
    with threadpool_limits(limits=1, user_api="blas"):
        resolvent = np.linalg.solve(z[:, None, None] * np.eye(a.shape[0]) - a,
                                    np.broadcast_to(b @ directions,
                                                    (z.size, a.shape[0], directions.shape[1])))
    g = np.einsum("kn,fnk->fk", directions.T @ c, resolvent)
    return -g / (1 + g)


def _channel_margins(channel, ret, omega, period, radius, mode) -> LoopMargins:
    """:class:`LoopMargins` of the return ratio ``ret`` at the frequencies ``omega``."""
    gm, pm, _, wpc, wgc, _ = control.stability_margins(control.frd(ret, omega, dt=period))
    return LoopMargins(
        channel=channel, gain_margin_db=20 * math.log10(gm) if gm > 0 else -math.inf,
        phase_margin_deg=float(pm), phase_crossover_hz=float(wpc) / (2 * math.pi),
        gain_crossover_hz=float(wgc) / (2 * math.pi),
        disk_margin=float(1.0 / np.abs(1.0 / (1.0 + ret) - 0.5).max()),
        spectral_radius=radius, mode_hz=mode[0], mode_damping=mode[1],
        **dict(zip(("gain_rise_db", "gain_fall_db"), gain_margins_both_ways(ret), strict=True)))


def gain_margins_both_ways(ret) -> tuple[float, float]:
    """How far the loop gain may rise and fall (dB) before a loop turns unstable.

    They are read at the phase crossovers of the return ratio ``ret``: where ``|L| < 1``
    the gain may rise by ``1 / |L|``, where ``|L| > 1`` fall by ``|L|``, the nearest
    crossover of each kind counting.

    Parameters
    ----------
    ret : array_like
        Return ratio ``L`` (complex) on an increasing frequency grid ending at Nyquist, where
        a sampled loop's ``L`` is real.

    Returns
    -------
    rise_db, fall_db : float
        Both positive (dB); ``inf`` where there is no crossover of that kind.
    """
    ret = np.asarray(ret, dtype=complex)
    im = ret.imag
    k = np.flatnonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0)
    # The crossing of the real axis, interpolated linearly in Im L between grid points.
    share = im[k] / (im[k] - im[k + 1])
    crossing = ret.real[k] + share * (ret.real[k + 1] - ret.real[k])
    magnitudes = -crossing[crossing < 0]
    if ret[-1].real < 0 and abs(ret[-1].imag) <= 1e-9 * abs(ret[-1]):
        magnitudes = np.append(magnitudes, -ret[-1].real)  # L is real at Nyquist
    with np.errstate(divide="ignore"):
        db = 20 * np.log10(magnitudes)
    rise, fall = -db[db < 0], db[db > 0]
    return (float(rise.min()) if rise.size else math.inf,
            float(fall.min()) if fall.size else math.inf)


def channel_directions(loop, x, p) -> np.ndarray:
    """The unit joint-torque directions of :data:`CHANNELS` at the loop's state ``x``.

    They are ``J^T n`` and ``J^+ t`` of the controller's contact frame, as columns.

    Parameters
    ----------
    loop, x, p
        As for :func:`~itsense_cosim.design.composed_loop.controller_frame`, ``loop`` of a
        planar finger.

    Returns
    -------
    numpy.ndarray, shape (n, 2)
        Unit joint-torque directions (N m per unit), force channel first.
    """
    _, phi, press = controller_frame(loop, x, p)
    return np.column_stack([press / np.linalg.norm(press), phi / np.linalg.norm(phi)])


def margins_at(loop, broken: BrokenLoop, x, p=None) -> dict:
    """The margins of each channel (:data:`CHANNELS`) at the loop's state ``x``.

    Parameters
    ----------
    loop, x
        As for :func:`channel_directions`.
    broken : BrokenLoop
        :func:`broken_loop` of ``loop``.
    p : numpy.ndarray, optional
        The loop's parameter vector (SI units); ``loop.p`` with a noise-free sensor if None.

    Returns
    -------
    dict
        ``{channel: LoopMargins}``.

    Raises
    ------
    LinearisationError
        Where the loop has no linearisation: a Jacobian entry is not finite, as at a
        non-smooth point of the contact (the tip leaving the surface, where the
        Hunt-Crossley force's ``sqrt`` of the depth has no derivative).
    """
    p = noise_free(loop) if p is None else p
    a, b, c = (np.asarray(m, dtype=float) for m in broken.jacobians(x, p))
    if not (np.isfinite(a).all() and np.isfinite(b).all() and np.isfinite(c).all()):
        raise LinearisationError("margins: the loop's Jacobians are not finite at this "
                                 "state (a non-smooth point, such as the tip leaving the "
                                 "surface)")
    eigenvalues = np.linalg.eigvals(a)
    radius = float(np.abs(eigenvalues).max())
    mode = least_damped(eigenvalues, loop.period)
    keep = structural_states(a, np.abs(b).sum(axis=1, keepdims=True),
                             np.abs(c).sum(axis=0, keepdims=True))
    omega = np.geomspace(0.1, math.pi / loop.period, _FREQUENCIES)
    ratios = return_ratios(a[np.ix_(keep, keep)], b[keep], c[:, keep],
                           channel_directions(loop, x, p), omega, loop.period)
    return {channel: _channel_margins(channel, ret, omega, loop.period, radius, mode)
            for channel, ret in zip(CHANNELS, ratios.T, strict=True)}
