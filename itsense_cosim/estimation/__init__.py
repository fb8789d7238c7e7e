"""Surface reconstruction from contact points and normals (the paper's section 3).

A quadric ``r^T Q r + 2 p^T r = 1`` (eq. 6) in 3-D, or a conic in the plane of a planar
exploration, estimated online (:class:`QuadricEstimator`: the paper's eqs. 10-15, the
corrected gradient form, recursive and batch least squares, and least squares compensated for
the bias the noise of points and normals causes) or in one batch (:func:`fit_quadric`,
including a fit with errors in both points and normals; :func:`fit_quadrics` for several
methods at once). Estimates give ``Q``, ``p``, principal radii, a classification and an
equivalent radius.
"""

from .batch import FIT_METHODS, fit_quadric, fit_quadrics
from .estimate import QuadricEstimate, QuadricShape, equivalent_radii
from .online import (
    METHODS,
    QuadricEstimator,
    UpdateStatus,
    recorded_radii_together,
    update_together,
)
from .steps import projection_step, rls_step

__all__ = ["QuadricEstimator", "UpdateStatus", "METHODS", "fit_quadric", "fit_quadrics",
           "FIT_METHODS", "QuadricEstimate", "QuadricShape", "projection_step", "rls_step",
           "equivalent_radii", "recorded_radii_together", "update_together"]
