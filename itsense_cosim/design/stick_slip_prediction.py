"""The stick-slip regime of the mass-spring benchmark: its prediction and how to score it.

Three regimes. A drag point ``(k, V)`` slides steadily from rest and from a perturbed
sliding (``"sliding"``), sticks and slips from both (``"stick-slip"``), or ends in
different regimes from the two starts (``"bistable"``, in practice: a cycle from rest while
steady sliding is stable).

The prediction puts two tests together. The local one, the sign of the sliding poles of
:func:`~itsense_cosim.design.stick_slip.sliding_poles`, decides what a perturbed sliding
does. The global one decides the run from rest, as a first-return (Poincare) map: take as
section the stuck states, where the bristles hold the mass and it creeps at
``V k / (k + fn sigma0)`` (the drive spring and the bristles in series). A stuck mass is
loaded until it breaks away; whatever happened before, the stick has reset the velocity,
so every slip that starts from the section is the same slip. If the first slip from rest
slows down to the creep speed, the mass is stuck again and the slip repeats for ever: a
stick-slip cycle. If it does not, it never returns to the section, and with stable sliding
the oscillation decays. :func:`first_return` integrates that one slip of the full model,
a run about one spring period long past breakaway, where deciding by simulation takes two
runs of at least four stick-slip periods. The analytic first-slip test,
:func:`~itsense_cosim.design.stick_slip.sticks_again` (Coulomb friction, viscous damping,
no bristles), answers without integrating and errs where the bristles matter: at stiff
springs, above about 300 N/m with Table I.

Scores. On a map whose regimes are unbalanced the fraction of points predicted right says
little: always answering the most frequent regime scores that regime's share.
:func:`classification_scores` therefore also reports the balanced accuracy (the mean, over
the regimes present, of the fraction of each predicted right; ``1 / n`` for any constant
answer) and Cohen's kappa (agreement beyond what the two answers' frequencies give by
chance; 0 for a constant answer, 1 for a perfect one; Cohen, Educ. Psychol. Meas. 20(1),
1960).
"""

import functools
import math
from dataclasses import dataclass

import numpy as np

from .._checks import finite_array
from ..errors import ParameterError
from ..plant.friction import FrictionCoefficients
from ..plant.mass_spring import mass_spring_lugre
from .stick_slip import simulate_drag

__all__ = ["REGIMES", "benchmark_parameters", "presliding_creep", "FirstReturn", "first_return",
           "stuck_again", "regimes", "predicted_regimes", "Scores", "classification_scores"]

REGIMES = ("sliding", "bistable", "stick-slip")
"""Names of the regime codes 0, 1 and 2 of :func:`regimes`."""

_LOADED = 0.9
"""The first run stops when the spring force reaches this fraction of the stiction force:
the mass is still stuck, and the second, finely sampled run holds the breakaway."""

_SLIP_PERIODS = 2.0
"""Spring periods ``2 pi sqrt(m / k)`` given to the slip after the stiction force."""

_benchmark = functools.lru_cache(maxsize=2)(mass_spring_lugre)


def benchmark_parameters(model: str = "lugre", **overrides) -> tuple:
    """The benchmark's mass (kg) and friction (per newton), Table I with ``overrides``.

    Parameters
    ----------
    model : {"lugre", "elastoplastic"}
        The friction model of the mass-spring benchmark.
    **overrides
        Benchmark parameters (mass, friction_*).

    Returns
    -------
    tuple of (float, FrictionCoefficients)
    """
    bench = _benchmark(model)
    pd = bench.parameters.as_dict(bench.param_vector(**overrides))
    return pd["mass"], FrictionCoefficients(*(pd[f"friction_{f}"]
                                              for f in FrictionCoefficients._fields))


def presliding_creep(stiffness: float, velocity: float, coeffs: FrictionCoefficients,
                     normal_force: float = 1.0) -> float:
    """Speed (m/s) of a stuck mass, ``V k / (k + fn sigma0)``: the spring and bristles in series.

    Parameters
    ----------
    stiffness : float
        Drive spring (N/m).
    velocity : float
        Drive speed V (m/s).
    coeffs : FrictionCoefficients
        Friction per unit normal force.
    normal_force : float
        Normal force (N); 1 for the benchmark, whose coefficients are forces.
    """
    return velocity * stiffness / (stiffness + normal_force * coeffs.sigma0)


@dataclass(frozen=True)
class FirstReturn:
    """The first slip from rest of a drag, as :func:`first_return` integrated it.

    Attributes
    ----------
    min_speed : float
        Lowest velocity (m/s) after the velocity first exceeded ``V / 2``; nan if it never
        did within the horizon (an overdamped slip, which does not stick again).
    creep : float
        Speed (m/s) of the stuck mass, :func:`presliding_creep`.
    """

    min_speed: float
    creep: float

    @property
    def sticks(self) -> bool:
        """The slip slowed down to the creep speed: the mass is stuck again (a cycle)."""
        return bool(stuck_again(self.min_speed, self.creep))


