"""The online estimation methods, one table each: what a method steps, when, how it is read.

Every method sums the rows of each measurement (the point row of eq. 7 and the tangent rows
``t_j . J(c) theta = 0``) into the normal equations, which give
:attr:`~itsense_cosim.estimation.QuadricEstimator.excitation` and
:meth:`~itsense_cosim.estimation.QuadricEstimator.fit`. Rows are weighted by the expected
noise: the point row's residual is about ``2 |Q c + p| d / scale`` for a distance error
``d``, a tangent row's ``|Q c + p| alpha`` for a normal error ``alpha``, so the weights are
``(scale / (2 point_noise))^2`` and ``1 / normal_noise^2`` (the common factor ``|Q c + p|``
is constant on a circle or sphere). A method that steps its parameters does so contact
after contact on top of these sums (:func:`~itsense_cosim.estimation.contacts.contact_step`).
"""

from dataclasses import dataclass

__all__ = ["Method", "METHOD_TABLE", "METHODS"]


@dataclass(frozen=True)
class Method:
    """How one online method keeps and reads its estimate.

    Attributes
    ----------
    name : str
        The ``method`` argument of :class:`~itsense_cosim.estimation.QuadricEstimator`.
    description : str
        What the method does.
    step : str or None
        The per-contact step (:func:`~itsense_cosim.estimation.steps.step_function`):
        ``"projection"`` or ``"rls"``; None when the estimate is solved from the sums.
    with_k : bool
        The stepped parameters end with eq. 9's gradient magnitude ``k``, the rows are
        ``W`` of eq. 9 and the gain is 2 (eq. 15); else the rows are the point and tangent
        rows and the gain option is an estimator attribute.
    covariance : bool
        The step carries a covariance (column-major, after the parameters) and starts
        from the batch solution once the data determine every parameter; the sums'
        solution is the estimate until then.
    compensated : bool
        The noise sums of :class:`~._bias.NoiseTerms` are kept and the estimate is the
        bias-compensated solution.
    options : tuple of str
        Estimator attributes passed to the step after its targets, in order.
    """

    name: str
    description: str
    step: str | None = None
    with_k: bool = False
    covariance: bool = False
    compensated: bool = False
    options: tuple[str, ...] = ()

    def stepped_size(self, n_params: int) -> int:
        """Entries of the step's state after the running sums, for ``n_params`` parameters.

        They are the stepped parameters and the covariance; 0 for a method that steps
        nothing.
        """
        if self.step is None:
            return 0
        return n_params + self.with_k + (n_params * n_params if self.covariance else 0)


METHOD_TABLE = {method.name: method for method in (
    Method("paper",
           "Eqs. 10-15 as written: parameters ``(theta, k)``, rows ``W`` of eq. 9 (point row "
           "and ``J(c) theta + k n = 0``), gain ``c = 2 / trace(W W^T)``. ``k`` stands for "
           "the gradient magnitude and is taken constant, which holds on circles, spheres "
           "and circular cylinders only; on an ellipse or ellipsoid no ``(theta, k)`` "
           "satisfies all rows and the estimate settles on a wrong surface. Used one row at "
           "a time the gain is a reflection and the error never shrinks (see "
           ":func:`~itsense_cosim.estimation.steps.projection_step`).",
           step="projection", with_k=True, options=("reflection",)),
    Method("gradient",
           "The corrected form: ``k`` is eliminated with the tangent rows "
           "``t_j . J(c) theta = 0`` (``n x (Q c + p) = 0``), the gain is "
           "``mu / trace(W W^T)``. One measurement per step.",
           step="projection", options=("mu",)),
    Method("rls",
           "Recursive least squares on the same rows with a forgetting factor, started from "
           "the batch solution once the data determine every parameter.",
           step="rls", covariance=True, options=("forgetting", "max_trace")),
    Method("lsq",
           "Least squares on the same rows, solved on demand from the accumulated normal "
           "equations (``O(n^2)`` per update), guarded against ill-conditioning."),
    Method("bias_compensated",
           "``\"lsq\"`` with the expected contribution of the noise removed from the normal "
           "equations. The rows are quadratic in the measured point and use the measured "
           "normal, so the noise adds a systematic term to the sums, and ``\"lsq\"`` "
           "converges to a wrong surface whatever the number of contacts. This method "
           "subtracts that term, to second order in the noise, at the level the residuals "
           "show (see ``_bias``): consistent, with the rows, weights and guard of ``\"lsq\"`` "
           "and two more running sums. "
           ":attr:`~itsense_cosim.estimation.QuadricEstimator.noise_scale` is the estimated "
           "level.",
           compensated=True),
)}
"""The online methods by name."""

METHODS = tuple(METHOD_TABLE)
"""The names of the online methods."""
