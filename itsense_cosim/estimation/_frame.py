"""The internal estimation frame and the change back to the user's frame.

The "= 1" normalisation of eq. 6 cannot describe a surface through the origin, and eq. 7
mixes squared and linear coordinates, so metres would leave the point row about 1e-3 of the
normal rows. The estimator therefore works in ``u = (r - center) / scale``: ``center`` is
the first contact point moved ``scale`` along its outward normal, out of the object. For a
convex object that point is at distance ``scale`` from the surface whatever the object's
size (a point moved inwards would land on the far side of any object of diameter ``scale``),
and the data sit at distances of order one from the origin.
"""

import numpy as np

__all__ = ["Frame"]


class Frame:
    """``u = (r - center) / scale``.

    Parameters
    ----------
    center : numpy.ndarray
        Origin of the internal frame in the user's frame (m).
    scale : float
        Unit length of the internal frame (m).
    """

    def __init__(self, center: np.ndarray, scale: float):
        self.center = np.array(center, dtype=float)
        self.scale = float(scale)

    @classmethod
    def from_contact(cls, point: np.ndarray, normal: np.ndarray, scale: float) -> "Frame":
        """The frame whose origin is ``scale`` outside ``point`` along its outward ``normal``.

        Parameters
        ----------
        point : numpy.ndarray
            The first contact point (m).
        normal : numpy.ndarray
            The outward unit normal there.
        scale : float
            Unit length of the frame (m).

        Returns
        -------
        Frame
        """
        return cls(point + scale * normal, scale)

    def to_internal(self, r: np.ndarray) -> np.ndarray:
        """Internal coordinates of points ``r`` (m), shape ``(..., dim)``."""
        return (r - self.center) / self.scale

    def homogeneous(self, q: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(A, b, c)`` with ``r^T A r + 2 b^T r + c = 0`` (m) equal to the internal quadric.

        The internal quadric is ``u^T Q u + 2 p^T u = 1`` of ``q`` and ``p``.

        Substituting ``u = (r - center) / scale`` in ``u^T Q u + 2 p^T u - 1`` keeps the sign
        of the internal function, so the outward side is the same in both frames.
        """
        c0, s = self.center, self.scale
        a = q / s**2
        b = p / s - q @ c0 / s**2
        c = c0 @ q @ c0 / s**2 - 2.0 * (p @ c0) / s - 1.0
        return a, b, float(c)
