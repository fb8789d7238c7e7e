"""The waits a user sees, against MuJoCo in the same sitting and against issue 22's goals.

``python -m itsense_cosim.benchmarks --user-wait [--repeats N]`` measures, each as the
median of ``N`` (processes interleaved, so a change of load falls on all of them alike):

- ``itsense-cosim run cylinder_38mm`` as a process, with ``--no-plots`` (time series and
  summary) and with every output, against the MuJoCo user's script as a process
  (:mod:`~itsense_cosim.benchmarks.mujoco_finger` run as a file: import MuJoCo, build the
  finger, 10 s with a 1 kHz Python controller);
- the peak resident memory of the CLI run (``ru_maxrss`` of a small wrapper's children, so
  not this process's);
- in a fresh process: the time to import :func:`~itsense_cosim.scenarios.simulate`, the first
  ``simulate()`` against the next one, and which modules the run and its ``save(plots=False)``
  imported that a native run without plots does not use (:data:`UNUSED_ON_RUN`);
- in this process: a warm ``simulate()`` and the fused loop as shipped (the Nano17 model's
  noise, :func:`~itsense_cosim.benchmarks.loop.fused_run`) against MuJoCo's loop;
- sweep throughput on every core (:func:`~itsense_cosim.benchmarks.sweeps.throughput`),
  extrapolated to 10,000 points of 10 s.

:func:`goal_rows` turns them into one table of ratios, each against its goal, pass or fail.
"""

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from . import mujoco_finger, sweeps

__all__ = ["GOALS", "UNUSED_ON_RUN", "goal_rows", "run", "table"]

SCENARIO = "cylinder_38mm"
DURATION = 10.0
"""Simulated time (s) of every run here: the scenario's own."""

GOALS = {"cli_no_plots": 1.0, "cli_plots": 1.5, "warm_simulate": 8.0, "first_simulate": 2.0,
         "fused_loop": 15.0, "sweep_10000_s": 120.0, "cli_peak_mb": 150.0}
"""Issue 22's goals: process time over the MuJoCo script's (at most), MuJoCo's loop over
ours (at least), first over warm ``simulate()`` (at most), seconds for 10,000 sweep points
and MB of the CLI's peak memory (at most)."""

UNUSED_ON_RUN = ("matplotlib", "control", "dask", "fmpy", "scipy", "pandas", "pyarrow",
                 "itsense_cosim.fmi",
                 "itsense_cosim.cosim.fmu_unit", "itsense_cosim.scenarios.cosim_run",
                 "itsense_cosim.design", "itsense_cosim.sweep", "itsense_cosim.replay")
"""Modules (and their submodules) a native run of the scenario and the save of its time
series and summary do not use: none of them should be imported on that path."""

_WRAPPER = """\
import json, resource, subprocess, sys, time
started = time.perf_counter()
proc = subprocess.run(sys.argv[1:], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
wall = time.perf_counter() - started
print(json.dumps({"wall_s": wall, "returncode": proc.returncode, "stdout": proc.stdout,
                  "stderr": proc.stderr[-2000:],
                  "maxrss_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024}))
"""
# A wrapper runs each timed process: RUSAGE_CHILDREN here would be the largest of every child
# of this (large) process, and a child forked from it starts with its peak (Linux keeps
# ru_maxrss across exec); the wrapper's only child is the command.

_FRESH = """\
import json, sys, tempfile, time
started = time.perf_counter()
from itsense_cosim import simulate
imported = time.perf_counter()
simulate({scenario!r}, progress=False)
first = time.perf_counter()
result = simulate({scenario!r}, progress=False)
warm = time.perf_counter()
with tempfile.TemporaryDirectory() as tmp:
    result.save(tmp, plots=False)
unused = [u for u in {unused!r}
          if any(m == u or m.startswith(u + ".") for m in sys.modules)]
print(json.dumps({{"import_s": imported - started, "first_s": first - imported,
                  "warm_s": warm - first, "unused": unused}}))
"""


def _timed(command) -> dict:
    """Wall time (s) and peak memory (MB) of ``command`` as a process, raising on failure."""
    proc = subprocess.run([sys.executable, "-c", _WRAPPER, *command], check=True,
                          capture_output=True, text=True)
    out = json.loads(proc.stdout)
    if out["returncode"] != 0:
        raise RuntimeError(f"{' '.join(map(str, command))} exited {out['returncode']}: "
                           f"{out['stderr']}")
    return out


def _cli() -> list:
    """The ``itsense-cosim`` command of this interpreter's environment."""
    script = Path(sys.executable).with_name("itsense-cosim")
    return [str(script)] if script.exists() else [sys.executable, "-m", "itsense_cosim"]


