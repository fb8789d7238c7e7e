"""Stick-slip regimes of the mass-spring benchmark over a stiffness x speed grid.

:func:`stability_map` simulates every point twice (from rest, and from a steady sliding with
the velocity perturbed), which is the truth, and puts the predictions of
:mod:`~itsense_cosim.design.stick_slip_prediction` beside it. :data:`BALANCED_GRID` is the
grid on which the prediction is scored: Table I's friction, k from 1 to 1000 N/m and V from
2 mm/s to 2 m/s, 20 x 20 log-spaced, which holds the three regimes in comparable shares
(about 10 % stick-slip, 45 % bistable and 45 % sliding; so about half the points stick
from rest). The stiffness stops at 1000 N/m because a stuck mass creeps at
``V k / (k + sigma0)`` and the runs call a velocity below a tenth of V a stick: near
``k = sigma0 / 9`` (11 kN/m with Table I) a stuck mass no longer counts as stuck.

The map's 800 runs take a few minutes, so the scored grid is stored in
``design/stick_slip_map.csv`` and regenerated with::

    .venv/bin/python -m itsense_cosim.design.stick_slip_map design/stick_slip_map.csv
"""

import csv
import math
import sys
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from .._checks import finite_array
from ..errors import ParameterError
from ..files import atomic_write
from ..plant.mass_spring import ideal_stick_slip
from .stick_slip import simulate_drag, sliding_poles, sticks_again
from .stick_slip_prediction import (
    REGIMES,
    benchmark_parameters,
    classification_scores,
    first_return,
    predicted_regimes,
    regimes,
    stuck_again,
)

__all__ = ["BALANCED_GRID", "StabilityMap", "stability_map", "read_stability_map"]

BALANCED_GRID = (np.geomspace(1.0, 1e3, 20), np.geomspace(2e-3, 2.0, 20))
"""The scored grid: drive stiffness (N/m) and speed (m/s) axes."""

_MAX_GROWTH_HORIZON = 100.0
"""Longest horizon (s) given to a slowly growing unstable sliding (ten e-foldings)."""


