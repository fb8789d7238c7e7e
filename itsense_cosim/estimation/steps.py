"""One step of the online estimators: the paper's eq. 11 and recursive least squares.

Both steps act on a block of rows ``W`` (one measurement) with targets ``y``. Each is written once
as a symbolic CasADi step; given a stack of blocks, the step is folded over them in order in
compiled code (numpy's per-call overhead would dominate a run's thousands of contacts),
which gives the state after every block: the states a
batch's records ask for come from the same one call. The functions are public so that the
behaviour of the paper's gain can be examined on its own (see :func:`projection_step`).
The folds are :mod:`~itsense_cosim.compiled.folds`'s, which also run the estimator's whole
update of a contact (``online``).
"""

import functools

import casadi as ca
import numpy as np

from ..compiled.folds import compiled_fold, fold_states
from ..errors import ParameterError

__all__ = ["projection_step", "rls_step"]

def projection_step(theta: np.ndarray, rows: np.ndarray, targets: np.ndarray,
                    mu: float) -> np.ndarray:
    """Eq. 11 with ``P = c I`` and ``c = mu / trace(W W^T)``; eq. 15 is ``mu = 2``.

    The step is ``theta - c W^T e`` with eq. 10's prediction error ``e = W theta - y``, so
    the error ``theta - theta*`` is multiplied by ``B = I - c W^T W`` and the Lyapunov
    function of eq. 12, its squared norm, changes as eq. 13 says. Since
    ``trace(W W^T) >= lambda_max(W^T W)``, any ``0 < mu < 2`` keeps ``|B| <= 1``, the
    bound of eq. 14 under which it never grows. With a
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


def _stepped(kind, state, rows, targets, options):
    """``state`` after the steps of ``kind`` for each block of ``rows`` in order."""
    rows = np.asarray(rows, dtype=float)
    if rows.ndim not in (2, 3):
        raise ParameterError(f"rows: expected a block (m, n) or a stack of blocks (N, m, n), "
                             f"got shape {rows.shape}")
    blocks = rows[None] if rows.ndim == 2 else rows
    count, m, n = blocks.shape
    active = np.concatenate([blocks.reshape(count, m * n), np.ones((count, 1))], axis=1)
    constants = np.concatenate([np.asarray(targets, dtype=float), options])
    return fold_states(_folded(kind, m, n), state, active, constants)[:, -1]


@functools.cache
def step_function(kind: str, m: int, n: int) -> ca.Function:
    """The symbolic step of ``kind`` (``"projection"`` or ``"rls"``) on a block of ``m`` rows
    and ``n`` parameters: inputs the state, the rows (row after row, as numpy stores a stack
    of blocks), ``active`` (0 leaves the state unchanged: the padding of a compiled fold),
    the targets, then ``mu`` or the forgetting factor and the bound on the covariance's
    trace; output the next state."""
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
    return ca.Function(f"{kind}_step_{m}x{n}", [state, flat, active, y, *options],
                       [ca.if_else(active > 0, new, state)])


@functools.cache
def _folded(kind: str, m: int, n: int):
    """:func:`step_function` folded over :data:`_FOLD` blocks, compiled."""
    return compiled_fold(step_function(kind, m, n), 2)
