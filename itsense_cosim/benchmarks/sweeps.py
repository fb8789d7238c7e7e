"""Sweep throughput: points per second of 10 s stick-slip runs on one and on two workers.

A random design over the stick-slip map's keys (link stiffness, exploration speed, static
friction, compensation on or off) runs through :func:`~itsense_cosim.sweep.run_sweep` with
the local process pool, first with one worker, then with every core. Reported: wall time,
points per second, the time 10,000 such points would take on this machine and the parallel
efficiency ``T1 / (workers T_workers)``.

Each worker process starts once (about a second: imports, the loop's build and the compiled
library from the cache), which a long sweep pays once, so the 10,000 points are
extrapolated from the sweep's steady part. The points are rounded up to whole rounds of
full batches (every worker a batch of :data:`~itsense_cosim.compiled.lanes.LANES` points
per round, which a batch costs however few of its lanes it uses) and at least three
rounds. The rate once the workers run (``marginal_points_per_s``) is that of the points
finished after the first round, from the rows' ``finished_at``; the start (``start_s``) is
what the sweep took beyond that rate. One sweep gives both: two sweeps of different sizes
would each pay a start whose spread (the pool's processes, the cache's files) is as large
as the difference of their times.
"""

import math
import os
import tempfile
import time

import numpy as np

from ..compiled.lanes import LANES

__all__ = ["DESIGN", "throughput", "whole_rounds"]

DESIGN = {
    "scenario": "stick_slip_uncompensated",
    "fixed": {"plant.friction_mu_c": 0.5},
    "random": {
        "seed": 7,
        "plant.joint1_stiffness+plant.joint2_stiffness": {"low": 5.0, "high": 100.0,
                                                          "log": True},
        "control.tangential_speed": {"low": 0.001, "high": 0.01, "log": True},
        "plant.friction_mu_s": {"low": 0.55, "high": 1.0},
        "control.friction_compensation": {"choices": [False, True]},
    },
}
"""The benchmark design (SI values), 10 s per point."""

MIN_ROUNDS = 3
"""Rounds of full batches a timed sweep has at least: one for the start, two for the rate."""


def whole_rounds(points: int, workers: int) -> int:
    """``points`` rounded up to whole rounds of full batches on ``workers``, at least
    :data:`MIN_ROUNDS` of them."""
    per_round = workers * LANES
    return per_round * max(MIN_ROUNDS, math.ceil(points / per_round))


def throughput(points: int = 160, duration: float = 10.0, workers: int | None = None,
               single: bool = True) -> dict:
    """Run about ``points`` points (:func:`whole_rounds`) on one worker (unless ``single``
    is False), then on ``workers`` (default: every core).

    Returns
    -------
    dict
        ``points`` (as run), ``duration_s``, and per worker count ``wall_s``,
        ``points_per_s``, ``ok`` (points that completed); ``workers``, ``efficiency``
        (None without the run on one worker), ``marginal_points_per_s``, ``start_s`` and
        ``seconds_for_10000_points`` (the module docstring says how they are found).
    """
    workers = workers or os.cpu_count() or 1
    points = whole_rounds(points, workers)
    out = {"points": points, "duration_s": duration, "workers": workers}
    for count in sorted({1, workers} if single else {workers}):
        out[f"workers_{count}"], finished = _timed_sweep(points, duration, count)
    many = out[f"workers_{workers}"]
    out["efficiency"] = (out["workers_1"]["wall_s"] / (workers * many["wall_s"])
                         if "workers_1" in out else None)
    rate = steady_rate(finished, workers * LANES)
    out["marginal_points_per_s"] = rate or many["points_per_s"]
    out["start_s"] = max(many["wall_s"] - points / out["marginal_points_per_s"], 0.0)
    out["seconds_for_10000_points"] = out["start_s"] + 10_000 / out["marginal_points_per_s"]
    return out


def steady_rate(finished: np.ndarray, first_round: int) -> float | None:
    """Points per second finished after the first ``first_round`` points, from the
    points' finish times ``finished`` (s, any origin); None when no time passed after
    that round (a sweep of one round, or clock resolution)."""
    finished = np.sort(np.asarray(finished, dtype=float))
    if finished.size <= first_round:
        return None
    span = finished[-1] - finished[first_round - 1]
    return float((finished.size - first_round) / span) if span > 0 else None


def _timed_sweep(points: int, duration: float, workers: int):
    """``{wall_s, points_per_s, ok}`` of :data:`DESIGN` with ``points`` points of
    ``duration`` (s) on ``workers`` local processes, and the points' finish times (s)."""
    import pandas as pd

    from ..sweep import run_sweep

    design = {**DESIGN, "fixed": {**DESIGN["fixed"], "duration": duration},
              "random": {**DESIGN["random"], "samples": points}}
    with tempfile.TemporaryDirectory(prefix="itsense-bench-sweep-") as tmp:
        started = time.perf_counter()
        rows = run_sweep(design, tmp, executor="local", max_workers=workers, progress=False)
        wall = time.perf_counter() - started
    finished = pd.to_datetime(rows["finished_at"], utc=True)
    seconds = (finished - finished.min()).dt.total_seconds().to_numpy()
    return ({"wall_s": wall, "points_per_s": points / wall,
             "ok": int((rows["status"] == "ok").sum())}, seconds)
