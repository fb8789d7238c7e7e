"""Parameter layout of the quadric ``u^T Q u + 2 p^T u = 1`` and its regression rows.

The parameter vector follows the paper (eq. 9): ``q11 q22 q33 q12 q23 q13 p1 p2 p3`` in 3-D
and ``q11 q22 q12 p1 p2`` in 2-D. With ``shape="sphere"`` the constraint ``Q = q I`` (a circle
in 2-D) leaves ``q p1 .. pd``. Two maps carry the data: ``J(u) theta = Q u + p`` (half the
gradient) and the point row ``phi(u) theta = u^T Q u + 2 p^T u``, which is ``u^T J(u)`` with
the ``p`` part doubled, so both come from one table of index triples.
"""


import numpy as np

from .._checks import positive
from ..errors import ParameterError

__all__ = ["SHAPES", "Layout", "check_options"]

SHAPES = ("general", "sphere")


class Layout:
    """Where each entry of ``Q`` and ``p`` sits in the parameter vector.

    Parameters
    ----------
    dim : int
        2 (a conic in a plane) or 3 (a quadric surface).
    shape : str
        ``"general"`` (every symmetric ``Q``) or ``"sphere"`` (``Q = q I``).
    """

    def __init__(self, dim: int, shape: str):
        self.dim, self.shape = dim, shape
        if shape == "general":
            pairs = [(i, i) for i in range(dim)] + ([(0, 1), (1, 2), (0, 2)] if dim == 3
                                                     else [(0, 1)])
            triples = [(i, k, j) for j, (a, b) in enumerate(pairs)
                       for i, k in dict.fromkeys([(a, b), (b, a)])]
            self.n_q = len(pairs)
        else:
            triples = [(i, i, 0) for i in range(dim)]
            self.n_q = 1
        rows, comps, cols = (np.array(t, dtype=int) for t in zip(*triples, strict=True))
        self._rows, self._comps, self._cols = rows, comps, cols
        self.n_params = self.n_q + dim
        self._diag = np.arange(dim)

    def gradient_map(self, u: np.ndarray) -> np.ndarray:
        """``J(u)`` of a point ``u``, shape ``(dim, n_params)`` (``(N, dim, n_params)`` for N)."""
        lead = u.shape[:-1]
        jac = np.zeros(lead + (self.dim, self.n_params))
        jac[..., self._rows, self._cols] = u[..., self._comps]
        jac[..., self._diag, self.n_q + self._diag] = 1.0
        return jac

    def point_row(self, u: np.ndarray, jac: np.ndarray) -> np.ndarray:
        """``phi(u)`` of a point ``u`` from ``jac``, its ``J(u)``.

        ``phi theta = u^T Q u + 2 p^T u``.
        """
        phi = np.einsum("...i,...ij->...j", u, jac)
        phi[..., self.n_q:] += u
        return phi

    def unpack(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Q, p)`` from a parameter vector ``theta``, or stacks of them from a stack.

        Extra trailing entries, such as k, are ignored; a stack has shape ``(..., n)``.
        """
        q = np.zeros(theta.shape[:-1] + (self.dim, self.dim))
        q[..., self._rows, self._comps] = theta[..., self._cols]
        return q, np.array(theta[..., self.n_q:self.n_params], dtype=float)

    def pack(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The parameter vector of ``q`` and ``p``; for ``"sphere"`` the mean diagonal of ``q``."""
        theta = np.empty(self.n_params)
        if self.shape == "general":
            theta[self._cols] = q[self._rows, self._comps]
        else:
            theta[0] = np.trace(q) / self.dim
        theta[self.n_q:] = p
        return theta


def check_options(dim, method, methods, shape, length_scale, point_noise, normal_noise):
    """Validate the options shared by the online and batch estimators.

    Parameters
    ----------
    dim : int
        2 or 3.
    method : str
        The method asked for.
    methods : sequence of str
        The methods there are.
    shape : str
        One of :data:`SHAPES`.
    length_scale : float
        Unit length of the estimation frame (m), > 0.
    point_noise, normal_noise : float
        Expected errors of the points (m) and normals (rad), > 0.

    Returns
    -------
    tuple of float
        ``(length_scale, point_noise, normal_noise)``, checked.

    Raises
    ------
    ParameterError
        Naming the first option that is not valid.
    """
    if dim not in (2, 3) or isinstance(dim, bool):
        raise ParameterError(f"dim: expected 2 or 3, got {dim!r}")
    if method not in methods:
        raise ParameterError(f"method: expected one of {', '.join(methods)}, got {method!r}")
    if shape not in SHAPES:
        raise ParameterError(f"shape: expected one of {', '.join(SHAPES)}, got {shape!r}")
    return (positive("length_scale", length_scale), positive("point_noise", point_noise),
            positive("normal_noise", normal_noise))
