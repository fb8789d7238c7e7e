"""Bias compensation of the least-squares rows for noise in the points and in the normals.

The rows of ``"lsq"`` (see ``online``) are quadratic in the measured point and use the
measured normal, so noise does not average out of the normal equations: with ``u~ = u + du``
and a normal ``n~`` tilted by ``dn``, the expected contribution of one contact is its
noiseless contribution plus a term of the order of the noise variance, and the least-squares
solution of the sums is biased by an amount that does not shrink with more contacts (the
errors-in-variables bias of algebraic conic and quadric fits: Zhang, Image Vis. Comput.
15(1), 1997; Kukush, Markovsky & Van Huffel, Comput. Stat. Data Anal. 47(1), 2004).
Subtracting the expected noise term from the sums removes it.

Noise model, in the estimation frame: ``du`` of covariance ``s_u^2 I`` with
``s_u = point_noise / scale``, ``dn`` tangent to the unit sphere of covariance
``s_n^2 (I - n n^T)`` with ``s_n = normal_noise``, independent. To second order, with
``J = J(u)``, ``phi = phi(u)``, ``P = I - n n^T``, ``G_i = dJ / du_i`` and ``q`` the row with
``q theta = trace(Q)``,

- point row: ``E[phi~ phi~^T] = phi phi^T + 4 s_u^2 J^T J + s_u^2 (phi q^T + q phi^T)``,
  ``E[phi~] = phi + s_u^2 q`` (``phi(u + du) = phi + 2 du^T J + du^T Q du``);
- tangent rows: ``E[J~^T P~ J~] = J^T P J + s_u^2 sum_i G_i^T P G_i
  + s_n^2 J^T ((dim - 1) n n^T - P) J`` (``n~ = n (1 - |dn|^2 / 2) + dn`` on the sphere).

With the weights ``w_p = 1 / (2 s_u)`` and ``w_n = 1 / s_n`` the noise terms of one contact
add up to ``dim (J^T n)(J^T n)^T + (phi q^T + q phi^T) / 4 + (s_u / s_n)^2 (sum_i G_i^T G_i
- J_Q(n)^T J_Q(n))`` in the information matrix and ``q / 4`` in the right-hand side
(``sum_i G_i^T n n^T G_i = J_Q(n)^T J_Q(n)``, ``J_Q`` the ``Q`` part of ``J``, because
``Q`` is symmetric), so a few running sums suffice. Evaluating them at the noisy data changes
their expectation at fourth order only.

The model fixes the shape of the noise, not its level, which is estimated from the data
(renormalisation: Kanatani, Statistical Optimization for Geometric Computation, 1996). With
``M`` and ``N`` the sums and the noise terms augmented by the target column, ``E[M] - c N``
is singular at the true level ``c``, the true parameters its null vector; ``c`` is taken as
the largest level that keeps ``M - c N`` positive semi-definite (the smallest generalised
eigenvalue of the pair), and the compensated equations are solved there. Being the minimum
of a sum of squares in which the parameters are fitted, it comes out low by up to about
``n_params / N`` for ``N`` contacts, which leaves that fraction of the bias. The levels of
``point_noise`` and ``normal_noise`` therefore do not matter, only their ratio: consistent
when the noise has the model's shape, and within 0.1 mm on the spatial scenarios' IT noise,
which has not (the contact slides along the fingertip and tilts the normal with it; see
tests/test_estimation_bias.py).
"""

import numpy as np

from ._layout import Layout
from ._solve import equilibrated, guarded_solve

__all__ = ["NoiseTerms", "compensated_solve"]


