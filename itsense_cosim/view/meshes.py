"""Surface grids the 3-D views draw.

Ellipsoids, the object's quadric, and an estimated surface over the patch its contacts
cover. Every grid has shape ``(rows, columns, 3)`` (m), NaN where a node has no point on the
surface: the form a surface plot takes.
"""

import numpy as np

from ..geometry.quadric import project_on, tangent_bases

__all__ = ["ellipsoid_grid", "form_grid", "patch_grid"]

# An eigenvalue below this fraction of the largest one is a flat (cylinder axis) direction.
_FLAT = 1e-9


def ellipsoid_grid(centre: np.ndarray, axes: np.ndarray, n: int = 12) -> np.ndarray:
    """The ellipsoid ``centre + axes @ u`` over unit vectors ``u``.

    Parameters
    ----------
    centre : numpy.ndarray
        Centre (m), shape ``(3,)``.
    axes : numpy.ndarray
        Its semi-axes (m) as the columns of a 3 x 3 matrix.
    n : int
        Grid rows (from pole to pole); twice as many columns around.

    Returns
    -------
    numpy.ndarray
        Shape ``(n, 2 n, 3)``.
    """
    polar, azimuth = np.meshgrid(np.linspace(0, np.pi, n), np.linspace(0, 2 * np.pi, 2 * n),
                                 indexing="ij")
    unit = np.stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth),
                     np.cos(polar)], axis=-1)
    return centre + unit @ np.asarray(axes).T


def form_grid(form: tuple, near: np.ndarray, half_length: float, n: int = 16):
    """The closed quadric ``r^T A r + 2 b^T r + c = 0`` as a grid.

    An ellipsoid, or an elliptic cylinder cut ``half_length`` either side of the point of
    its axis nearest ``near``.

    Parameters
    ----------
    form : tuple
        ``(A, b, c)`` in m (3-D).
    near : numpy.ndarray
        A point (m) the cylinder's piece is centred on, shape ``(3,)``.
    half_length : float
        Half the cylinder's drawn length (m).
    n : int
        Grid resolution.

    Returns
    -------
    numpy.ndarray or None
        The grid, None for any other quadric (a plane, hyperboloid, empty set).
    """
    a, b, c = (np.asarray(x, dtype=float) for x in form)
    lam, vec = np.linalg.eigh(a)
    flat = np.abs(lam) <= _FLAT * np.abs(lam).max(initial=0.0)
    if flat.sum() > 1 or (lam[~flat] < 0).any():
        return None
    centre = np.linalg.lstsq(a, -b, rcond=None)[0]
    k = centre @ a @ centre - c
    if not k > 0:
        return None
    semi = np.where(flat, 0.0, np.sqrt(k / np.where(flat, 1.0, lam)))
    if not flat.any():
        return ellipsoid_grid(centre, vec * semi, n)
    axis = vec[:, flat][:, 0]
    radial = (vec * semi)[:, ~flat]
    centre = centre + ((np.asarray(near) - centre) @ axis) * axis
    around, along = np.meshgrid(np.linspace(0, 2 * np.pi, 2 * n),
                                np.linspace(-half_length, half_length, 2), indexing="ij")
    ring = np.stack([np.cos(around), np.sin(around)], axis=-1) @ radial.T
    return centre + ring + along[..., None] * axis


def patch_grid(form: tuple, points: np.ndarray, normals: np.ndarray, half_length: float,
               n: int = 15, z: float = 0.0):
    """The surface ``form`` over the patch its contacts ``points`` cover.

    The nodes of a grid in the mean tangent plane (3-D) or along the mean tangent line
    (2-D), over 1.5 times the contacts' spread, are projected onto the surface
    (:func:`~itsense_cosim.geometry.quadric.project_on`); a node whose projection fails or
    moves further than that spread is NaN. A planar (2-D) form is drawn as the cylinder
    it defines, ``half_length`` either side of the plane at height ``z``.

    Parameters
    ----------
    form : tuple
        ``(A, b, c)`` in m, 2-D or 3-D.
    points, normals : numpy.ndarray
        The contacts (m) and the object's outward normals there, shape ``(N, dim)``.
    half_length : float
        Half the drawn length (m) of a planar form's cylinder.
    n : int
        Nodes along each side.
    z : float
        Height (m) of a planar form's plane.

    Returns
    -------
    numpy.ndarray
        Shape ``(n, n, 3)`` for a 3-D form, ``(n, 2, 3)`` for a 2-D one.
    """
    dim = points.shape[1]
    normal = normals.mean(axis=0)
    tangents = tangent_bases((normal / np.linalg.norm(normal))[None])[0]
    middle = points.mean(axis=0)
    uv = (points - middle) @ tangents
    span = np.maximum(np.ptp(uv, axis=0), 2e-3)
    centre = middle + tangents @ ((uv.max(axis=0) + uv.min(axis=0)) / 2)
    steps = [np.linspace(-0.75 * s, 0.75 * s, n) for s in span]
    offsets = np.stack(np.meshgrid(*steps, indexing="ij"), axis=-1) @ tangents.T
    grid = project_on(form, (centre + offsets).reshape(-1, dim), max_move=span.max())
    grid = grid.reshape(*offsets.shape)
    if dim == 3:
        return grid
    along = z + np.array([-half_length, half_length])
    return np.concatenate([np.repeat(grid[:, None], 2, axis=1),
                           np.broadcast_to(along, (n, 2))[..., None]], axis=-1)
