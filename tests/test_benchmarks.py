"""Smoke test of the benchmark functions at tiny sizes: they run and return the JSON shape
the bench driver writes (no timed assertions: speed belongs in the benchmark itself)."""

import json
import sys

import numpy as np
import pytest

from itsense_cosim.benchmarks import mujoco_finger, user_wait
from itsense_cosim.benchmarks.__main__ import (
    _lanes,
    _loop,
    _table,
    _whole_runs,
    _with_estimators,
    main,
    scheme_study,
)
from itsense_cosim.benchmarks.baselines import master_seconds, solve_ivp_seconds
from itsense_cosim.benchmarks.loop import fused_run, sensitivity
from itsense_cosim.benchmarks.mujoco_finger import finger_mjcf, mujoco_seconds
from itsense_cosim.benchmarks.noise_seeds import METRICS, seed_study
from itsense_cosim.benchmarks.sweeps import steady_rate, throughput, whole_rounds
from itsense_cosim.compiled.lanes import LANES


def _reported(rows):
    """A bench result of the shape run() gives, with these scheme rows."""
    return {"scenario": "cylinder_38mm", "duration_s": 0.02,
            "chosen": {"scheme": "rk4", "plant_step": 1e-3},
            "wall_s": {"fused": 1.0, "mujoco": None}, "ratio_to_fused": {"fused": 1.0},
            "compile_s": 1.0, "cache_hit_s": 0.1, "peak_memory_mb": 100.0,
            "real_time_factor_fused": 1.0, "schemes": rows,
            "schemes_noisy_sensor": rows, "schemes_unquantised_noise": rows,
            "whole_run_s": {"scenario": 2.5, "ideal_sensor": 2.0},
            "with_estimators_s": {"scenario": 1.2, "ideal_sensor": 0.9},
            "scaling_duration": [{"duration_s": 1.0, "wall_s": 0.01}],
            "sensitivity": {"delta_rad": 1e-10, "perturbed_at_s": 3.0,
                            "normal_force_change_N": 7e-7, "largest_change_at_s": 5.9,
                            "gain": 5000.0},
            "scaling_rate": [{"rate_hz": 2000.0, "duration_s": 1.0, "wall_s": 0.02}],
            "lanes": {"lanes": 8, "compile_s": 0.7, "cache_hit_s": 0.05,
                      "wall_s_per_copy": 0.25, "speedup_over_fused": 4.0},
            "sweep": {"points": 4, "duration_s": 0.1, "workers": 2, "efficiency": 0.9,
                      "workers_1": {"points_per_s": 1.0}, "workers_2": {"points_per_s": 1.8},
                      "seconds_for_10000_points": 5555.0}}


def test_scheme_study_and_baselines_report_json_ready_numbers():
    """Two schemes over 20 ms: a reference row, then wall time and errors per scheme;
    the master and solve_ivp loops over 5 ms return positive wall times."""
    rows = scheme_study(0.02, (("rk4", 1e-3), ("rk4", 5e-4)), repeats=1, noise=False)
    json.dumps(rows)
    assert rows[0]["scheme"] == "cvodes_reference" and rows[0]["wall_s"] > 0
    assert rows[0]["self_error"]["max"] < 1e-5 and rows[0]["follows_s"] == 0.02
    for row in rows[1:]:
        assert {"scheme", "plant_step", "compile_s", "wall_s", "errors", "follows_s"} <= set(row)
        assert np.isfinite(row["errors"]["max"]) and row["errors"]["max"] >= 0
    loop = _loop("rk4", 1e-3)
    assert master_seconds(loop, 0.005) > 0
    assert solve_ivp_seconds(loop, 0.005) > 0
    xs, ys = fused_run(loop, 0.005)
    assert xs.shape == (5, loop.x0.size) and np.all(np.isfinite(ys))
    x_end, ys_run = fused_run(loop, 0.005, chunk=2, states=False)
    np.testing.assert_array_equal(x_end, xs[-1])
    np.testing.assert_array_equal(ys_run, ys)
    lanes = _lanes(loop, 0.005, fused=1e-3)
    assert lanes["wall_s_per_copy"] > 0 and lanes["speedup_over_fused"] > 0
    whole = _whole_runs("rk4", 1e-3, 0.005)
    assert set(whole) == {"scenario", "ideal_sensor"} and min(whole.values()) > 0
    estimating = _with_estimators("rk4", 1e-3, 0.5)
    assert set(estimating) == {"scenario", "ideal_sensor"} and min(estimating.values()) > 0
    out = _reported(rows)
    assert "absent" in _table(out) and "rk4" in _table(out)
    assert "parallel efficiency 0.90" in _table(out)
    assert "1 s in 0.01 s" in _table(out) and "2 kHz 0.02 s" in _table(out)
    assert "a gain of 5e+03" in _table(out)
    assert "8 at once: 4.0x the fused loop's throughput" in _table(out)
    assert "whole run            2.5      2.50  the scenario as simulate() runs it" in _table(out)
    assert ("estimating           1.2      1.20  the period function as runs step it, with the "
            "online estimators' steps; ideal sensor 0.9 s") in _table(out)