class NoiseTerms:
    """The expected noise contribution of the rows, from running sums over the contacts.

    Parameters
    ----------
    layout : Layout
        Parameter layout.
    ratio : float
        ``s_u / s_n``: point noise in the estimation frame over normal noise (rad).

    Notes
    -----
    The sums are the caller's, kept with its other sums of the contacts: ``normal_gram`` the
    sum of ``(J^T n)(J^T n)^T``, ``gram_q`` that of ``J_Q(n)^T J_Q(n)`` (``J_Q(n) = J(n) -
    J(0)``) and ``count`` the number of contacts.
    """

    def __init__(self, layout: Layout, ratio: float):
        self.layout = layout
        dim = layout.dim
        zero = layout.gradient_map(np.zeros(dim))
        grads = layout.gradient_map(np.eye(dim)) - zero  # G_i, shape (dim, dim, n)
        self._ratio2 = float(ratio) ** 2
        self._gram = np.einsum("iak,ial->kl", grads, grads)
        self.trace_row = np.einsum("iik->k", grads)

    def expected(self, phi_sum: np.ndarray, sums: tuple) -> tuple[np.ndarray, np.ndarray]:
        """The noise terms of the information matrix and right-hand side at the model's level.

        Parameters
        ----------
        phi_sum : numpy.ndarray
            The sum of the point rows (unweighted).
        sums : tuple
            ``(normal_gram, gram_q, count)`` of the same contacts (see the class notes).

        Returns
        -------
        info, rhs : numpy.ndarray
            The terms; for stacks of both arguments (leading axes), stacks.
        """
        normal_gram, gram_q, count = sums
        q, count = self.trace_row, np.asarray(count, dtype=float)[..., None]
        info = (self.layout.dim * normal_gram
                + 0.25 * (phi_sum[..., :, None] * q + q[:, None] * phi_sum[..., None, :])
                + self._ratio2 * (count[..., None] * self._gram - gram_q))
        return info, 0.25 * count * q


def compensated_solve(info: np.ndarray, rhs: np.ndarray, target_power: float,
                      noise_info: np.ndarray, noise_rhs: np.ndarray, prior: np.ndarray,
                      min_excitation: float) -> tuple[np.ndarray, float, float]:
    """Least squares on the normal equations with the noise terms removed at the data's level.

    Parameters
    ----------
    info, rhs : numpy.ndarray
        ``sum W^T W`` and ``sum W^T y`` of the weighted rows.
    target_power : float
        ``sum y^T y``.
    noise_info, noise_rhs : numpy.ndarray
        Their expected noise terms at the model's noise level (:meth:`NoiseTerms.expected`).
    prior, min_excitation
        As in :func:`~._solve.guarded_solve`.

    Every argument but ``prior`` and ``min_excitation`` may also be a stack of such
    systems (leading axes), which gives stacks of the results.

    Returns
    -------
    theta : numpy.ndarray
        The solution.
    excitation : float
        Of the compensated information matrix (see ``guarded_solve``).
    scale : float
        The estimated noise level, as a factor on the model's variances (0 when the data
        show none).
    """
    n, lead = rhs.shape[-1], rhs.shape[:-1]
    full = np.empty(lead + (n + 1, n + 1))
    full[..., :n, :n], full[..., n, n] = info, target_power
    full[..., :n, n] = full[..., n, :n] = -rhs
    noise = np.zeros(lead + (n + 1, n + 1))
    noise[..., :n, :n] = noise_info
    noise[..., :n, n] = noise[..., n, :n] = -noise_rhs
    # The largest c with M - c N positive semi-definite: 1 / the largest mu of N v = mu M v.
    # A direction the data leave (almost) free makes mu large and c small: missing
    # excitation can only weaken the compensation, never pass for noise; noiseless data,
    # whose M is singular along the solution, get none.
    lam, vec, inv = equilibrated(full)
    definite = lam[..., :1] > 0
    white = vec / np.sqrt(np.where(definite, lam, 1.0))[..., None, :]
    scaled = noise * (inv[..., :, None] * inv[..., None, :])
    mu = np.linalg.eigvalsh(np.swapaxes(white, -1, -2) @ scaled @ white)[..., -1]
    scale = np.where(definite[..., 0] & (mu > 0), 1.0 / np.where(mu > 0, mu, 1.0), 0.0)
    theta, excitation = guarded_solve(info - scale[..., None, None] * noise_info,
                                      rhs - scale[..., None] * noise_rhs, prior, min_excitation)
    return theta, excitation, (float(scale) if scale.ndim == 0 else scale)
