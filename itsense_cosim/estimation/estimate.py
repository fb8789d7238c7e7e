"""A quadric (3-D) or conic (2-D) estimate and what is read from it.

That is ``Q``, ``p``, principal radii, the shape and its semi-axes.
"""

import numpy as np

from ..errors import ITSenseError, ParameterError
from ..geometry import Quadric
from ..geometry.quadric import QuadricShape, curvature_radii, project_on, quadric_shape
from ._frame import Frame
from ._layout import Layout

__all__ = ["QuadricEstimate", "QuadricShape", "equivalent_radii"]


class QuadricEstimate:
    """The estimated surface ``S(r) = r^T Q r + 2 p^T r - 1 = 0`` (eq. 6).

    Built by :class:`~itsense_cosim.estimation.QuadricEstimator` and
    :func:`~itsense_cosim.estimation.fit_quadric`; internally it holds the parameters in the
    estimation frame (see ``_frame``), which stays valid even when the surface passes
    through the origin of the user's frame.

    Attributes
    ----------
    dim : int
        2 or 3.
    excitation : float
        Smallest over largest eigenvalue of the equilibrated information matrix of the
        data (dimensionless; 0 means some parameter is not determined at all).
    determined : bool
        Whether ``excitation`` reached the estimator's ``min_excitation``.
    n_samples : int
        Number of measurements behind the estimate.
    anchor : numpy.ndarray
        A measured point (the last one) where :meth:`equivalent_radius` looks by default (m).
    """

    def __init__(self, layout: Layout, frame: Frame, theta: np.ndarray, orientation: float,
                 *, excitation: float, determined: bool, n_samples: int, anchor: np.ndarray):
        self._layout, self._frame = layout, frame
        self._q, self._p = layout.unpack(theta)
        self._orientation = 1.0 if orientation >= 0 else -1.0
        self.dim = layout.dim
        self.excitation = float(excitation)
        self.determined = bool(determined)
        self.n_samples = int(n_samples)
        self.anchor = np.array(anchor, dtype=float)

    def homogeneous(self) -> tuple[np.ndarray, np.ndarray, float]:
        """``(A, b, c)`` with ``r^T A r + 2 b^T r + c = 0`` (r in m), positive outside.

        Always finite, unlike :attr:`Q` and :attr:`p`.
        """
        a, b, c = self._frame.homogeneous(self._q, self._p)
        s = self._orientation
        return s * a, s * b, s * c

    def _user_form(self) -> tuple[np.ndarray, np.ndarray, float]:
        a, b, c = self._frame.homogeneous(self._q, self._p)
        c0, scale = self._frame.center, self._frame.scale
        size = abs(c0 @ self._q @ c0) / scale**2 + 2.0 * abs(self._p @ c0) / scale + 1.0
        if abs(c) <= 1e-12 * size:
            raise ITSenseError("the estimated surface passes through the origin of the user's "
                               "frame: Q and p are unbounded there; use homogeneous()")
        return a / -c, b / -c, float(np.sign(-c)) * self._orientation

    @property
    def Q(self) -> np.ndarray:  # noqa: N802 (the paper's symbol)
        """``Q`` of eq. 6 in the user's frame (1/m^2)."""
        return self._user_form()[0]

    @property
    def p(self) -> np.ndarray:
        """``p`` of eq. 6 in the user's frame (1/m)."""
        return self._user_form()[1]

    @property
    def sign(self) -> float:
        """+1 or -1: ``sign * S(r) > 0`` on the outward side, as in geometry's Quadric."""
        return self._user_form()[2]

    def as_surface(self):
        """The estimate as an :class:`itsense_cosim.geometry.Quadric` (3-D only)."""
        if self.dim != 3:
            raise ParameterError("as_surface: only a 3-D estimate is a geometry surface")
        q, p, sign = self._user_form()
        return Quadric(q, p, sign=sign)

    def _internal_point(self, name, point) -> np.ndarray:
        try:
            r = np.asarray(point, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"{name}: expected numbers, got {point!r}") from exc
        if r.shape[-1:] != (self.dim,) or not np.all(np.isfinite(r)):
            raise ParameterError(f"{name}: expected finite points of shape (..., {self.dim}), "
                                 f"got shape {r.shape}")
        return self._frame.to_internal(r)

    def sampson_distance(self, points) -> np.ndarray:
        """First-order distance ``S / |grad S|`` (m) of ``points`` to the surface, + outside."""
        u = self._internal_point("points", points)
        g = u @ self._q + self._p
        s = np.einsum("...i,...i->...", u, g + self._p) - 1.0
        return self._orientation * self._frame.scale * s / (2.0 * np.linalg.norm(g, axis=-1))

    def principal_radii(self, point=None, *, require_determined: bool = True) -> np.ndarray:
        """Principal radii of curvature (m) of the estimated surface near ``point``.

        The point is first moved onto the surface along the gradient. Radii are ordered from
        the most curved direction; positive where the surface bends away from the outward
        normal (a convex object), negative where it is concave, inf along a flat direction.

        Parameters
        ----------
        point : array_like, optional
            A point on or near the surface (m), shape ``(dim,)``; default :attr:`anchor`.
        require_determined : bool, optional
            Refuse an estimate the data do not determine (default). False reads it anyway:
            the directions the data leave undetermined keep the prior's values (the tangent
            plane of the first contact), so some radii may be the prior's, not the data's.

        Returns
        -------
        numpy.ndarray
            One radius in 2-D, two in 3-D.

        Raises
        ------
        ParameterError
            When the data do not determine the estimate (:attr:`determined` is False) and
            ``require_determined`` is True, at a centre of the
            quadric (the gradient vanishes within round-off, so no direction leads to the
            surface), or when the point cannot be projected onto the surface nearby.
        """
        if require_determined and not self.determined:
            raise ParameterError(
                f"estimate: the data do not determine every parameter (excitation "
                f"{self.excitation:.3g}, {self.n_samples} samples); no radii until they do, or "
                "pass require_determined=False")
        u = self._internal_point("point", self.anchor if point is None else point)
        # Newton's step from a centre divides by a gradient of round-off size and flings
        # the point far off, where a false convergence gave flat radii: refuse it here.
        if at_centre(self._q, self._p, u):
            raise ParameterError(_FAILURES[1])
        radii, failure = curvature_radii(self._q, self._p, self._orientation,
                                         self._frame.scale, u)
        if np.any(failure > 0):
            raise ParameterError(_FAILURES[int(np.max(failure))])
        # The frame keeps the data within a few units of its origin: a foot far beyond
        # them is not the surface near the point.
        limit = _MAX_MOVE * (1.0 + np.linalg.norm(u))
        if project_on((self._q, self._p, -1.0), u, max_move=limit) is None:
            raise ParameterError(_FAILURES[2])
        return radii

    def equivalent_radius(self, point=None, *, require_determined: bool = True) -> float:
        """Radius (m) of the circle (2-D) or of the most curved direction (3-D) at ``point``.

        It is the magnitude of the smallest principal radius there, which is the radius of a
        circle, sphere or circular cylinder. Default point: :attr:`anchor`;
        ``require_determined`` as in :meth:`principal_radii`."""
        return float(np.abs(self.principal_radii(point, require_determined=require_determined)[0]))

    def shape(self) -> QuadricShape:
        """Classify the estimate and give its centre, principal axes and semi-axes.

        The centre is in the user's frame (m), the semi-axes in m
        (:func:`~itsense_cosim.geometry.quadric.quadric_shape`)."""
        shape = quadric_shape(self._q, self._p)
        return QuadricShape(shape.kind, self._frame.center + self._frame.scale * shape.center,
                            shape.axes, shape.semi_axes * self._frame.scale)