def _task() -> dict:
    """The MuJoCo script's task: the plant's parameter values and initial joint angles."""
    from ..scenarios.loop import Loop
    from ..scenarios.loop_parameters import plant_overrides
    from ..scenarios.scenario import load_scenario

    loop = Loop(load_scenario(SCENARIO))
    params = loop.model.parameter_set.as_dict(loop.model.param_vector(
        **plant_overrides(loop.scenario)))
    return {"params": {k: float(v) for k, v in params.items()},
            "q0": list(loop.scenario.values["finger"]["initial_joint_angles"]),
            "duration": DURATION}


def _mujoco_version():
    """MuJoCo's version, or None when it is not installed."""
    try:
        import mujoco
    except ImportError:
        return None
    return mujoco.__version__


def processes(repeats: int, task: dict, mujoco: bool) -> dict:
    """Median wall times (s) of the CLI run with and without plots and of the MuJoCo
    script, interleaved, and the CLI run's largest peak memory (MB)."""
    samples = {"cli_no_plots": [], "cli_plots": [], "mujoco_script": []}
    peaks = []
    script = [sys.executable, mujoco_finger.__file__, json.dumps(task)]
    with tempfile.TemporaryDirectory(prefix="itsense-bench-wait-") as tmp:
        run = [*_cli(), "run", SCENARIO, "--quiet"]
        _timed([*run, "--out", str(Path(tmp) / "warmup"), "--no-plots"])  # the cache filled
        for k in range(repeats):
            if mujoco:
                samples["mujoco_script"].append(_timed(script)["wall_s"])
            for key, extra in (("cli_no_plots", ["--no-plots"]), ("cli_plots", [])):
                out = _timed([*run, "--out", str(Path(tmp) / f"{key}_{k}"), *extra])
                samples[key].append(out["wall_s"])
                peaks.append(out["maxrss_mb"])
    out = {key: (statistics.median(v) if v else None) for key, v in samples.items()}
    out["cli_peak_mb"] = max(peaks)
    out["samples"] = samples
    return out


def fresh_processes(repeats: int) -> dict:
    """Medians over ``repeats`` fresh processes of the import of ``simulate`` and the first
    and second ``simulate()`` (s), and the modules of :data:`UNUSED_ON_RUN` they imported."""
    code = _FRESH.format(scenario=SCENARIO, unused=UNUSED_ON_RUN)
    runs = [json.loads(subprocess.run([sys.executable, "-c", code], check=True,
                                      capture_output=True, text=True).stdout)
            for _ in range(repeats)]
    out = {key: statistics.median(r[key] for r in runs)
           for key in ("import_s", "first_s", "warm_s")}
    out["first_over_warm"] = statistics.median(r["first_s"] / r["warm_s"] for r in runs)
    out["unused"] = sorted({m for r in runs for m in r["unused"]})
    return out


def _seconds(fun):
    """A function timing ``fun()``: its wall time (s)."""
    def timed():
        started = time.perf_counter()
        fun()
        return time.perf_counter() - started

    return timed


def in_process(repeats: int, task: dict, mujoco: bool) -> dict:
    """Medians (s) in this process of a warm ``simulate()``, the fused loop as shipped and
    MuJoCo's loop (None without MuJoCo), each after one untimed call, taken in turn; and
    ``over_mujoco``, the medians of MuJoCo's loop over each of ours in the same round."""
    from ..scenarios import simulate
    from ..scenarios.loop import Loop
    from ..scenarios.scenario import load_scenario
    from .loop import fused_run

    loop = Loop(load_scenario(SCENARIO))
    calls = {"warm_simulate": _seconds(lambda: simulate(SCENARIO, progress=False)),
             "fused_loop": _seconds(lambda: fused_run(loop, DURATION, states=False))}
    if mujoco:  # the loop's own time, without the model's build
        calls["mujoco_loop"] = lambda: mujoco_finger.mujoco_seconds(
            task["params"], task["q0"], DURATION)[0]
    for fun in calls.values():
        fun()
    rounds = [{key: fun() for key, fun in calls.items()} for _ in range(repeats)]
    out = {key: statistics.median(r[key] for r in rounds) for key in calls}
    out.setdefault("mujoco_loop", None)
    out["over_mujoco"] = {key: (statistics.median(r["mujoco_loop"] / r[key] for r in rounds)
                                if mujoco else None)
                          for key in ("warm_simulate", "fused_loop")}
    return out


