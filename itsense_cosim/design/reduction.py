"""Model reduction of linearised loops, to what the design models keep of a Jacobian model.

A loop linearised from the composed closed loop (:mod:`~itsense_cosim.design.loop_design`)
has states its input cannot reach or its output cannot see (:func:`structural_states`, from
the sparsity alone), modes at ``z = 1`` the input cannot reach (:func:`without_integrators`)
and balanced states of negligible Hankel singular value (:func:`balanced_truncation`);
:func:`reduced_model` drops the three and checks the frequency response of the result
against the unreduced model. :func:`without_uncontrollable` projects out the real modes no
input moves of a continuous model (:mod:`~itsense_cosim.design.linearize`).
"""

import math

import control
import numpy as np
import scipy.linalg as sla

from .._checks import finite_array
from ..errors import ParameterError

__all__ = ["UNIT_CIRCLE_GAP", "REDUCTION_TOL", "structural_states", "without_integrators",
           "balanced_truncation", "hsv_tolerance", "reduced_model", "without_uncontrollable"]

UNIT_CIRCLE_GAP = 1e-6
"""Eigenvalues within this of ``z = 1`` form the integrator cluster split off the model."""
REDUCTION_TOL = 1e-5
"""Largest relative error of the reduced model's frequency response against the full one."""


def structural_states(a, b, c):
    """States reachable from the input and seen by the output in the sparsity of (a, b, c).

    Parameters
    ----------
    a, b, c : numpy.ndarray
        A discrete single-input single-output model ``x+ = a x + b u``, ``y = c x``.

    Returns
    -------
    numpy.ndarray of bool
        Per state, whether it is kept.
    """
    graph = a != 0

    def closure(seed, step):
        found = seed
        while True:
            grown = found | step(found)
            if np.array_equal(grown, found):
                return found
            found = grown

    reach = closure(b[:, 0] != 0, lambda s: graph[:, s].any(axis=1))
    seen = closure(c[0] != 0, lambda s: graph[s, :].any(axis=0))
    return reach & seen


def without_integrators(a, b, c):
    """The part of (a, b, c) away from ``z = 1``, the integrator cluster dropped.

    An ordered real Schur form puts the cluster last, a Sylvester equation decouples it; its
    input matrix must vanish (modes the input does not reach), else the loop has an
    integrator the force PI would have to close and the model is refused.

    Parameters
    ----------
    a, b, c
        As for :func:`structural_states`.

    Returns
    -------
    a, b, c : numpy.ndarray
        The model without its modes at ``z = 1``.
    """
    t, z, kept = sla.schur(a, output="real",
                           sort=lambda re, im: abs(complex(re, im) - 1.0) > UNIT_CIRCLE_GAP)
    if kept == a.shape[0]:
        return a, b, c
    coupling = sla.solve_sylvester(t[:kept, :kept], -t[kept:, kept:], -t[:kept, kept:])
    basis = np.eye(a.shape[0])
    basis[:kept, kept:] = coupling
    b_t = np.linalg.solve(z @ basis, b)
    if np.abs(b_t[kept:]).max() > 1e-9 * np.abs(b_t).max():
        raise ParameterError("loop: the opened loop has an integrator (a pole at z = 1) that "
                             "its input reaches; expected a stable plant with the PI off")
    return t[:kept, :kept], b_t[:kept], c @ z[:, :kept]


def balanced_truncation(a, b, c, hsv_tol):
    """Balanced truncation (square-root method) of a stable discrete model.

    Parameters
    ----------
    a, b, c : numpy.ndarray
        A discrete single-input single-output model ``x+ = a x + b u``, ``y = c x``.
    hsv_tol : float
        Balanced states whose Hankel singular value is below this times the largest are
        truncated.

    Returns
    -------
    a, b, c : numpy.ndarray
        The truncated balanced model.
    """
    def factor(gram):
        lam, vec = np.linalg.eigh((gram + gram.T) / 2)
        return vec * np.sqrt(np.clip(lam, 0.0, None))

    lc = factor(sla.solve_discrete_lyapunov(a, b @ b.T))
    lo = factor(sla.solve_discrete_lyapunov(a.T, c.T @ c))
    u, s, vt = np.linalg.svd(lo.T @ lc)
    order = int(np.sum(s > hsv_tol * s[0]))
    scale = np.diag(s[:order] ** -0.5)
    left, right = scale @ u[:, :order].T @ lo.T, lc @ vt[:order].T @ scale
    return left @ a @ right, left @ b, c @ right