_CENTRE_TOLERANCE = 1e-12  # |grad S| relative to its terms' size: a centre within round-off
_MAX_MOVE = 1e6  # farthest accepted projection, relative to 1 + |u| (estimation frame units)


def at_centre(q, p, u):
    """Whether the gradient ``q u + p`` of quadrics at points ``u`` (stacks on leading axes)
    vanishes within round-off of its terms, as at a centre of the quadric."""
    g = np.einsum("...ij,...j->...i", q, u) + p
    size = np.einsum("...ij,...j->...i", np.abs(q), np.abs(u)) + np.abs(p)
    return np.linalg.norm(g, axis=-1) <= _CENTRE_TOLERANCE * np.linalg.norm(size, axis=-1)


_FAILURES = {1: "point: the gradient of the estimate vanishes there (a centre of the quadric), "
                "no surface nearby",
             2: "point: too far from the estimated surface to project on it"}


def equivalent_radii(estimates) -> np.ndarray:
    """:meth:`QuadricEstimate.equivalent_radius` of several estimates at their anchors.

    The estimates of one dimension and frame scale are projected and their curvatures taken
    in one stack (their points are independent of each other in it), not one by one.

    Parameters
    ----------
    estimates : sequence of QuadricEstimate
        Any estimates.

    Returns
    -------
    numpy.ndarray
        One radius (m) per estimate; NaN where :meth:`~QuadricEstimate.equivalent_radius`
        raises (the data do not determine the estimate, a centre, a point that does not
        project) or is not finite.
    """
    estimates = list(estimates)
    radii = np.full(len(estimates), np.nan)
    groups = {}
    for k, est in enumerate(estimates):
        if est.determined and np.all(np.isfinite(est.anchor)):
            groups.setdefault((est.dim, est._frame.scale), []).append(k)
    for (_, scale), members in groups.items():
        try:
            radii[members] = _stacked_radii([estimates[k] for k in members], scale)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError):
            # as one by one, where only the estimates that raise have no radius
            radii[members] = [_radius_or_nan(estimates[k]) for k in members]
    return radii


def _stacked_radii(estimates, scale) -> np.ndarray:
    """:func:`equivalent_radii` of determined ``estimates`` with finite anchors whose frames
    have the scale ``scale`` (m), in one stack."""
    q, p = np.array([e._q for e in estimates]), np.array([e._p for e in estimates])
    u = np.array([e._frame.to_internal(e.anchor) for e in estimates])
    ok = np.flatnonzero(~at_centre(q, p, u))
    q, p, u = q[ok], p[ok], u[ok]
    found, failure = curvature_radii(q, p, np.array([estimates[k]._orientation for k in ok]),
                                     scale, u)
    # as principal_radii's limit, each with the norm of its own point
    limit = _MAX_MOVE * (1.0 + np.array([np.linalg.norm(point) for point in u]))
    moved = np.linalg.norm(project_on((q, p, -1.0), u) - u, axis=-1)  # NaN: not projected
    radius = np.where((failure <= 0) & (moved <= limit), np.abs(found[:, 0]), np.nan)
    radii = np.full(len(estimates), np.nan)
    radii[ok] = np.where(np.isfinite(radius), radius, np.nan)
    return radii


def _radius_or_nan(estimate) -> float:
    """:meth:`QuadricEstimate.equivalent_radius` of ``estimate``, NaN where it raises or is
    not finite."""
    try:
        radius = estimate.equivalent_radius()
    except (ITSenseError, ArithmeticError, ValueError, np.linalg.LinAlgError):
        return np.nan
    return radius if np.isfinite(radius) else np.nan
