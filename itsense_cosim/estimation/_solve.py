"""Least squares on accumulated normal equations, guarded against ill-conditioning.

Both functions take one system or a stack of them (leading axes), so that the estimates an
online estimator recorded along a run are solved together.
"""

import numpy as np

__all__ = ["equilibrated", "guarded_solve"]


def equilibrated(info: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigen-decomposition of ``info`` scaled to a unit diagonal.

    Returns ``(lam, vec, inv)``: ascending eigenvalues and eigenvectors of
    ``diag(inv) info diag(inv)``, with ``inv = 1 / sqrt(diag(info))``, 0 where a diagonal
    entry is not positive (a parameter no row touches, or one that a compensation left
    without information). ``info`` may be a stack ``(..., n, n)``.
    """
    diag = np.diagonal(info, axis1=-2, axis2=-1)
    inv = np.where(diag > 0, 1.0 / np.sqrt(np.where(diag > 0, diag, 1.0)), 0.0)
    lam, vec = np.linalg.eigh(info * (inv[..., :, None] * inv[..., None, :]))
    return lam, vec, inv


def guarded_solve(info: np.ndarray, rhs: np.ndarray, prior: np.ndarray,
                  min_excitation: float) -> tuple[np.ndarray, float | np.ndarray]:
    """Solve ``info theta = rhs`` only along the directions the data determine.

    The matrix is equilibrated (unit diagonal) and eigen-decomposed; directions whose
    eigenvalue is below ``min_excitation`` times the largest keep their ``prior`` value
    instead of amplifying noise (points close to each other leave some directions almost
    unobserved: the ill-conditioning the paper warns about in section 3).

    Parameters
    ----------
    info, rhs : numpy.ndarray
        ``sum W^T W`` and ``sum W^T y`` of the rows so far, shapes ``(n, n)`` and ``(n,)``,
        or stacks ``(..., n, n)`` and ``(..., n)`` of such systems.
    prior : numpy.ndarray
        Value kept along undetermined directions, shape ``(n,)``.
    min_excitation : float
        Relative eigenvalue below which a direction counts as undetermined.

    Returns
    -------
    theta : numpy.ndarray
        The solution, shaped as ``rhs``.
    excitation : float or numpy.ndarray
        Smallest over largest eigenvalue of the equilibrated matrix (0 when nothing is
        known); an array of the leading shape for a stack.
    """
    lam, vec, inv = equilibrated(info)
    top = lam[..., -1]
    known = top > 0  # not, e.g., before any row touched a parameter
    keep = lam > min_excitation * top[..., None]
    residual = inv * (rhs - info @ prior)
    along = np.einsum("...ji,...j->...i", vec, residual)
    along = np.where(keep, along / np.where(keep, lam, 1.0), 0.0)
    theta = np.where(known[..., None], prior + inv * np.einsum("...ij,...j->...i", vec, along),
                     prior)
    excitation = np.where(known, np.maximum(lam[..., 0] / np.where(known, top, 1.0), 0.0), 0.0)
    return theta, (float(excitation) if excitation.ndim == 0 else excitation)