def hsv_tolerance(hsv_tol) -> float:
    """The relative Hankel-singular-value tolerance ``hsv_tol``, checked to lie in (0, 1).

    Raises
    ------
    ParameterError
        When ``hsv_tol`` is not a finite number strictly between 0 and 1.
    """
    value = float(finite_array("hsv_tol", hsv_tol, ()))
    if not 0 < value < 1:
        raise ParameterError(f"hsv_tol: expected a value in (0, 1), got {hsv_tol!r}")
    return value


def _response(a, b, c, d, zs):
    eye = np.eye(a.shape[0])
    return np.array([(c @ np.linalg.solve(z * eye - a, b))[0, 0] + d[0, 0] for z in zs])


def reduced_model(a, b, c, d, dt, hsv_tol, inputs, outputs, name):
    """The Jacobian model (a, b, c, d) reduced, and checked against the full one.

    Its unreachable or unseen states, its integrator cluster and its negligible balanced
    states are dropped.

    Parameters
    ----------
    a, b, c, d : numpy.ndarray
        The discrete single-input single-output model.
    dt : float
        Its sampling period (s).
    hsv_tol : float
        As for :func:`balanced_truncation`, in (0, 1) (:func:`hsv_tolerance`).
    inputs, outputs : list of str
        Its signals' names.
    name : str
        The system's name.

    Returns
    -------
    control.StateSpace

    Raises
    ------
    ParameterError
        When the reduced model's frequency response is more than :data:`REDUCTION_TOL` off
        the full one's (relative) up to Nyquist.
    """
    keep = structural_states(a, b, c)
    full = (a[np.ix_(keep, keep)], b[keep], c[:, keep])
    reduced = balanced_truncation(*without_integrators(*full), hsv_tol)
    zs = np.exp(1j * np.geomspace(1e-2, math.pi, 200))
    g_full, g_red = _response(*full, d, zs), _response(*reduced, d, zs)
    error = float(np.max(np.abs(g_red - g_full) / np.abs(g_full)))
    if error > REDUCTION_TOL:
        raise ParameterError(f"hsv_tol: the reduced model is {error:.3g} off the full one "
                             f"(relative), above {REDUCTION_TOL:g}; pass a smaller hsv_tol")
    return control.ss(*reduced, d, dt, inputs=inputs, outputs=outputs, name=name)


def without_uncontrollable(sys, rtol=1e-9):
    """``sys`` without its real modes the input does not reach (relative reach below ``rtol``).

    The modes go one at a time: for a left eigenvector ``w`` with ``w^T B = 0`` the subspace
    ``w^T x = 0`` is invariant and holds the whole input-output behaviour.
    """
    a, b, c, d = sys.A, sys.B, sys.C, sys.D
    while a.shape[0] > 1:
        lam, vecs = np.linalg.eig(a.T)
        real = np.abs(lam.imag) <= 1e-12 * max(1.0, np.abs(lam).max())
        w = np.real(vecs[:, real])
        reach = np.abs(w.T @ b).max(axis=1) / (np.linalg.norm(b) + 1e-300)
        if not reach.size or reach.min() > rtol:
            break
        basis = np.linalg.svd(w[:, [int(np.argmin(reach))]].T)[2][1:].T
        a, b, c = basis.T @ a @ basis, basis.T @ b, c @ basis
    return control.ss(a, b, c, d, inputs=sys.input_labels, outputs=sys.output_labels)
