"""One step of the online estimators: the paper's eq. 11 and recursive least squares; and
the spacing rule that decides which contacts they are given.

Both steps act on a block of rows ``W`` (one measurement) with targets ``y``. Each is written once
as a symbolic CasADi step; given a stack of blocks, the step is folded over them in order in
compiled code (stepping numpy through the ten thousand contacts of a run had cost some
30 us each, most of a compared run's time). The functions are public so that the behaviour
of the paper's gain can be examined on its own (see :func:`projection_step`).
"""

import functools

import casadi as ca
import numpy as np

from ..cosim.codegen import BufferedCall, compiled
from ..errors import ParameterError

__all__ = ["projection_step", "rls_step", "spaced"]

_FOLD = 128
"""Blocks per compiled call; a shorter stack is padded with blocks marked inactive."""


def projection_step(theta: np.ndarray, rows: np.ndarray, targets: np.ndarray,
                    mu: float) -> np.ndarray:
    """Eq. 11 with ``P = c I`` and ``c = mu / trace(W W^T)``; eq. 15 is ``mu = 2``.

    The error ``theta - theta*`` is multiplied by ``B = I - c W^T W``. Since
    ``trace(W W^T) >= lambda_max(W^T W)``, any ``0 < mu < 2`` keeps ``|B| <= 1``. With a
    single row ``w`` and ``mu = 2``, ``B = I - 2 w w^T / |w|^2`` is a reflection: the
    component of the error along ``w`` changes sign and the error norm never shrinks. With
    several rows the same gain is below ``2 / lambda_max`` and the error decreases along
    ``W``'s row space; ``mu`` of about 0.5-1 converges fastest. A block of zeros leaves the
    estimate as it is.

    Parameters
    ----------
    theta : numpy.ndarray
        Current estimate, shape ``(n,)``.
    rows : numpy.ndarray
        ``W``, shape ``(m, n)``, or ``(N, m, n)`` for ``N`` steps in order.
    targets : numpy.ndarray
        ``y``, shape ``(m,)``, the same for every step.
    mu : float
        Gain numerator.

    Returns
    -------
    numpy.ndarray
        The new estimate.
    """
    return _stepped("projection", theta, rows, targets, (mu,))


def rls_step(theta: np.ndarray, cov: np.ndarray, rows: np.ndarray, targets: np.ndarray,
             forgetting: float, max_trace: float) -> tuple[np.ndarray, np.ndarray]:
    """Recursive least squares with exponential forgetting on a block of rows.

    Minimises ``sum_k forgetting^(N-k) |W_k theta - y_k|^2``. Forgetting inflates the
    covariance in directions the data no longer excite (wind-up while the finger rests);
    it is skipped once ``trace(cov)`` exceeds ``max_trace``.

    Parameters
    ----------
    theta, cov : numpy.ndarray
        Estimate ``(n,)`` and covariance-like matrix ``(n, n)``, the inverse of the
        weighted information.
    rows, targets : numpy.ndarray
        ``W`` ``(m, n)`` (or ``(N, m, n)`` for ``N`` steps in order) and ``y`` ``(m,)``.
    forgetting : float
        Factor in (0, 1]; 1 is ordinary least squares.
    max_trace : float
        Bound on ``trace(cov)`` above which forgetting is suspended.

    Returns
    -------
    theta, cov : numpy.ndarray
        Updated estimate and matrix.
    """
    n = len(theta)
    state = np.concatenate([theta, np.asarray(cov, dtype=float).ravel(order="F")])
    state = _stepped("rls", state, rows, targets, (forgetting, max_trace))
    return state[:n], state[n:].reshape((n, n), order="F")


def spaced(points: np.ndarray, last, min_spacing: float) -> np.ndarray:
    """Which of ``points`` (shape ``(N, dim)``, m), taken in order, lie farther than
    ``min_spacing`` (m) from the last point kept before them, starting from ``last`` (None:
    the first is kept). Sequential by nature, so compiled: a resting finger gives thousands of
    candidates in a row, and numpy stepping through them one by one had cost more than the
    estimators.

    Returns
    -------
    numpy.ndarray of bool, shape ``(N,)``
    """
    points = np.asarray(points, dtype=float)
    count, dim = points.shape
    kept = np.zeros(count, dtype=bool)
    state = np.full(dim, np.inf) if last is None else np.asarray(last, dtype=float)
    fold = _spacing(dim)
    for start in range(0, count, _FOLD):
        piece = points[start:start + _FOLD]
        active = np.zeros((1, _FOLD))
        active[0, :len(piece)] = 1.0
        padded = np.zeros((dim, _FOLD))
        padded[:, :len(piece)] = piece.T
        lasts, keep = fold(state, padded, min_spacing**2, active)
        kept[start:start + len(piece)] = keep[0, :len(piece)] > 0.5
        state = lasts[:, len(piece) - 1].copy()
    return kept