def stuck_again(min_speed, creep) -> np.ndarray:
    """Whether slips whose lowest speed is ``min_speed`` end in a stick at ``creep`` (m/s).

    A nan ``min_speed`` (no slip got going) is not a stick.
    """
    return np.asarray(min_speed) <= np.asarray(creep)


def first_return(stiffness: float, velocity: float, *, model: str = "lugre",
                 n_samples: int = 2001, **overrides) -> FirstReturn:
    """Integrate the benchmark from rest through its first slip (see the module docstring).

    Parameters
    ----------
    stiffness : float
        Drive spring (N/m), > 0.
    velocity : float
        Drive speed V (m/s), > 0.
    model : {"lugre", "elastoplastic"}
        The friction model of the mass-spring benchmark.
    n_samples : int
        Output samples of each of the two runs (loading, then the slip).
    **overrides
        Other benchmark parameters (mass, friction_*).

    Returns
    -------
    FirstReturn
    """
    k = float(finite_array("stiffness", stiffness, ()))
    v = float(finite_array("velocity", velocity, ()))
    if k <= 0 or v <= 0:
        raise ParameterError(f"stiffness, velocity: expected values > 0, got {k!r}, {v!r}")
    mass, c = benchmark_parameters(model, **overrides)
    t_break = c.mu_s / (k * v)  # the spring reaches the stiction force
    period = 2 * math.pi * math.sqrt(mass / k)
    run = {"model": model, "n_samples": n_samples, **overrides}
    loading = simulate_drag(k, v, _LOADED * t_break, **run)
    slip = simulate_drag(k, v, (1 - _LOADED) * t_break + _SLIP_PERIODS * period,
                         x0=loading.x[-1], **run)
    speed = np.concatenate([loading.x[:, 1], slip.x[1:, 1]])
    fast = np.flatnonzero(speed > 0.5 * v)
    low = float(speed[fast[0]:].min()) if fast.size else math.nan
    return FirstReturn(low, presliding_creep(k, v, c))


def regimes(from_rest, near_sliding) -> np.ndarray:
    """Regime codes (indices into :data:`REGIMES`) of simulated runs.

    Parameters
    ----------
    from_rest, near_sliding : array_like of bool
        The run from rest, and the run from a perturbed steady sliding, sticks.

    Returns
    -------
    numpy.ndarray of int
        0 where neither sticks, 2 where both do, 1 (bistable) where they differ.
    """
    rest = np.asarray(from_rest, dtype=bool)
    near = np.asarray(near_sliding, dtype=bool)
    return np.where(rest & near, 2, np.where(rest != near, 1, 0))


def predicted_regimes(linear_unstable, first_slip_sticks) -> np.ndarray:
    """Regime codes predicted from the local and the global test.

    Parameters
    ----------
    linear_unstable : array_like of bool
        Steady sliding is linearly unstable: both runs stick (2).
    first_slip_sticks : array_like of bool
        The first slip from rest ends in a stick: with stable sliding, bistable (1).

    Returns
    -------
    numpy.ndarray of int
    """
    unstable = np.asarray(linear_unstable, dtype=bool)
    return np.where(unstable, 2, np.where(np.asarray(first_slip_sticks, dtype=bool), 1, 0))


@dataclass(frozen=True)
class Scores:
    """How well predicted labels match true ones.

    Attributes
    ----------
    accuracy : float
        Fraction of points predicted right.
    balanced_accuracy : float
        Mean over the true classes present of the fraction of each predicted right.
    kappa : float
        Cohen's kappa: ``(p_o - p_e) / (1 - p_e)``, ``p_o`` the accuracy and ``p_e`` the
        agreement expected by chance from the two label frequencies.
    baseline_accuracy : float
        Accuracy of always answering the most frequent true class (whose balanced
        accuracy is ``1 / classes present`` and kappa 0).
    """

    accuracy: float
    balanced_accuracy: float
    kappa: float
    baseline_accuracy: float


def classification_scores(truth, predicted) -> Scores:
    """Accuracy, balanced accuracy and Cohen's kappa of ``predicted`` against ``truth``.

    Parameters
    ----------
    truth, predicted : array_like of int or bool
        Labels of the same shape.

    Returns
    -------
    Scores
    """
    t = np.ravel(np.asarray(truth, dtype=int))
    p = np.ravel(np.asarray(predicted, dtype=int))
    if t.shape != p.shape or t.size == 0:
        raise ParameterError(f"truth, predicted: expected two non-empty label arrays of one "
                             f"shape, got {np.shape(truth)} and {np.shape(predicted)}")
    classes = np.union1d(t, p)
    present = np.unique(t)
    observed = float(np.mean(t == p))
    chance = float(sum(np.mean(t == c) * np.mean(p == c) for c in classes))
    kappa = 1.0 if chance == 1.0 else (observed - chance) / (1.0 - chance)
    recall = [np.mean(p[t == c] == c) for c in present]
    baseline = max(np.mean(t == c) for c in present)
    return Scores(observed, float(np.mean(recall)), float(kappa), float(baseline))
