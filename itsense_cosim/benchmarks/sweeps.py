"""Sweep throughput: points per second of 10 s stick-slip runs on one and on two workers.

A random design over the stick-slip map's keys (link stiffness, exploration speed, static
friction, compensation on or off) runs through :func:`~itsense_cosim.sweep.run_sweep` with
the local process pool, first with one worker, then with every core. Reported: wall time,
points per second, the time 10,000 such points would take on this machine and the parallel
efficiency ``T1 / (workers T_workers)``. Each worker process starts once (about a second:
imports, the loop's build and the compiled library from the cache), so a few points
understate the efficiency a long sweep has. The 10,000 points are extrapolated from two
sweeps on every core, of a quarter of the points and of all of them: their difference gives
the rate once the workers run (``marginal_points_per_s``), and what the larger one took
beyond it the start (``start_s``), which a long sweep pays once.
"""

import os
import tempfile
import time

__all__ = ["DESIGN", "throughput"]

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


def throughput(points: int = 40, duration: float = 10.0, workers: int | None = None,
               single: bool = True) -> dict:
    """Run ``points`` points on one worker (unless ``single`` is False), then on ``workers``
    (default: every core).

    Returns
    -------
    dict
        ``points``, ``duration_s``, and per worker count ``wall_s``, ``points_per_s``,
        ``ok`` (points that completed); ``workers``, ``efficiency`` (None without the run on
        one worker), ``marginal_points_per_s``, ``start_s`` and
        ``seconds_for_10000_points`` (the module docstring says how they are found).
    """
    workers = workers or os.cpu_count() or 1
    out = {"points": points, "duration_s": duration, "workers": workers}
    for count in sorted({1, workers} if single else {workers}):
        out[f"workers_{count}"] = _timed_sweep(points, duration, count)
    many = out[f"workers_{workers}"]
    out["efficiency"] = (out["workers_1"]["wall_s"] / (workers * many["wall_s"])
                         if "workers_1" in out else None)
    few = max(points // 4, 1)
    extra = many["wall_s"] - _timed_sweep(few, duration, workers)["wall_s"]
    # Noise can make the smaller sweep look slower: then the plain rate stands.
    rate = (points - few) / extra if extra > 0 and few < points else many["points_per_s"]
    out["marginal_points_per_s"] = rate
    out["start_s"] = max(many["wall_s"] - points / rate, 0.0)
    out["seconds_for_10000_points"] = out["start_s"] + 10_000 / rate
    return out


def _timed_sweep(points: int, duration: float, workers: int) -> dict:
    """``wall_s``, ``points_per_s`` and ``ok`` of :data:`DESIGN` with ``points`` points of
    ``duration`` (s) on ``workers`` local processes."""
    from ..sweep import run_sweep

    design = {**DESIGN, "fixed": {**DESIGN["fixed"], "duration": duration},
              "random": {**DESIGN["random"], "samples": points}}
    with tempfile.TemporaryDirectory(prefix="itsense-bench-sweep-") as tmp:
        started = time.perf_counter()
        rows = run_sweep(design, tmp, executor="local", max_workers=workers, progress=False)
        wall = time.perf_counter() - started
    return {"wall_s": wall, "points_per_s": points / wall,
            "ok": int((rows["status"] == "ok").sum())}