def test_sensitivity_is_linear_and_starts_at_the_contact_stiffness():
    """Compared with the plant's own derivative: moving q1 by delta changes the normal force
    at once by |d f_n / d q1| delta (CasADi's Jacobian of the outputs at that state), and
    later by no less; ten times delta gives ten times the change (the linear regime the
    gain describes)."""
    import casadi as ca

    from itsense_cosim.benchmarks.loop import loop_blocks

    loop = _loop("rk4", 1e-4, **{"sensor.noise": False})
    small, large = (sensitivity(loop, 0.6, 0.5, d) for d in (1e-10, 1e-9))
    assert large["normal_force_change_N"] == pytest.approx(
        10 * small["normal_force_change_N"], rel=1e-3)
    model, (_, p_plant, _) = loop.model, loop_blocks(loop)["plant"]
    x = ca.SX.sym("x", model.nx)
    fn = model.outputs(x=x, u=ca.DM.zeros(model.nu), p=p_plant)["normal_force"]
    slope = ca.Function("slope", [x], [ca.jacobian(fn, x)[0]])
    state = fused_run(loop, 0.5)[0][-1][:model.nx]
    assert small["normal_force_change_N"] >= abs(float(slope(state))) * 1e-10 * (1 - 1e-3)


def test_sweep_throughput_runs_on_one_and_two_workers():
    """Four points asked of 50 ms, on one worker and on two: they are rounded up to three
    rounds of full batches, every point completes and the efficiency is T1 / (2 T2), a
    ratio of the two measured wall times. The 10,000 points are the start plus 10,000 at
    the marginal rate, the start what the sweep took beyond that rate."""
    out = throughput(points=4, duration=0.05, workers=2)
    json.dumps(out)
    assert out["points"] == whole_rounds(4, 2) == 3 * 2 * LANES
    assert out["workers_1"]["ok"] == out["workers_2"]["ok"] == out["points"]
    assert out["efficiency"] == (out["workers_1"]["wall_s"]
                                 / (2 * out["workers_2"]["wall_s"]))
    rate, start = out["marginal_points_per_s"], out["start_s"]
    assert rate > 0 and 0 <= start <= out["workers_2"]["wall_s"]
    assert out["seconds_for_10000_points"] == pytest.approx(start + 10_000 / rate)


def test_steady_rate_leaves_the_first_round_out():
    """Against a made-up sweep: a first round of 16 points finishing at 3 s (the start),
    then 16 points every 0.5 s: 32 points per second, whatever the start took; None for a
    sweep of one round or no time after it."""
    finished = np.repeat(3.0 + 0.5 * np.arange(5), 16)
    assert steady_rate(finished[::-1], 16) == pytest.approx(32.0)
    assert type(steady_rate(finished, 16)) is float  # JSON-ready
    assert steady_rate(finished + 7.0, 16) == pytest.approx(32.0)
    assert steady_rate(finished[:16], 16) is None
    assert steady_rate(np.full(32, 3.0), 16) is None
    assert whole_rounds(161, 2) == 176 and whole_rounds(1, 1) == 3 * LANES


def test_mujoco_finger_runs_or_is_absent():
    """The MJCF names the finger's two joints; the MuJoCo loop returns (wall, mean normal
    force) when MuJoCo is installed and None otherwise."""
    loop = _loop("rk4", 1e-3)
    params = loop.model.parameter_set.as_dict(loop.p_plant)
    assert finger_mjcf(params).count("<joint") == 2
    result = mujoco_seconds(params, [-0.3, -1.2], duration=0.05)
    assert result is None or (result[0] > 0 and np.isfinite(result[1]))