def run(repeats: int = 5, sweep_points: int = 160) -> dict:
    """Every measurement of the module docstring, as a JSON-ready dict."""
    task, mujoco = _task(), _mujoco_version()
    out = {"scenario": SCENARIO, "duration_s": DURATION, "repeats": repeats,
           "mujoco": mujoco, "cpus": os.cpu_count()}
    out["processes"] = processes(repeats, task, mujoco is not None)
    out["fresh"] = fresh_processes(repeats)
    out["in_process"] = in_process(repeats, task, mujoco is not None)
    out["sweep"] = sweeps.throughput(points=sweep_points, duration=DURATION, single=False)
    out["goals"] = goal_rows(out)
    return out


def _row(name, value, unit, against, ratio, goal, at_least=False):
    """One table row; ``ratio`` None (a baseline absent) passes nor fails."""
    ok = None if ratio is None else (ratio >= goal if at_least else ratio <= goal)
    return {"measure": name, "value": value, "unit": unit, "against": against,
            "ratio": ratio, "goal": f"{'>=' if at_least else '<='} {goal:g}", "pass": ok}


def _over(a, b):
    return None if a is None or b is None else a / b


def goal_rows(out: dict) -> list:
    """The table's rows: each measurement, what it is divided by, the ratio and its goal."""
    pr, fr, ip = out["processes"], out["fresh"], out["in_process"]
    mj_script, mj_loop = pr["mujoco_script"], ip["mujoco_loop"]
    over = ip.get("over_mujoco") or {key: _over(mj_loop, ip[key])
                                     for key in ("warm_simulate", "fused_loop")}
    sweep_s = out["sweep"]["seconds_for_10000_points"]
    rows = [
        _row("CLI run --no-plots", pr["cli_no_plots"], "s", "MuJoCo script process",
             _over(pr["cli_no_plots"], mj_script), GOALS["cli_no_plots"]),
        _row("CLI run with plots", pr["cli_plots"], "s", "MuJoCo script process",
             _over(pr["cli_plots"], mj_script), GOALS["cli_plots"]),
        _row("warm simulate()", ip["warm_simulate"], "s", "MuJoCo loop / this",
             over["warm_simulate"], GOALS["warm_simulate"], at_least=True),
        _row("first simulate()", fr["first_s"], "s", "warm, same process",
             fr["first_over_warm"], GOALS["first_simulate"]),
        _row("fused loop (Nano17)", ip["fused_loop"], "s", "MuJoCo loop / this",
             over["fused_loop"], GOALS["fused_loop"], at_least=True),
        _row("10,000 sweep points", sweep_s, "s", f"2 min ({out['sweep']['workers']} "
             "workers)", sweep_s / GOALS["sweep_10000_s"], 1.0),
        _row("CLI peak memory", pr["cli_peak_mb"], "MB", f"{GOALS['cli_peak_mb']:g} MB",
             pr["cli_peak_mb"] / GOALS["cli_peak_mb"], 1.0),
    ]
    unused = fr["unused"]
    rows.append({"measure": "imports of simulate", "value": fr["import_s"], "unit": "s",
                 "against": "CLI run --no-plots", "ratio": _over(fr["import_s"],
                                                                 pr["cli_no_plots"]),
                 "goal": "none unused", "pass": not unused, "unused": unused})
    return rows


def table(out: dict) -> str:
    """The goal rows as text, with the MuJoCo baselines and the modules imported unused."""
    pr, ip = out["processes"], out["in_process"]
    head = (f"user wait: {out['scenario']}, {out['duration_s']:g} s simulated, median of "
            f"{out['repeats']}, {out['cpus']} CPUs; MuJoCo "
            + (f"{out['mujoco']} script {pr['mujoco_script']:.3g} s as a process, its loop "
               f"{ip['mujoco_loop']:.3g} s" if out["mujoco"]
               else "absent (pip install -e '.[mujoco]')"))
    lines = [head, f"{'measure':<22}{'value':>10}  {'against':<24}{'ratio':>8}  "
                   f"{'goal':<13}{'':>4}"]
    for r in out["goals"]:
        ratio = "-" if r["ratio"] is None else f"{r['ratio']:.2f}"
        verdict = {True: "pass", False: "FAIL", None: "n/a"}[r["pass"]]
        lines.append(f"{r['measure']:<22}{r['value']:>8.3g} {r['unit']:<2} {r['against']:<24}"
                     f"{ratio:>8}  {r['goal']:<13}{verdict:>4}")
    unused = out["fresh"]["unused"]
    lines.append("imported on the run path, unused: " + (", ".join(unused) or "none"))
    return "\n".join(lines)
