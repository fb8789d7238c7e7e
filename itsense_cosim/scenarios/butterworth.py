"""A Butterworth high-pass filter run forward and backward (zero phase), in numpy.

The ringing metric (:mod:`~itsense_cosim.scenarios.metrics`) needs one such filter; this
module computes what ``scipy.signal.butter(order, cutoff, "highpass", fs=fs,
output="sos")`` and ``scipy.signal.sosfiltfilt`` do, so that a run does not import
``scipy.signal`` (with ``scipy.stats``, ``optimize`` and ``integrate`` behind it, most of a
run's import time).
"""

import functools
from typing import NamedTuple

import numpy as np

from ..errors import ParameterError

__all__ = ["highpass_sections", "filtfilt", "padding"]

_BLOCK = 64
"""Samples a section advances per matrix product (see :func:`_section`)."""


def highpass_sections(order: int, cutoff: float, fs: float) -> np.ndarray:
    """The second-order sections of a digital Butterworth high-pass filter.

    The analog prototype's poles, moved to the cutoff prewarped for the bilinear
    transform, then to the z-plane, as ``scipy.signal.butter`` designs them; each section
    has its double zero at z = 1 and unit gain at the Nyquist frequency, and the section
    whose poles lie closest to the unit circle comes last.

    Parameters
    ----------
    order : int
        Filter order, even (two poles a section).
    cutoff : float
        The -3 dB frequency (Hz), below ``fs / 2``.
    fs : float
        Sampling frequency (Hz).

    Returns
    -------
    numpy.ndarray, shape (order // 2, 6)
        Rows ``[b0, b1, b2, 1, a1, a2]``, as scipy's ``sos``.
    """
    if isinstance(order, bool) or not isinstance(order, int) or order < 2 or order % 2:
        raise ParameterError(f"order: expected an even integer >= 2, got {order!r}")
    if not 0.0 < cutoff < fs / 2:
        raise ParameterError(f"cutoff: expected a frequency in (0, {fs / 2:g}) Hz (below "
                             f"half the sampling frequency), got {cutoff!r}")
    # scipy's convention: frequencies over the Nyquist frequency, a bilinear transform at
    # "fs" = 2, so the prewarped cutoff is 4 tan(pi f_c / f_s).
    warped = 4.0 * np.tan(np.pi * cutoff / fs)
    m = np.arange(-order + 1, order, 2)
    prototype = -np.exp(1j * np.pi * m / (2 * order))
    analog = warped / prototype
    poles = (4.0 + analog) / (4.0 - analog)
    upper = poles[poles.imag > 0]
    upper = upper[np.argsort(1.0 - np.abs(upper))[::-1]]
    a1, a2 = -2.0 * upper.real, np.abs(upper) ** 2
    gain = (1.0 - a1 + a2) / 4.0  # |1 + p|^2 / 4: |H(-1)| = 1 for each section
    return np.column_stack([gain, -2.0 * gain, gain, np.ones_like(gain), a1, a2])


def padding(sections: np.ndarray) -> int:
    """Samples :func:`filtfilt` extends each end by.

    As ``scipy.signal.sosfiltfilt``'s default: three times the taps of the cascade.

    Parameters
    ----------
    sections : numpy.ndarray, shape (n, 6)
        Second-order sections (:func:`highpass_sections`).

    Returns
    -------
    int
    """
    taps = 2 * len(sections) + 1
    taps -= min(int((sections[:, 2] == 0).sum()), int((sections[:, 5] == 0).sum()))
    return 3 * taps


def filtfilt(sections: np.ndarray, x) -> np.ndarray:
    """``x`` filtered by ``sections`` forward, then backward: zero phase, the squared gain.

    As ``scipy.signal.sosfiltfilt(sections, x)``: ``x`` extended at each end by
    :func:`padding` samples of its odd reflection, each pass started from the cascade's
    steady state for the first sample it sees.

    Parameters
    ----------
    sections : numpy.ndarray, shape (n, 6)
        Second-order sections (:func:`highpass_sections`).
    x : array_like, shape (samples,)
        The signal, longer than :func:`padding` samples.

    Returns
    -------
    numpy.ndarray, shape (samples,)
    """
    x = np.asarray(x, dtype=float)
    pad = padding(sections)
    if x.ndim != 1 or x.size <= pad:
        raise ParameterError(f"x: expected a signal of more than {pad} samples, got shape "
                             f"{x.shape}")
    ext = np.concatenate([2 * x[0] - x[pad:0:-1], x, 2 * x[-1] - x[-2:-pad - 2:-1]])
    y = _cascade(sections, ext)
    y = _cascade(sections, y[::-1])[::-1]
    return y[pad:-pad]


