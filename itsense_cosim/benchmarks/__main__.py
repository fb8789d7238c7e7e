"""``python -m itsense_cosim.benchmarks [--quick] [--user-wait] [--out FILE]``.

Measures, in one process, the fused closed loop of ``cylinder_38mm`` (compiled, one call per
run) and the whole run as ``simulate()`` makes it (with the online estimators and the result)
against the unit-by-unit master, the plant as an FMU, a SciPy ``solve_ivp`` loop and
MuJoCo (when installed); the fixed-step schemes against the CVODES reference loop; compile
time, the cost of a cache hit, peak memory, scaling with duration and control rate, the
IT-sensing benchmark, the loop in SIMD lanes (eight parameter sets per call, as sweeps run
it), the loop's sensitivity to a small state error (the gain an integrator's error meets,
which sets the plant step) and the sweep throughput on one and on every core
(:mod:`~itsense_cosim.benchmarks.sweeps`). Writes the JSON atomically and prints a table of
ratios.

``--user-wait`` measures instead what a user waits for, each against MuJoCo in the same run
and against issue 22's goals (:mod:`~itsense_cosim.benchmarks.user_wait`, about a minute),
and writes ``runs/bench/user_wait.json``.
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from ..compiled.lanes import LANES
from ..files import atomic_write
from ..plant.integrators import RECOMMENDED_STEPS
from ..scenarios.loop import Loop, forget_structures
from ..scenarios.loop_parameters import plant_overrides
from ..scenarios.runner import _Run, run_loop
from ..scenarios.scenario import load_scenario
from ..scenarios.stepping import CHUNK_PERIODS
from . import noise_seeds, sensing, sweeps, user_wait
from .baselines import fmu_seconds, master_seconds, solve_ivp_seconds
from .loop import (
    REFERENCE_ATOL,
    REFERENCE_RTOL,
    fused_run,
    noise_samples,
    parting_time,
    reference_run,
    sensitivity,
    trajectory_errors,
)
from .mujoco_finger import mujoco_seconds

__all__ = ["main", "run", "scheme_study"]

SCENARIO = "cylinder_38mm"
CANDIDATES = (("dopri5", 5e-4), ("rk4", 1e-3), ("rk4", 5e-4), ("dopri5", 1e-3),
              ("rk4", 2.5e-4), ("rk4", 2e-4), ("rk4", 1e-4), ("rk4", 5e-5), ("ros2", 1e-4),
              ("linearly_implicit_euler", 1e-4))
"""(scheme, plant step in s) tried; the control period is 1 ms."""


def _best(fun, repeats):
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fun()
        best = min(best, time.perf_counter() - start)
    return best


def _loop(scheme, step, **changes):
    keys = {"simulation.scheme": scheme, "simulation.plant_step": step, **changes}
    return Loop(load_scenario(SCENARIO, keys))


def scheme_study(duration: float, candidates=CANDIDATES, repeats: int = 3,
                 **sensor) -> list:
    """Wall time of the pure fused loop and its error against the CVODES reference loop,
    per (scheme, step): ``[{scheme, plant_step, compile_s, wall_s, errors, follows_s}]``,
    with the ``sensor`` keys of the scenario changed (``noise=False``: an ideal sensor).

    The first row is the reference's: its wall time, its difference from a reference ten
    times looser (``self_error``) and how long that one follows it (``follows_s``,
    :func:`~itsense_cosim.benchmarks.loop.parting_time`), which is how long the loop's
    trajectory is defined at all: with a quantising sensor, not for a whole run.
    """
    reference = None
    rows = []
    changes = {f"sensor.{key}": value for key, value in sensor.items()}
    for scheme, step in candidates:
        loop = _loop(scheme, step, **changes)
        if reference is None:
            started = time.perf_counter()
            reference = reference_run(loop, duration)[1]
            wall = time.perf_counter() - started
            looser = reference_run(loop, duration, rtol=REFERENCE_RTOL * 10,
                                   atol=REFERENCE_ATOL * 10)[1]
            rows.append({"scheme": "cvodes_reference", "wall_s": wall,
                         "self_error": trajectory_errors(loop.block, looser, reference),
                         "follows_s": parting_time(loop.block, looser, reference,
                                                   loop.period)})
        started = time.perf_counter()
        loop.lanes(1)
        compile_s = time.perf_counter() - started
        wall = _best(lambda loop=loop: fused_run(loop, duration, states=False), repeats)
        ys = fused_run(loop, duration, states=False)[1]
        rows.append({"scheme": scheme, "plant_step": step, "compile_s": compile_s,
                     "wall_s": wall, "errors": trajectory_errors(loop.block, ys, reference),
                     "follows_s": parting_time(loop.block, ys, reference, loop.period)})
    return rows


def _whole_runs(scheme, step, duration):
    """Wall time (s) of the scenario as :func:`~itsense_cosim.scenarios.simulate` runs it:
    the compiled loop chunk by chunk with the online estimators, the exploration strategy
    and the result (time series, summary, batch fits), with and without its sensor noise."""
    out = {}
    for label, noise in (("scenario", True), ("ideal_sensor", False)):
        loop = _loop(scheme, step, **{"sensor.noise": noise, "duration": duration})
        run_loop(loop, progress=False)
        out[label] = _best(lambda loop=loop: run_loop(loop, progress=False), 5)
    return out


def _with_estimators(scheme, step, duration):
    """Wall time (s) of the period function as runs step it, the online estimators' steps
    after the controller (:mod:`~itsense_cosim.scenarios.loop_estimators`), chunk by chunk
    from the estimators' state at the end of a run (every method under way), without the
    Python between chunks; with and without the sensor noise."""
    out = {}
    for label, noise in (("scenario", True), ("ideal_sensor", False)):
        loop = _loop(scheme, step, **{"sensor.noise": noise, "duration": duration})
        run = _Run(loop, False, loop.x0)
        run.through()
        lanes, seed = loop.lanes(1, estimators=True), loop.stage.seed(run.tracker)
        out[label] = _best(lambda run=run, lanes=lanes, seed=seed:
                           _estimating_chunks(run, lanes, *seed), 5)
    return out


def _estimating_chunks(run, lanes, s, c):
    """``run``'s loop from its start, chunk by chunk, the estimators' stage from ``s``
    with the constants ``c`` in every chunk."""
    loop, x = run.loop, run.loop.x0
    for start in range(0, run.n_periods, CHUNK_PERIODS):
        x_end, _, _ = lanes.final(np.r_[x, s][:, None],
                                  run.noise[start:start + CHUNK_PERIODS][:, :, None],
                                  np.r_[loop.p, c][:, None])
        x = x_end[:loop.x0.size, 0]


def _compile_and_cache_hit(scheme, step, build):
    """(first compile s, cache-hit s) of ``build(loop)`` in a fresh cache folder, each loop
    made anew in this process (the hit loads the stored structures and the libraries)."""
    old = os.environ.get("ITSENSE_CACHE")
    with tempfile.TemporaryDirectory(prefix="itsense-bench-cache-") as tmp:
        os.environ["ITSENSE_CACHE"] = tmp
        try:
            forget_structures()
            loop = _loop(scheme, step)
            started = time.perf_counter()
            build(loop)
            first = time.perf_counter() - started
            forget_structures()
            started = time.perf_counter()
            build(_loop(scheme, step))
            return first, time.perf_counter() - started
        finally:
            if old is None:
                os.environ.pop("ITSENSE_CACHE")
            else:
                os.environ["ITSENSE_CACHE"] = old


def _peak_memory_mb(scheme, step, duration):
    """Peak resident memory (MB) of a fresh process building and running the fused loop
    (the compiled library comes from the cache)."""
    # The process reports its own peak, VmHWM: RUSAGE_CHILDREN here would include the
    # compilers, and its ru_maxrss the peak of this forking process (Linux keeps it across
    # exec). It imports only what the loop needs, not this driver's baselines.
    keys = {"simulation.scheme": scheme, "simulation.plant_step": step}
    code = ("from itsense_cosim.scenarios.loop import Loop;"
            "from itsense_cosim.scenarios.scenario import load_scenario;"
            "from itsense_cosim.benchmarks.loop import fused_run;"
            f"fused_run(Loop(load_scenario({SCENARIO!r}, {keys!r})), {duration!r}, states=False);"
            "print(next(line.split()[1] for line in open('/proc/self/status')"
            " if line.startswith('VmHWM')))")
    proc = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                          text=True)
    return int(proc.stdout.split()[-1]) / 1024.0


def run(quick: bool = False, seeds: int = 0) -> dict:
    """Every measurement, as a JSON-ready dict (see the module docstring); with ``seeds``,
    also the noisy loop's statistics over that many noise seeds
    (:func:`~itsense_cosim.benchmarks.noise_seeds.seed_study`, about 30 s a seed)."""
    duration = 1.0 if quick else 10.0
    candidates = (CANDIDATES[:3] + tuple(c for c in CANDIDATES if c[0] == "ros2")
                  if quick else CANDIDATES)
    out = {"scenario": SCENARIO, "duration_s": duration, "quick": quick}
    out["schemes"] = scheme_study(duration, candidates, noise=False)
    # The first two candidates, and RK4 at the step of the other scenarios.
    noisy = [*candidates[:2], ("rk4", RECOMMENDED_STEPS["rk4"])]
    out["schemes_noisy_sensor"] = scheme_study(duration, noisy)
    out["schemes_unquantised_noise"] = scheme_study(duration, noisy, force_resolution=0.0,
                                                    torque_resolution=0.0)
    fixed = [r for r in out["schemes"] if "errors" in r]
    meeting = [r for r in fixed if max(r["errors"]["plant_q_0"], r["errors"]["plant_q_1"],
                                       r["errors"]["plant_normal_force"]) <= 1e-4]
    # The cheapest meeting 1e-4 on link angles and normal force, else the most accurate.
    chosen = (min(meeting, key=lambda r: r["wall_s"]) if meeting
              else min(fixed, key=lambda r: r["errors"]["max"]))
    scheme, step = chosen["scheme"], chosen["plant_step"]
    out["chosen"] = {"scheme": scheme, "plant_step": step, "meets_1e-4": bool(meeting)}
    loop = _loop(scheme, step)
    fused = _best(lambda: fused_run(loop, duration, states=False), 5)
    # What a run compiles: the period function with the estimators' steps.
    first, hit = _compile_and_cache_hit(scheme, step,
                                        lambda lp: lp.lanes(1, estimators=True))
    short = 0.2 if quick else 1.0
    master = master_seconds(loop, short) * duration / short
    build, fmu = fmu_seconds(loop, short)
    fmu *= duration / short
    scipy_s = solve_ivp_seconds(loop, short) * duration / short
    params = loop.model.parameter_set.as_dict(loop.model.param_vector(
        **plant_overrides(loop.scenario)))
    mj = mujoco_seconds(params, loop.scenario.values["finger"]["initial_joint_angles"],
                        duration)
    out["wall_s"] = {"fused": fused, "master": master, "fmu_plant": fmu,
                     "solve_ivp": scipy_s, "mujoco": None if mj is None else mj[0]}
    out["extrapolated_from_s"] = short
    out["mujoco_mean_normal_force"] = None if mj is None else mj[1]
    out["ratio_to_fused"] = {k: (None if v is None else v / fused)
                             for k, v in out["wall_s"].items()}
    out["lanes"] = _lanes(loop, duration, fused)
    out["lanes"]["compile_s"], out["lanes"]["cache_hit_s"] = _compile_and_cache_hit(
        scheme, step, lambda lp: lp.lanes())
    out["whole_run_s"] = _whole_runs(scheme, step, duration)
    out["with_estimators_s"] = _with_estimators(scheme, step, duration)
    out["real_time_factor_fused"] = duration / fused
    out["compile_s"], out["cache_hit_s"], out["fmu_build_s"] = first, hit, build
    out["peak_memory_mb"] = _peak_memory_mb(scheme, step, duration)
    # Why the step must be this fine: the error an integrator leaves grows by this gain.
    out["sensitivity"] = sensitivity(_loop(scheme, step, **{"sensor.noise": False}), duration,
                                     0.3 * duration)
    out["scaling_duration"] = _scaling_duration(loop, duration)
    out["scaling_rate"] = _scaling_rate(scheme, step, 1.0 if quick else 2.0)
    out["sensing"] = sensing.run(count=20_000 if quick else 100_000,
                                 scalar_count=500 if quick else 2_000)
    out["sweep"] = sweeps.throughput(points=16 if quick else 200, duration=duration)
    if seeds:
        out["noise_seeds"] = noise_seeds.seed_study(SCENARIO, range(1, seeds + 1), duration)
    return out


def _lanes(loop, duration, fused):
    """The loop for :data:`LANES` copies at once in SIMD lanes, advanced chunk by chunk as
    :func:`~itsense_cosim.scenarios.runner.run_lanes` does (no estimator): wall time per
    copy, and the fused scalar loop's time over it. Each copy has its own sensor noise, so
    the copies part as a sweep's points do, and DOPRI5 bisects in some lanes and not in
    others. They start from ``lane_x0``, as run_lanes does."""
    lanes = loop.lanes()
    n = int(round(duration / loop.period))
    noise = np.stack([np.random.default_rng(k).standard_normal((n, 6)) for k in range(LANES)],
                     axis=-1)
    p = np.repeat(loop.p[:, None], LANES, axis=1)

    def go():
        x = np.repeat(loop.lane_x0[:, None], LANES, axis=1)
        for start in range(0, n, CHUNK_PERIODS):
            xs, _ = lanes(x, noise[start:start + CHUNK_PERIODS], p)
            x = xs[-1]

    per_copy = _best(go, 5) / LANES
    return {"lanes": LANES, "wall_s_per_copy": per_copy, "speedup_over_fused": fused / per_copy}


def _scaling_duration(loop, duration):
    """Wall time of 1000-period chunks called back to back, against the simulated time."""
    rows = []
    for d in sorted({duration / 10, duration / 2, duration}):
        chunks = max(1, int(round(d / (1000 * loop.period))))
        noise_in = noise_samples(loop, 1000)

        def go(chunks=chunks, noise_in=noise_in):
            x = loop.x0
            for _ in range(chunks):
                xs, _ = loop.advance(x, noise_in, loop.p)
                x = xs[:, -1]

        rows.append({"duration_s": chunks * 1000 * loop.period, "wall_s": _best(go, 3)})
    return rows


def _scaling_rate(scheme, step, duration):
    """Wall time against the control rate, the plant step at most the chosen one and a whole
    fraction of the control period."""
    rows = []
    for rate in (1000.0, 2000.0, 4000.0):
        substeps = math.ceil(1.0 / rate / step - 1e-9)
        loop = _loop(scheme, 1.0 / rate / substeps, **{"control.rate": rate})
        rows.append({"rate_hz": rate, "duration_s": duration,
                     "wall_s": _best(lambda lp=loop: fused_run(lp, duration, states=False),
                                     3)})
    return rows


def _table(out):
    lines = [f"{out['scenario']}, {out['duration_s']:g} s simulated "
             f"(chosen {out['chosen']['scheme']} at {out['chosen']['plant_step']:g} s); the "
             "loops with the scenario's sensor model, the schemes on an ideal sensor",
             f"{'loop':<12}{'wall (s)':>12}{'x fused':>10}"]
    for key, wall in out["wall_s"].items():
        if wall is None:
            lines.append(f"{key:<12}{'absent':>12}")
        else:
            lines.append(f"{key:<12}{wall:>12.4g}{out['ratio_to_fused'][key]:>10.1f}")
    la = out["lanes"]
    lines.append(f"{'lanes':<12}{la['wall_s_per_copy']:>12.4g}"
                 f"{la['wall_s_per_copy'] / out['wall_s']['fused']:>10.2f}  per copy, "
                 f"{la['lanes']} at once: {la['speedup_over_fused']:.1f}x the fused loop's "
                 f"throughput (compile {la['compile_s']:.1f} s, cache hit "
                 f"{la['cache_hit_s']:.3f} s)")
    est = out["with_estimators_s"]
    lines.append(f"{'estimating':<12}{est['scenario']:>12.4g}"
                 f"{est['scenario'] / out['wall_s']['fused']:>10.2f}  the period function as "
                 f"runs step it, with the online estimators' steps; ideal sensor "
                 f"{est['ideal_sensor']:.4g} s")
    whole = out["whole_run_s"]
    lines.append(f"{'whole run':<12}{whole['scenario']:>12.4g}"
                 f"{whole['scenario'] / out['wall_s']['fused']:>10.2f}  the scenario as "
                 f"simulate() runs it (estimators, strategy, result); ideal sensor "
                 f"{whole['ideal_sensor']:.4g} s")
    lines.append(f"compile {out['compile_s']:.2f} s, cache hit {out['cache_hit_s']:.3f} s, "
                 f"peak memory {out['peak_memory_mb']:.0f} MB, "
                 f"{out['real_time_factor_fused']:.0f}x real time")
    sens = out["sensitivity"]
    lines.append(f"sensitivity: q1 moved by {sens['delta_rad']:g} rad at "
                 f"{sens['perturbed_at_s']:g} s changes f_n by up to "
                 f"{sens['normal_force_change_N']:.3g} N (at {sens['largest_change_at_s']:g} s), "
                 f"a gain of {sens['gain']:.3g} on the relative error")
    lines.append("scaling: " + ", ".join(f"{r['duration_s']:g} s in {r['wall_s']:.3g} s"
                                         for r in out["scaling_duration"])
                 + "; at " + ", ".join(f"{r['rate_hz'] / 1e3:g} kHz {r['wall_s']:.3g} s"
                                       for r in out["scaling_rate"])
                 + f" ({out['scaling_rate'][0]['duration_s']:g} s simulated)")
    sw = out["sweep"]
    parallel = sw[f"workers_{sw['workers']}"]
    lines.append(f"sweep of {sw['points']} points of {sw['duration_s']:g} s: "
                 f"{sw['workers_1']['points_per_s']:.2f} points/s on 1 worker, "
                 f"{parallel['points_per_s']:.2f} on {sw['workers']}, "
                 f"parallel efficiency {sw['efficiency']:.2f}, 10,000 points in "
                 f"{sw['seconds_for_10000_points'] / 60:.1f} min")
    for key, sensor in (("schemes", "ideal sensor"),
                        ("schemes_noisy_sensor", "the scenario's Nano17 model"),
                        ("schemes_unquantised_noise", "its noise, readings not quantised")):
        reference, *schemes = out[key]
        lines.append(f"{sensor}: CVODES reference loop {reference['wall_s']:.3g} s; one ten "
                     f"times looser follows it within 1e-4 for {reference['follows_s']:g} s, "
                     f"{reference['self_error']['max']:.2g} off over the run")
        lines.append(f"{'scheme':<26}{'step (s)':>10}{'wall (s)':>10}{'err q':>10}"
                     f"{'err Fn':>10}{'err max':>10}{'follows (s)':>13}")
        for r in schemes:
            e = r["errors"]
            lines.append(f"{r['scheme']:<26}{r['plant_step']:>10.2g}{r['wall_s']:>10.3g}"
                         f"{max(e['plant_q_0'], e['plant_q_1']):>10.2e}"
                         f"{e['plant_normal_force']:>10.2e}{e['max']:>10.2e}"
                         f"{r['follows_s']:>13g}")
    if "noise_seeds" in out:
        study = out["noise_seeds"]
        lines.append(f"the Nano17 model over {study['seeds']} noise seeds, mean and standard "
                     "error: fused loop against the CVODES reference loop (mean difference)")
        for metric, m in study["metrics"].items():
            lines.append(f"  {metric:<26}{m['fused_mean']:>10.4g} +- {m['fused_stderr']:<8.2g}"
                         f"{m['reference_mean']:>10.4g} +- {m['reference_stderr']:<8.2g}"
                         f"({m['mean_difference']:.2g})")
    return "\n".join(lines)


def _parser():
    parser = argparse.ArgumentParser(prog="python -m itsense_cosim.benchmarks")
    parser.add_argument("--quick", action="store_true", help="smaller sizes (about 1 min)")
    parser.add_argument("--out", default=None, help="JSON file to write (default: "
                        "runs/bench/bench.json, with --user-wait runs/bench/user_wait.json)")
    parser.add_argument("--noise-seeds", type=int, default=0, metavar="N",
                        help="also the noisy loop's statistics over N seeds against the "
                             "CVODES reference loop (about 30 s a seed)")
    parser.add_argument("--user-wait", action="store_true",
                        help="only the user-wait table: CLI runs, imports, first and warm "
                             "simulate(), sweeps and memory against MuJoCo and the goals")
    parser.add_argument("--repeats", type=int, default=5, metavar="N",
                        help="with --user-wait, the median of N of each (default 5)")
    parser.add_argument("--sweep-points", type=int, default=160, metavar="N",
                        help="with --user-wait, sweep points timed on every core, rounded "
                             "up to whole rounds of full batches (default 160)")
    return parser


def _write(out, path):
    atomic_write(path, lambda tmp: tmp.write_text(json.dumps(out, indent=2)))


def main(argv=None) -> int:
    """Run the benchmarks, write the JSON atomically, print the table."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.noise_seeds < 0:
        parser.error(f"--noise-seeds: expected a count >= 0, got {args.noise_seeds}")
    for flag, value in (("--repeats", args.repeats), ("--sweep-points", args.sweep_points)):
        if value < 1:
            parser.error(f"{flag}: expected a count >= 1, got {value}")
    if args.user_wait:
        out = user_wait.run(repeats=args.repeats, sweep_points=args.sweep_points)
        text, path = user_wait.table(out), args.out or "runs/bench/user_wait.json"
    else:
        out = run(quick=args.quick, seeds=args.noise_seeds)
        text, path = _table(out), args.out or "runs/bench/bench.json"
    _write(out, path)
    print(text)
    print(f"written {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
