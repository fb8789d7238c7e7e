"""One step of the online estimators: the paper's eq. 11 and recursive least squares; and
the spacing rule that decides which contacts they are given.

Both steps act on a block of rows ``W`` (one measurement) with targets ``y``. Each is written once
as a symbolic CasADi step; given a stack of blocks, the step is folded over them in order in
compiled code, which also gives the state after every block, so that the states a batch's
records ask for come from the same one call (stepping numpy through the ten thousand contacts
of a run had cost some 30 us each, most of a compared run's time). The functions are public so
that the behaviour of the paper's gain can be examined on its own (see
:func:`projection_step`).
"""

import functools

import casadi as ca
import numpy as np

from ..cosim.codegen import BufferedCall, compiled
from ..errors import ParameterError

__all__ = ["projection_step", "rls_step", "spaced"]

_FOLD = 512
"""Blocks (or spacing candidates) per compiled call; a shorter stack is padded with blocks
marked inactive. A run's batches of 500 contacts fit one call: in pieces of 128 the calls'
overhead had cost more than the steps, and a padded step costs less than a tenth of a call."""


def projection_step(theta: np.ndarray, rows: np.ndarray, targets: np.ndarray,
                    mu: float, *, at=None) -> np.ndarray:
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
    at : sequence of int, optional
        Ascending positions ``k``, ``0 <= k <= N``: return the estimates after the first ``k``
        steps instead, one row each.

    Returns
    -------
    numpy.ndarray
        The new estimate, shape ``(n,)``; with ``at``, shape ``(len(at), n)``.
    """
    return _stepped("projection", theta, rows, targets, (mu,), at)


def rls_step(theta: np.ndarray, cov: np.ndarray, rows: np.ndarray, targets: np.ndarray,
             forgetting: float, max_trace: float, *, at=None) -> tuple[np.ndarray, np.ndarray]:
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
    at : sequence of int, optional
        As for :func:`projection_step`.

    Returns
    -------
    theta, cov : numpy.ndarray
        Updated estimate and matrix; with ``at``, stacks of them, shapes ``(len(at), n)``
        and ``(len(at), n, n)``.
    """
    n = len(theta)
    state = np.concatenate([theta, np.asarray(cov, dtype=float).ravel(order="F")])
    state = _stepped("rls", state, rows, targets, (forgetting, max_trace), at)
    # The state holds the matrix column-major.
    return state[..., :n], np.swapaxes(state[..., n:].reshape(state.shape[:-1] + (n, n)), -1, -2)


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


def _stepped(kind, state, rows, targets, options, at):
    """``state`` after the steps of ``kind`` for each block of ``rows`` in order; with ``at``,
    the states after the first ``k`` blocks for each ``k`` of it, one row each."""
    state = np.asarray(state, dtype=float)
    rows = np.asarray(rows, dtype=float)
    if rows.ndim not in (2, 3):
        raise ParameterError(f"rows: expected a block (m, n) or a stack of blocks (N, m, n), "
                             f"got shape {rows.shape}")
    blocks = rows[None] if rows.ndim == 2 else rows
    count, m, n = blocks.shape
    ends = np.array([count]) if at is None else np.asarray(at, dtype=int).ravel()
    if ends.size and (ends[0] < 0 or ends[-1] > count or np.any(ends[1:] < ends[:-1])):
        raise ParameterError(f"at: expected ascending positions from 0 to {count}, got "
                             f"{ends.tolist()}")
    states = np.empty((ends.size, state.size))
    states[ends == 0] = state
    fold = _folded(kind, m, n)
    flat = blocks.reshape(count, m * n)
    for start in range(0, count, _FOLD):
        size = min(count - start, _FOLD)
        padded = np.zeros((_FOLD, m * n))
        padded[:size] = flat[start:start + size]
        active = np.zeros(_FOLD)
        active[:size] = 1.0
        after = fold(state, padded.T, targets, active, *options)[0]
        here = slice(*np.searchsorted(ends, [start, start + size], side="right"))
        states[here] = after[:, ends[here] - start - 1].T
        state = after[:, size - 1].copy()
    return states if at is not None else states[0]


@functools.cache
def _step(kind: str, m: int, n: int) -> ca.Function:
    """The symbolic step on a block of ``m`` rows and ``n`` parameters, given row after row
    (as numpy stores a stack of blocks); ``active`` 0 leaves the state unchanged (the
    padding of a compiled fold)."""
    flat = ca.SX.sym("rows", m * n)
    w = ca.reshape(flat, n, m).T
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
    return ca.Function(f"{kind}_step_{m}x{n}", [state, flat, y, active, *options],
                       [ca.if_else(active > 0, new, state)])


@functools.cache
def _folded(kind: str, m: int, n: int) -> BufferedCall:
    """:func:`_step` over :data:`_FOLD` blocks (one column each), compiled: the state after
    each block, one column each; the targets and options are the same for every block."""
    step = _step(kind, m, n)
    state, _, targets, _, *options = (ca.MX.sym(f"in{i}", step.sparsity_in(i))
                                      for i in range(step.n_in()))
    rows, active = ca.MX.sym("rows", m * n, _FOLD), ca.MX.sym("active", 1, _FOLD)
    states = step.mapaccum(f"{step.name()}_each", _FOLD)(
        state, rows, ca.repmat(targets, 1, _FOLD), active,
        *(ca.repmat(option, 1, _FOLD) for option in options))
    return BufferedCall(compiled(ca.Function(f"{kind}_fold_{m}x{n}",
                                             [state, rows, targets, active, *options],
                                             [states])))