def _cascade(sections: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x`` through the sections in turn, each from its steady state for ``x[0]`` (as
    ``scipy.signal.sosfilt`` with ``sosfilt_zi(sections) * x[0]``)."""
    scale = x[0]
    for b0, b1, b2, _, a1, a2 in sections.tolist():
        block = _block_operators(b0, b1, b2, a1, a2)
        x = _section(block, x, scale * block.steady)
        scale *= (b0 + b1 + b2) / (1.0 + a1 + a2)
    return x


class _Block(NamedTuple):
    """What a section does over :data:`_BLOCK` samples, whatever its input."""

    steady: np.ndarray
    """The state after a constant input of 1 for ever."""
    observed: np.ndarray
    """``C a^k``, k < _BLOCK: the outputs of a block's start state, shape (_BLOCK, 2)."""
    toeplitz: np.ndarray
    """The outputs of a block's inputs: its impulse response, lower-triangular."""
    forcing: np.ndarray
    """``a^(_BLOCK - 1 - j) b``: what input j adds to the next block's start state."""
    jump: tuple
    """``a^_BLOCK`` as ``(j00, j01, j10, j11)``: a block's start state to the next one's."""


@functools.lru_cache(maxsize=16)
def _block_operators(b0: float, b1: float, b2: float, a1: float, a2: float) -> _Block:
    """A section's :class:`_Block`, computed once per design (a run's metrics and a sweep's
    points use one)."""
    # Transposed direct form II, y = s_0 + b0 x, as state space s' = a s + b x.
    a = np.array([[-a1, 1.0], [-a2, 0.0]])
    b = np.array([b1 - a1 * b0, b2 - a2 * b0])
    size = _BLOCK
    powers = [np.eye(2)]
    for _ in range(size):
        powers.append(a @ powers[-1])
    powers = np.array(powers)
    observed = powers[:size, 0, :]  # C a^k with C = [1, 0]
    response = np.concatenate([[b0], observed[:-1] @ b])
    lags = np.arange(size)[:, None] - np.arange(size)[None, :]
    toeplitz = np.where(lags >= 0, response[np.maximum(lags, 0)], 0.0)
    return _Block(np.linalg.solve(np.eye(2) - a, b), observed, toeplitz,
                  powers[size - 1::-1] @ b, tuple(powers[size].ravel().tolist()))


def _section(block: _Block, x: np.ndarray, s0: np.ndarray) -> np.ndarray:
    """``y[n] = s[n][0] + b0 x[n]``, ``s[n + 1] = a s[n] + b x[n]`` from ``s[0] = s0``.

    The recursion advances :data:`_BLOCK` samples per step: a block's outputs are its start
    state through ``C a^k`` plus its inputs through the lower-triangular Toeplitz matrix of
    the impulse response, so a signal of n samples takes n / 64 steps in Python instead of
    n. Both products are BLAS products, a fraction of the cost of einsum's loops; the native
    runs (:mod:`~itsense_cosim.scenarios.runner`) hold BLAS to one thread, so products this
    small do not start its threads.
    """
    n, size = x.size, _BLOCK
    blocks = -(-n // size)
    inputs = np.zeros(blocks * size)
    inputs[:n] = x
    inputs = inputs.reshape(blocks, size)
    forced = inputs @ block.forcing
    # The one sequential part, on Python floats: a numpy product of a 2 x 2 matrix costs
    # ten times as much as the arithmetic.
    j00, j01, j10, j11 = block.jump
    u, v = (float(s) for s in s0)
    starts = []
    for f0, f1 in forced.tolist():
        starts.append((u, v))
        u, v = j00 * u + j01 * v + f0, j10 * u + j11 * v + f1
    states = np.array(starts)
    out = inputs @ block.toeplitz.T
    out += states[:, :1] * block.observed[:, 0] + states[:, 1:] * block.observed[:, 1]
    return out.ravel()[:n]