@functools.cache
def _spacing(dim: int) -> BufferedCall:
    """The spacing rule folded over :data:`_FOLD` candidates, compiled; ``last`` starts at
    infinity when nothing was kept yet."""
    last, point = ca.SX.sym("last", dim), ca.SX.sym("point", dim)
    near, active = ca.SX.sym("near"), ca.SX.sym("active")
    keep = ca.logic_and(active > 0, ca.sumsqr(point - last) > near)
    rule = ca.Function("spacing", [last, point, near, active],
                       [ca.if_else(keep, point, last), keep],
                       ["last", "point", "near", "active"], ["last_next", "keep"])
    return BufferedCall(compiled(rule.mapaccum("spacing_fold", _FOLD)))


def _stepped(kind, state, rows, targets, options):
    """``state`` after the steps of ``kind`` for each block of ``rows`` in order."""
    state = np.asarray(state, dtype=float)
    rows = np.asarray(rows, dtype=float)
    if rows.ndim not in (2, 3):
        raise ParameterError(f"rows: expected a block (m, n) or a stack of blocks (N, m, n), "
                             f"got shape {rows.shape}")
    blocks = rows[None] if rows.ndim == 2 else rows
    count, m, n = blocks.shape
    if count == 1:
        step = _step(kind, m, n)
        args = (state, blocks[0].ravel(order="F"), targets, 1.0, *options)
        return np.asarray(step(*args), dtype=float).ravel()
    fold = _folded(kind, m, n)
    flat = blocks.transpose(0, 2, 1).reshape(count, m * n)  # each block column-major
    constants = np.tile(np.r_[np.asarray(targets, dtype=float), options][:, None],
                        (1, _FOLD))
    for start in range(0, count, _FOLD):
        piece = flat[start:start + _FOLD]
        active = np.zeros((1, _FOLD))
        active[0, :len(piece)] = 1.0
        padded = np.zeros((m * n, _FOLD))
        padded[:, :len(piece)] = piece.T
        state = fold(state, padded, constants[:m], active, *constants[m:, None, :])[0]
        state = state.ravel().copy()
    return state


@functools.cache
def _step(kind: str, m: int, n: int) -> ca.Function:
    """The symbolic step on a block of ``m`` rows and ``n`` parameters; ``active`` 0 leaves
    the state unchanged (the padding of a compiled fold)."""
    w = ca.reshape(ca.SX.sym("rows", m * n), m, n)
    y = ca.SX.sym("targets", m)
    active = ca.SX.sym("active")
    if kind == "projection":
        theta = ca.SX.sym("theta", n)
        mu = ca.SX.sym("mu")
        power = ca.sumsqr(w)
        moved = theta - mu / ca.if_else(power > 0, power, 1.0) * ca.mtimes(
            w.T, ca.mtimes(w, theta) - y)
        state, new, options = theta, ca.if_else(power > 0, moved, theta), [mu]
    else:
        state = ca.SX.sym("state", n + n * n)
        theta, cov = state[:n], ca.reshape(state[n:], n, n)
        forgetting, max_trace = ca.SX.sym("forgetting"), ca.SX.sym("max_trace")
        lam = ca.if_else(ca.trace(cov) < max_trace, forgetting, 1.0)
        pw = ca.mtimes(cov, w.T)
        gain = ca.solve(lam * ca.SX.eye(m) + ca.mtimes(w, pw), pw.T).T
        theta = theta + ca.mtimes(gain, y - ca.mtimes(w, theta))
        cov = (cov - ca.mtimes(gain, pw.T)) / lam
        new, options = ca.vertcat(theta, ca.vec(0.5 * (cov + cov.T))), [forgetting, max_trace]
    return ca.Function(f"{kind}_step_{m}x{n}", [state, ca.vec(w), y, active, *options],
                       [ca.if_else(active > 0, new, state)])


@functools.cache
def _folded(kind: str, m: int, n: int) -> BufferedCall:
    """:func:`_step` folded over :data:`_FOLD` blocks, compiled."""
    return BufferedCall(compiled(_step(kind, m, n).fold(_FOLD)))