@dataclass(frozen=True)
class StabilityMap:
    """Predicted and simulated stick-slip regimes over a stiffness x speed grid.

    Every array is indexed ``[i_stiffness, i_velocity]``.

    Attributes
    ----------
    stiffness, velocity : numpy.ndarray
        Grid axes (N/m, m/s).
    max_real_pole : numpy.ndarray
        Largest real part (1/s) of the sliding poles.
    restick : numpy.ndarray of bool
        The analytic first-slip test, :func:`~itsense_cosim.design.stick_slip.sticks_again`.
    first_return_speed : numpy.ndarray
        Lowest velocity (m/s) of the first slip from rest,
        :func:`~itsense_cosim.design.stick_slip_prediction.first_return`.
    creep : numpy.ndarray
        Speed (m/s) of a stuck mass.
    from_rest : numpy.ndarray of bool
        Simulated from rest, the mass sticks in the last half of the run.
    near_sliding : numpy.ndarray of bool
        The same from steady sliding with the velocity perturbed.
    """

    stiffness: np.ndarray
    velocity: np.ndarray
    max_real_pole: np.ndarray
    restick: np.ndarray
    first_return_speed: np.ndarray
    creep: np.ndarray
    from_rest: np.ndarray
    near_sliding: np.ndarray

    @property
    def linear_unstable(self) -> np.ndarray:
        """Steady sliding is linearly unstable (the local test)."""
        return self.max_real_pole > 0

    @property
    def truth(self) -> np.ndarray:
        """Simulated regime codes (:data:`~itsense_cosim.design.stick_slip_prediction.REGIMES`)."""
        return regimes(self.from_rest, self.near_sliding)

    @property
    def predicted(self) -> np.ndarray:
        """Regime codes predicted by the local test and the first-return map."""
        restuck = stuck_again(self.first_return_speed, self.creep)
        return predicted_regimes(self.linear_unstable, restuck)

    @property
    def predicted_analytic(self) -> np.ndarray:
        """Regime codes predicted by the local test and the analytic first-slip test."""
        return predicted_regimes(self.linear_unstable, self.restick)

    @property
    def bistable(self) -> np.ndarray:
        """The runs from rest and from perturbed sliding end in different regimes."""
        return self.truth == 1

    def scores(self, predicted=None):
        """:func:`~itsense_cosim.design.stick_slip_prediction.classification_scores`.

        Parameters
        ----------
        predicted : array_like of int, optional
            Regime codes to score; :attr:`predicted` if None.
        """
        return classification_scores(self.truth,
                                     self.predicted if predicted is None else predicted)

    def to_csv(self, path) -> None:
        """Write one row per grid point to ``path`` (through a temporary file, renamed)."""
        path = Path(path)
        k, v = np.meshgrid(self.stiffness, self.velocity, indexing="ij")
        columns = {"stiffness": k, "velocity": v,
                   **{f.name: getattr(self, f.name) for f in fields(self)[2:]}}

        def write(tmp):
            with open(tmp, "w", newline="") as out:
                out.write(f"# {__doc__.splitlines()[0]}\n# regenerate: .venv/bin/python -m "
                          f"itsense_cosim.design.stick_slip_map {path}\n")
                writer = csv.writer(out)
                writer.writerow(columns)
                for row in zip(*(np.ravel(c) for c in columns.values()), strict=True):
                    writer.writerow([int(x) if isinstance(x, np.bool_) else repr(float(x))
                                     for x in row])

        atomic_write(path, write)

    def plot(self, axes=None):
        """Draw the simulated and the predicted regimes side by side; returns the axes.

        Parameters
        ----------
        axes : sequence of two matplotlib Axes, optional
            Created in a new figure if None.
        """
        import matplotlib.pyplot as plt
        from matplotlib.colors import BoundaryNorm, ListedColormap
        from matplotlib.patches import Patch

        if axes is None:
            _, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
        colours = ["#9ecae1", "#fdae6b", "#d94801"]
        cmap, norm = ListedColormap(colours), BoundaryNorm([-0.5, 0.5, 1.5, 2.5], 3)
        for ax, codes, title in zip(axes, (self.truth, self.predicted),
                                    ("simulated", "predicted (linear + first return)"),
                                    strict=True):
            ax.pcolormesh(self.velocity, self.stiffness, codes, cmap=cmap, norm=norm,
                          shading="nearest")
            ax.set(xscale="log", yscale="log", xlabel="drive speed V (m/s)", title=title)
        k, v = np.meshgrid(self.stiffness, self.velocity, indexing="ij")
        wrong = self.truth != self.predicted
        axes[1].plot(v[wrong], k[wrong], "kx", ms=5)
        axes[0].set_ylabel("drive stiffness k (N/m)")
        handles = [Patch(color=c, label=r) for c, r in zip(colours, REGIMES, strict=True)]
        axes[1].legend(handles=handles + axes[1].lines[:1], labels=[*REGIMES, "mispredicted"],
                       loc="upper right", fontsize=8)
        return axes


def read_stability_map(path) -> StabilityMap:
    """Read a map written by :meth:`StabilityMap.to_csv`.

    Parameters
    ----------
    path : str or pathlib.Path
        The CSV file.
    """
    with open(path, newline="") as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    names = [f.name for f in fields(StabilityMap)]
    if not rows or set(rows[0]) != set(names):
        raise ParameterError(f"{path}: expected a stability map with columns {names}")
    k = np.unique([float(r["stiffness"]) for r in rows])
    v = np.unique([float(r["velocity"]) for r in rows])
    if len(rows) != k.size * v.size:
        raise ParameterError(f"{path}: expected {k.size} x {v.size} rows, got {len(rows)}")

    def column(name, kind):
        return np.array([kind(float(r[name])) for r in rows]).reshape(k.size, v.size)

    kinds = {"restick": bool, "from_rest": bool, "near_sliding": bool}
    return StabilityMap(k, v, *(column(n, kinds.get(n, float)) for n in names[2:]))