def test_seed_study_compares_the_summaries_seed_by_seed():
    """Two seeds over 0.6 s, before the noisy loop's trajectories part (seeds 2 and 3 stay
    together past 1.5 s; seed 1 parts at 0.41 s): the fused loop's summary metrics equal the
    CVODES reference loop's to 1e-4, the seeds differ, and the table prints a line per
    metric."""
    study = seed_study("cylinder_38mm", [2, 3], duration=0.6)
    json.dumps(study)
    assert study["seeds"] == 2 and set(study["metrics"]) == set(METRICS)
    for run in study["runs"]:
        for metric in METRICS:
            assert run["fused"][metric] == pytest.approx(run["reference"][metric], rel=1e-4)
    first, second = (run["fused"]["normal_force_rms_error_N"] for run in study["runs"])
    assert first != second
    for m in study["metrics"].values():
        assert m["mean_difference"] <= 1e-4 * abs(m["reference_mean"])
        assert m["fused_stderr"] > 0
    rows = scheme_study(0.005, (("rk4", 1e-3),), repeats=1, noise=False)
    table = _table({**_reported(rows), "noise_seeds": study})
    assert "over 2 noise seeds" in table
    assert sum(metric in table for metric in METRICS) == len(METRICS)


def test_a_negative_seed_count_is_refused_before_anything_runs(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--noise-seeds", "-1"])
    assert exit_.value.code == 2
    assert "--noise-seeds: expected a count >= 0, got -1" in capsys.readouterr().err


def _waited(mujoco="3.3.0"):
    """A user-wait result of the shape user_wait.run() gives (seconds and MB made up)."""
    out = {"scenario": "cylinder_38mm", "duration_s": 10.0, "repeats": 3, "mujoco": mujoco,
           "cpus": 2,
           "processes": {"cli_no_plots": 1.2, "cli_plots": 0.9,
                         "mujoco_script": 0.6 if mujoco else None, "cli_peak_mb": 120.0},
           "fresh": {"import_s": 0.5, "first_s": 0.2, "warm_s": 0.1, "first_over_warm": 2.0,
                     "unused": ["itsense_cosim.fmi"]},
           "in_process": {"warm_simulate": 0.05, "fused_loop": 0.02,
                          "mujoco_loop": 0.4 if mujoco else None},
           "sweep": {"workers": 2, "seconds_for_10000_points": 60.0}}
    out["goals"] = user_wait.goal_rows(out)
    return out


def test_user_wait_table_has_one_row_per_goal_with_its_verdict():
    """Each goal is a ratio against its bound: twice the MuJoCo script fails the CLI goal,
    1.5x and 8x pass theirs at the bound, an unused import fails the import row; the
    ratios of rounds taken in turn (``over_mujoco``) are used where given; without MuJoCo
    its rows pass nor fail."""
    out = _waited()
    json.dumps(out)
    verdicts = {r["measure"]: r["pass"] for r in out["goals"]}
    assert verdicts == {"CLI run --no-plots": False, "CLI run with plots": True,
                        "warm simulate()": True, "first simulate()": True,
                        "fused loop (Nano17)": True, "10,000 sweep points": True,
                        "CLI peak memory": True, "imports of simulate": False}
    text = user_wait.table(out)
    assert "MuJoCo 3.3.0 script 0.6 s as a process, its loop 0.4 s" in text
    assert "unused: itsense_cosim.fmi" in text and text.count("FAIL") == 2
    paired = _waited()
    paired["in_process"]["over_mujoco"] = {"warm_simulate": 7.0, "fused_loop": 16.0}
    rows = {r["measure"]: r for r in user_wait.goal_rows(paired)}
    assert rows["warm simulate()"]["ratio"] == 7.0 and not rows["warm simulate()"]["pass"]
    assert rows["fused loop (Nano17)"]["ratio"] == 16.0
    absent = _waited(mujoco=None)
    assert [r["pass"] for r in absent["goals"][:3]] == [None, None, None]
    assert "absent" in user_wait.table(absent) and "n/a" in user_wait.table(absent)


def test_the_mujoco_script_runs_as_a_process_under_the_wrapper():
    """The MuJoCo user's script, run as a file (MuJoCo when installed, else a stand-in),
    reports its wall time and its peak memory through the wrapper."""
    task = {"params": _loop("rk4", 1e-3).model.parameter_set.as_dict(
        _loop("rk4", 1e-3).p_plant), "q0": [-0.3, -1.2], "duration": 0.02}
    task["params"] = {k: float(v) for k, v in task["params"].items()}
    if user_wait._mujoco_version():
        command = [sys.executable, mujoco_finger.__file__, json.dumps(task)]
    else:
        command = [sys.executable, "-c", "print('{}')"]
    out = user_wait._timed(command)
    assert out["wall_s"] > 0 and out["maxrss_mb"] > 0
    json.loads(out["stdout"])
    with pytest.raises(RuntimeError, match="exited 3"):
        user_wait._timed([sys.executable, "-c", "raise SystemExit(3)"])


def test_user_wait_counts_are_checked_before_anything_runs(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--user-wait", "--repeats", "0"])
    assert exit_.value.code == 2
    assert "--repeats: expected a count >= 1, got 0" in capsys.readouterr().err
