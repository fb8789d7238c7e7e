"""The checks of a batch of measurements and the statuses they give."""

import enum

import numpy as np

from ..errors import ParameterError
from .contacts import Batch
from .front_end import checked_contacts

__all__ = ["UpdateStatus", "check_batch", "code", "statuses"]


class UpdateStatus(enum.Enum):
    """What :meth:`QuadricEstimator.update` did with a measurement."""

    OK = "ok"
    """Used; the data up to it have determined every parameter: the estimator's
    ``excitation`` reached ``min_excitation`` with it or before. (The excitation, a ratio
    of eigenvalues, can dip below the threshold again as data come in; ``determined``
    tells the current state.)"""
    UNDERDETERMINED = "underdetermined"
    """Used, but the data do not determine every parameter yet (too few, clustered or
    collinear points): the excitation has not reached ``min_excitation``; undetermined
    directions keep their previous value."""
    NOT_FINITE = "not_finite"
    """Ignored: NaN or inf in the point or normal."""
    BAD_SHAPE = "bad_shape"
    """Ignored: point or normal not of shape ``(dim,)``."""
    ZERO_NORMAL = "zero_normal"
    """Ignored: the normal has no direction."""
    REPEATED = "repeated"
    """Ignored: closer than ``min_spacing`` to the previous accepted point."""

    @property
    def accepted(self) -> bool:
        """Whether the measurement entered the estimate."""
        return self in (UpdateStatus.OK, UpdateStatus.UNDERDETERMINED)


# A batch's statuses are integer codes until they are returned: a list of enum members per
# contact would cost more than the contacts' rows.
_STATUSES = tuple(UpdateStatus)
_CODE = {status: index for index, status in enumerate(_STATUSES)}
_STATUS_OF = np.array(_STATUSES, dtype=object)


def code(status: UpdateStatus) -> int:
    """The integer code of ``status`` in the arrays of :func:`check_batch`."""
    return _CODE[status]


def _checked(dim, points, normals):
    """``(points, unit normals, tangent bases, status codes)`` of a batch: shapes
    ``(N, dim)`` twice, ``(N, dim * (dim - 1))`` and ``(N,)`` (all None when the arrays are
    not numbers of shape ``(N, dim)``), by the front end's checks
    (:func:`~.front_end.contact_check`); the ones not ``OK`` are not used, the others are
    candidates for the spacing rule."""
    try:
        c = np.array(points, dtype=float, ndmin=2)
        n = np.array(normals, dtype=float, ndmin=2)
    except (TypeError, ValueError):
        return None, None, None, None
    if c.ndim != 2 or c.shape[1] != dim or n.shape != c.shape:
        return None, None, None, None
    c, units, bases, finite, directed = checked_contacts(c, n)
    codes = np.full(len(c), _CODE[UpdateStatus.OK])
    codes[~directed] = _CODE[UpdateStatus.ZERO_NORMAL]
    codes[~finite] = _CODE[UpdateStatus.NOT_FINITE]
    return c, units, bases, codes


def check_batch(dim: int, points, normals, record_at=(),
                checked=None) -> tuple[np.ndarray, np.ndarray, Batch]:
    """Check a batch of measurements and keep its candidates.

    Parameters
    ----------
    dim : int
        2 or 3.
    points, normals : array_like
        Shapes ``(N, dim)``: contact points (m) and outward normals.
    record_at : sequence of int
        Ascending positions from 0 to ``N`` after which the estimate is recorded.
    checked : tuple of numpy.ndarray, optional
        The unit normals and tangent bases of the measurements as the checks make them
        (:meth:`~.front_end.FrontEnd.feed_checked`), when every one passed them: the
        batch is then not checked again.

    Returns
    -------
    codes : numpy.ndarray of int
        Per measurement, the code of its status so far (:func:`code`): ``OK`` or why it is
        not used.
    use : numpy.ndarray of int
        Where ``codes`` are ``OK``: the candidates for the spacing rule.
    batch : Batch
        The candidates, their unit normals and the cuts among them.

    Raises
    ------
    ParameterError
        When the arrays are not numbers of shape ``(N, dim)`` or ``record_at`` is not
        ascending within the batch.
    """
    if checked is None:
        c, n, bases, codes = _checked(dim, points, normals)
    else:
        (n, bases), c = checked, np.asarray(points, dtype=float)
        codes = np.full(len(c), _CODE[UpdateStatus.OK])
    if codes is None:
        raise ParameterError(f"points, normals: expected two arrays of shape (N, {dim}), "
                             f"got {np.shape(points)} and {np.shape(normals)}")
    cuts = np.asarray(record_at, dtype=int).ravel().tolist()
    if cuts and (cuts[0] < 0 or cuts[-1] > len(codes) or cuts != sorted(cuts)):
        raise ParameterError(f"record_at: expected ascending positions from 0 to "
                             f"{len(codes)}, got {cuts}")
    use = np.flatnonzero(codes == _CODE[UpdateStatus.OK])
    batch = (Batch(c, n, bases, cuts) if len(use) == len(codes)
             else Batch(c[use], n[use], bases[use], np.searchsorted(use, cuts).tolist()))
    return codes, use, batch


def statuses(codes: np.ndarray, counts: dict) -> list:
    """The statuses of status ``codes``, each also counted in ``counts`` (by status)."""
    met = np.bincount(codes, minlength=len(_STATUSES)).tolist()
    for index, count in enumerate(met):
        if count:
            counts[_STATUSES[index]] += count
    if not len(codes):
        return []
    # A batch of one status, as a rule, is a list of it.
    first = int(codes[0])
    if met[first] == len(codes):
        return [_STATUSES[first]] * len(codes)
    return _STATUS_OF[codes].tolist()