def _truth(k, v, coeffs, mass, cycles, min_horizon, perturbation, growth, run):
    """Whether the runs from rest and from a perturbed steady sliding stick."""
    period = ideal_stick_slip(mass, k, v, coeffs.mu_s, coeffs.mu_c)["period"]
    # a slowly growing oscillation needs time to reach sticking
    grow = 10.0 / growth if growth > 0 else 0.0
    horizon = max(cycles * period, min_horizon, min(grow, _MAX_GROWTH_HORIZON))
    rest = simulate_drag(k, v, horizon, **run).sticks
    g = coeffs.mu_c + (coeffs.mu_s - coeffs.mu_c) * math.exp(-((v / coeffs.v_s) ** 2))
    sliding = [(g + coeffs.sigma2 * v) / k, (1 + perturbation) * v, g / coeffs.sigma0]
    return rest, simulate_drag(k, v, horizon, x0=sliding, **run).sticks


def stability_map(stiffness, velocity, *, cycles: float = 4.0, min_horizon: float = 20.0,
                  perturbation: float = 0.05, model: str = "lugre", n_samples: int = 4001,
                  **overrides) -> StabilityMap:
    """Simulate and predict the stick-slip regime over a grid.

    Parameters
    ----------
    stiffness, velocity : array_like
        Drive stiffness (N/m, > 0) and speed (m/s, > 0) axes.
    cycles : float
        Horizon in ideal stick-slip periods (:func:`~itsense_cosim.plant.ideal_stick_slip`).
    min_horizon : float
        Shortest horizon (s): long enough for a stable run's transient to die out (the
        viscous time constant ``m / sigma2`` is 2.5 s with Table I).
    perturbation : float
        Relative velocity perturbation of the run started at steady sliding.
    model : {"lugre", "elastoplastic"}
        The friction model of the mass-spring benchmark.
    n_samples : int
        Output samples per simulated run.
    **overrides
        Other benchmark parameters (mass, friction_*).

    Returns
    -------
    StabilityMap
    """
    ks = finite_array("stiffness", stiffness, (None,))
    vs = finite_array("velocity", velocity, (None,))
    if np.any(ks <= 0) or np.any(vs <= 0):
        raise ParameterError("stiffness, velocity: expected positive grid values")
    mass, c = benchmark_parameters(model, **overrides)
    run = {"model": model, "n_samples": n_samples, **overrides}
    out = {name: np.empty((ks.size, vs.size)) for name in
           ("max_real_pole", "restick", "first_return_speed", "creep", "from_rest",
            "near_sliding")}
    for i, k in enumerate(ks):
        for j, v in enumerate(vs):
            growth = sliding_poles(mass, k, v, c).real.max()
            ret = first_return(k, v, **run)
            out["max_real_pole"][i, j], out["first_return_speed"][i, j] = growth, ret.min_speed
            out["creep"][i, j], out["restick"][i, j] = ret.creep, sticks_again(mass, k, v, c)
            out["from_rest"][i, j], out["near_sliding"][i, j] = _truth(
                k, v, c, mass, cycles, min_horizon, perturbation, growth, run)
    for name in ("restick", "from_rest", "near_sliding"):
        out[name] = out[name].astype(bool)
    return StabilityMap(ks, vs, **out)


def main(argv=None) -> int:
    """Compute :data:`BALANCED_GRID`'s map and write it to the CSV path given (one argument)."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m itsense_cosim.design.stick_slip_map OUT.csv", file=sys.stderr)
        return 2
    sm = stability_map(*BALANCED_GRID)
    sm.to_csv(args[0])
    s = sm.scores()
    print(f"{args[0]}: {sm.truth.size} points, balanced accuracy {s.balanced_accuracy:.3f}, "
          f"kappa {s.kappa:.3f}, accuracy {s.accuracy:.3f} (baseline {s.baseline_accuracy:.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
