"""Tolerances for comparing two numeric paths, measured from the problem's conditioning.

Two ways of computing one quantity differ by round-off amplified by the conditioning of what
they compute, and so does one way on a machine whose BLAS kernels round differently. A fixed
tolerance at round-off level (say 1e-9 relative) holds on the machine it was tried on and
fails on another wherever the computation is ill-conditioned. Here the tolerance is measured
instead: each path is rerun on its inputs perturbed by a few ulps (relative ``1e-15``), and
the spread this causes in its result, times a margin, is how far any machine's rounding can
move it. The comparison must then hold on the perturbed inputs too, which is what another
machine's rounding does to it.

The perturbation of a float is a function of its bits, so equal inputs stay equal: a point
that a test repeats on purpose stays repeated.
"""

import numpy as np

__all__ = ["perturb", "spread", "assert_paths_agree", "ULPS"]

ULPS = 1e-15
"""Relative size of the input perturbation: a few ulps of a double (eps = 2.2e-16)."""

_MIX = (0xBF58476D1CE4E5B9, 0x94D049BB133111EB)


def _unit_hash(x: np.ndarray, seed: int) -> np.ndarray:
    """A number of magnitude in [0.5, 1) for each float of ``x``, from its bits and ``seed``
    (splitmix64): large enough that ``rel`` of ``1e-15`` always moves the float."""
    with np.errstate(over="ignore"):
        h = x.view(np.uint64) + np.uint64((0x9E3779B97F4A7C15 * (seed + 1)) % 2**64)
        h = (h ^ (h >> np.uint64(30))) * np.uint64(_MIX[0])
        h = (h ^ (h >> np.uint64(27))) * np.uint64(_MIX[1])
        h = h ^ (h >> np.uint64(31))
    sign = np.where(h & np.uint64(1), 1.0, -1.0)
    return sign * (0.5 + (h >> np.uint64(12)).astype(float) * 2.0**-53)


def perturb(value, seed: int, rel: float = ULPS):
    """``value`` with every float moved by up to ``rel`` relative (a function of the float).

    Arrays and Python floats of ``value`` are perturbed, inside tuples, lists and dicts too;
    integers, booleans, strings and other objects are returned as they are.
    """
    if isinstance(value, dict):
        return {k: perturb(v, seed, rel) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(perturb(v, seed, rel) for v in value)
    if isinstance(value, float):
        return float(perturb(np.array([value]), seed, rel)[0])
    if isinstance(value, np.ndarray) and value.dtype == np.float64:
        x = np.ascontiguousarray(value)
        return x + x * (rel * _unit_hash(x, seed))
    return value


def _flat(result) -> dict:
    """The arrays of a path's result by name: a dict, a tuple of arrays or one array."""
    if isinstance(result, dict):
        return {k: np.asarray(v, dtype=float) for k, v in result.items()}
    if isinstance(result, tuple | list):
        return {str(i): np.asarray(v, dtype=float) for i, v in enumerate(result)}
    return {"result": np.asarray(result, dtype=float)}


def _gap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``|a - b|``, entry by entry: 0 where both are equal or both NaN (the same "no value",
    as a result that is NaN where it is undefined gives), inf where only one is NaN."""
    with np.errstate(invalid="ignore"):
        gap = np.abs(a - b)
    gap = np.where(np.isnan(gap), np.inf, gap)
    return np.where((a == b) | (np.isnan(a) & np.isnan(b)), 0.0, gap)


def spread(compute, inputs: tuple, trials: int = 3, rel: float = ULPS) -> dict:
    """The largest change of ``compute(*inputs)``, entry by entry, over ``trials`` reruns on
    inputs perturbed by ``rel``: how far rounding alone can move each entry (inf where it
    turns an entry NaN or back)."""
    base = _flat(compute(*inputs))
    worst = {k: np.zeros_like(v) for k, v in base.items()}
    for seed in range(trials):
        moved = _flat(compute(*perturb(inputs, seed, rel)))
        for k, v in base.items():
            worst[k] = np.maximum(worst[k], _gap(moved[k], v))
    return worst


def assert_paths_agree(first, second, inputs: tuple, *, margin: float = 10.0,
                       floor: float = 1e-12, trials: int = 3, rel: float = ULPS) -> dict:
    """Assert that two paths agree within a tolerance measured from their conditioning.

    Parameters
    ----------
    first, second : callable
        The two paths: each takes ``*inputs`` and returns an array, a tuple of arrays or a
        dict of arrays, with the same layout.
    inputs : tuple
        Their arguments; floats in them are perturbed by :func:`perturb`.
    margin : float
        The tolerance of each entry is ``margin`` times the larger spread of the two paths
        under perturbed inputs (:func:`spread`) ...
    floor : float
        ... and at least ``floor`` times the largest finite magnitude of that result
        (round-off of a well-conditioned result).
    trials, rel : int, float
        Number and relative size of the perturbations.

    Returns
    -------
    dict
        The tolerance of each result, by name, so that a test can say how large it was.

    The comparison is made on the inputs and again on each perturbed set, so a tolerance
    below the conditioning fails here, as it would on a machine that rounds differently.
    Entries that are NaN in both paths agree; NaN in one path only does not.
    """
    tol = {k: np.maximum(margin * np.maximum(a, b),
                         floor * np.abs(v[np.isfinite(v)]).max(initial=0.0))
           for (k, a), b, v in zip(spread(first, inputs, trials, rel).items(),
                                   spread(second, inputs, trials, rel).values(),
                                   _flat(second(*inputs)).values(), strict=True)}
    for seed in (None, *range(trials)):
        args = inputs if seed is None else perturb(inputs, seed + trials, rel)
        ours, theirs = _flat(first(*args)), _flat(second(*args))
        for k, want in theirs.items():
            np.testing.assert_array_less(_gap(ours[k], want), tol[k] * (1 + 1e-12) + 1e-300,
                                         err_msg=f"{k}: the paths differ beyond "
                                         f"{margin} x their spread under {rel:g} perturbations")
    return tol
