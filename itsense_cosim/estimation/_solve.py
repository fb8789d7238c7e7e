"""Least squares on accumulated normal equations, guarded against ill-conditioning."""

import numpy as np

__all__ = ["equilibrated", "guarded_solve"]


def equilibrated(info: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigen-decomposition of ``info`` scaled to a unit diagonal.

    Returns ``(lam, vec, inv)``: ascending eigenvalues and eigenvectors of
    ``diag(inv) info diag(inv)``, with ``inv = 1 / sqrt(diag(info))``, 0 where a diagonal
    entry is not positive (a parameter no row touches, or one that a compensation left
    without information).
    """
    diag = np.diag(info)
    inv = np.zeros(len(diag))
    inv[diag > 0] = 1.0 / np.sqrt(diag[diag > 0])
    lam, vec = np.linalg.eigh(info * np.outer(inv, inv))
    return lam, vec, inv


def guarded_solve(info: np.ndarray, rhs: np.ndarray, prior: np.ndarray,
                  min_excitation: float) -> tuple[np.ndarray, float]:
    """Solve ``info theta = rhs`` only along the directions the data determine.

    The matrix is equilibrated (unit diagonal) and eigen-decomposed; directions whose
    eigenvalue is below ``min_excitation`` times the largest keep their ``prior`` value
    instead of amplifying noise (points close to each other leave some directions almost
    unobserved: the ill-conditioning the paper warns about in section 3).

    Parameters
    ----------
    info, rhs : numpy.ndarray
        ``sum W^T W`` and ``sum W^T y`` of the rows so far.
    prior : numpy.ndarray
        Value kept along undetermined directions.
    min_excitation : float
        Relative eigenvalue below which a direction counts as undetermined.

    Returns
    -------
    theta : numpy.ndarray
        The solution.
    excitation : float
        Smallest over largest eigenvalue of the equilibrated matrix (0 when nothing is known).
    """
    if not np.any(np.diag(info) > 0):
        return prior.copy(), 0.0
    lam, vec, inv = equilibrated(info)
    if lam[-1] <= 0:
        return prior.copy(), 0.0
    keep = lam > min_excitation * lam[-1]
    residual = inv * (rhs - info @ prior)
    basis = vec[:, keep]
    theta = prior + inv * (basis @ ((basis.T @ residual) / lam[keep]))
    return theta, max(float(lam[0] / lam[-1]), 0.0)
