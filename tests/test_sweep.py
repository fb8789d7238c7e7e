"""Sweeps: designs, validation, the resumable table, and the local, Dask and serial executors.

The simulation results a sweep stores are compared with direct calls of ``simulate`` on the
same overrides, which is the independent reference here: a sweep must add nothing to a run
and lose nothing of it. A sweep steps its points in SIMD lanes, whose vector sin, cos and exp
differ from the scalar ones in the last bits, so the metrics agree to a relative 1e-6 over
these 0.4 s runs rather than exactly: the loop amplifies round-off (most at stick-slip
breakaways), and the radius fitted to the first 90 ms of contacts amplifies it to 3e-9.
"""

import itertools
import math
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from itsense_cosim.errors import ITSenseError, ParameterError, ScenarioError, SimulationError
from itsense_cosim.scenarios.scenario import SCENARIO_DIR, load_scenario
from itsense_cosim.scenarios.simulation import simulate
from itsense_cosim.sweep import (
    ResultStore,
    execute,
    load_sweep,
    read_results,
    run_sweep,
    sweep_from_dict,
)
from itsense_cosim.sweep import executors as executors_module

# A link of 1 ng and 1e-14 kg m^2 makes the plant so stiff that the fixed-step integration
# diverges within 0.1 s: the failing point of the grid. The other three complete.
GRID = {"plant.link2_mass": [0.025, 1e-9], "plant.link2_inertia_zz": [3.3e-6, 1e-14]}
FAILING = {"plant.link2_mass": 1e-9, "plant.link2_inertia_zz": 1e-14}
DURATION = 0.7  # s: exploration starts at about 0.31 s and the force window (0.5 s after the
#                first contact) at about 0.56 s, so the slip and force metrics exist
NOT_COMPARED = {"wall_time_s", "real_time_factor"}  # wall-clock dependent


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenario") / "t.toml"
    path.write_text(f'name = "t"\nduration = {DURATION}\n')
    return path


def _spec(scenario_file, **tables):
    raw = {"scenario": str(scenario_file), "grid": GRID, **tables}
    return sweep_from_dict(raw, source="test.toml")


@pytest.fixture(scope="module")
def direct(scenario_file):
    """(link mass, link inertia) -> summary, or the exception of a direct run."""
    out = {}
    for mass, inertia in itertools.product(*GRID.values()):
        overrides = {"plant.link2_mass": mass, "plant.link2_inertia_zz": inertia}
        try:
            out[(mass, inertia)] = simulate(scenario_file, progress=False, **overrides).summary
        except ITSenseError as exc:
            out[(mass, inertia)] = exc
    return out


def _check_against_direct(frame, direct):
    """Every row equals the direct run of its overrides."""
    assert len(frame) == len(direct)
    for _, row in frame.iterrows():
        reference = direct[(row["plant.link2_mass"], row["plant.link2_inertia_zz"])]
        if isinstance(reference, SimulationError):
            assert row["status"] == "failed"
            assert row["reason"] == reference.reason
            assert row["stopped_at_s"] == pytest.approx(reference.time)
            reference = reference.partial.summary
        elif isinstance(reference, ITSenseError):
            assert row["status"] == "failed"
            assert row["reason"] == f"{type(reference).__name__}: {reference}"
            continue
        else:
            assert row["status"] == "ok" and row["reason"] == ""
        for key, value in reference.items():
            if key in NOT_COMPARED or not isinstance(value, float):
                continue
            assert (math.isnan(value) and math.isnan(row[key])) \
                or row[key] == pytest.approx(value, rel=1e-6, abs=1e-15), key


# -- designs ---------------------------------------------------------------------------------

def test_grid_is_the_cartesian_product_last_key_fastest(scenario_file):
    """Compared with the product written out by hand."""
    spec = _spec(scenario_file, fixed={"duration": 0.2})
    assert spec.variations() == [
        {"plant.link2_mass": 0.025, "plant.link2_inertia_zz": 3.3e-6},
        {"plant.link2_mass": 0.025, "plant.link2_inertia_zz": 1e-14},
        {"plant.link2_mass": 1e-9, "plant.link2_inertia_zz": 3.3e-6},
        {"plant.link2_mass": 1e-9, "plant.link2_inertia_zz": 1e-14},
    ]
    plan = spec.plan()
    assert [p.overrides["duration"] for p in plan.points] == [0.2] * 4
    assert len({p.id for p in plan.points}) == 4


def test_nested_tables_are_dotted_keys(scenario_file):
    """``[grid.plant]`` and quoted dotted keys give the same points and ids."""
    nested = sweep_from_dict({"scenario": str(scenario_file),
                              "grid": {"plant": {"link2_mass": [0.02, 0.03]}}})
    dotted = sweep_from_dict({"scenario": str(scenario_file),
                              "grid": {"plant.link2_mass": [0.02, 0.03]}})
    assert [p.id for p in nested.plan().points] == [p.id for p in dotted.plan().points]


def test_random_design_is_reproducible_and_log_uniform(scenario_file):
    """Same seed, same points; log-uniform: half the samples below the geometric mean
    (a uniform draw on [1e-3, 10] would put 1 % there)."""
    raw = {"scenario": str(scenario_file),
           "random": {"samples": 400, "seed": 3,
                      "control.tangential_speed": {"low": 1e-3, "high": 10.0, "log": True},
                      "control.normal_force": {"low": 0.5, "high": 2.0},
                      "estimator.method": {"choices": ["gradient", "rls"]}}}
    first, again = sweep_from_dict(raw).variations(), sweep_from_dict(raw).variations()
    assert first == again
    raw["random"]["seed"] = 4
    assert sweep_from_dict(raw).variations() != first
    speed = np.array([v["control.tangential_speed"] for v in first])
    force = np.array([v["control.normal_force"] for v in first])
    assert speed.min() >= 1e-3 and speed.max() <= 10.0
    assert np.mean(speed < math.sqrt(1e-3 * 10.0)) == pytest.approx(0.5, abs=0.1)
    assert force.min() >= 0.5 and force.max() <= 2.0
    assert {v["estimator.method"] for v in first} == {"gradient", "rls"}


def test_ids_follow_the_overrides_and_the_scenario_content(tmp_path):
    """Ids are stable across plans, change with ``[fixed]`` and with the scenario file."""
    scenario = tmp_path / "s.toml"
    scenario.write_text("duration = 0.2\n")
    raw = {"scenario": "s.toml", "grid": {"control.normal_force": [1.0, 2.0]}}
    ids = [p.id for p in sweep_from_dict(raw, base_dir=tmp_path).plan().points]
    assert ids == [p.id for p in sweep_from_dict(raw, base_dir=tmp_path).plan().points]
    with_fixed = {**raw, "fixed": {"duration": 0.3}}
    assert not set(ids) & {p.id for p in sweep_from_dict(with_fixed, base_dir=tmp_path)
                           .plan().points}
    scenario.write_text("duration = 0.25\n")
    assert not set(ids) & {p.id for p in sweep_from_dict(raw, base_dir=tmp_path).plan().points}


@pytest.mark.parametrize(("raw", "names"), [
    ({"grid": {"duration": [0.1]}}, "scenario"),
    ({"scenario": "x", "grid": {"duration": [0.1]}, "typo": 1}, "typo"),
    ({"scenario": "x"}, "exactly one of [grid] or [random]"),
    ({"scenario": "x", "grid": {"duration": 0.1}}, "grid.duration"),
    ({"scenario": "x", "grid": {"duration": []}}, "grid.duration"),
    ({"scenario": "x", "fixed": {"duration": 1.0}, "grid": {"duration": [0.1]}}, "duration"),
    ({"scenario": "x", "random": {"samples": 0, "duration": {"low": 1, "high": 2}}},
     "random.samples"),
    ({"scenario": "x", "random": {"samples": 2, "duration": {"low": 2, "high": 1}}},
     "random.duration"),
    ({"scenario": "x", "random": {"samples": 2, "duration": {"low": 0, "high": 1,
                                                            "log": True}}}, "random.duration"),
    ({"scenario": "x", "random": {"samples": 2, "duration": {"choices": []}}},
     "random.duration"),
])
def test_malformed_sweep_names_file_and_key(raw, names):
    with pytest.raises(ScenarioError) as info:
        sweep_from_dict(raw, source="bad.toml")
    assert "bad.toml" in str(info.value) and names in str(info.value)


def test_invalid_point_fails_before_anything_runs(scenario_file, tmp_path):
    """An out-of-range value and an unknown key are reported with the sweep file, the table
    and the point, and no output folder is created."""
    raw = {"scenario": str(scenario_file), "fixed": {"plant.nope": 1.0},
           "grid": {"control.normal_force": [1.0, -1.0]}}
    with pytest.raises(ScenarioError) as info:
        run_sweep(sweep_from_dict(raw, source="bad.toml"), tmp_path / "out")
    assert "bad.toml: fixed.plant.nope: unknown key" in str(info.value)
    del raw["fixed"]
    with pytest.raises(ScenarioError) as info:
        run_sweep(sweep_from_dict(raw, source="bad.toml"), tmp_path / "out")
    message = str(info.value)
    assert message.startswith("bad.toml: grid.control.normal_force: expected")
    assert "(point 1: control.normal_force=-1.0)" in message
    assert not (tmp_path / "out").exists()


def test_sweep_file_resolves_scenario_relative_to_itself(tmp_path, scenario_file):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "t.toml").write_text(scenario_file.read_text())
    path = tmp_path / "sub" / "sweep.toml"
    path.write_text('scenario = "t.toml"\n[grid]\n"control.normal_force" = [1.0]\n')
    assert load_sweep(path).scenario == str(tmp_path / "sub" / "t.toml")
    path.write_text('scenario = "t.toml"\n[grid]\n"control.normal_force" = 1.0\n')
    with pytest.raises(ScenarioError, match="sweep.toml: grid.control.normal_force"):
        load_sweep(path)


def test_example_stick_slip_map():
    """The shipped map: 5 stiffnesses (both joints linked) x 4 speeds x 3 friction ratios x
    2 compensation settings over a built-in scenario, all valid, with its map table."""
    spec = load_sweep(SCENARIO_DIR / "sweeps" / "stick_slip_map.toml")
    assert spec.varied_keys == ("plant.joint1_stiffness", "plant.joint2_stiffness",
                                "control.tangential_speed", "plant.friction_mu_s",
                                "control.friction_compensation")
    plan = spec.plan()
    assert plan.scenario.name == "stick_slip_uncompensated"
    assert len(plan.points) == 5 * 4 * 3 * 2
    assert spec.map["z"] == ["stick_fraction"] and spec.map["rows"] == "plant.friction_mu_s"
    assert spec.map["statistic"] == "mean"


@pytest.mark.parametrize("table, names", [
    ({"x": "duration", "z": "stick_fraction"}, "map.y"),
    ({"x": "duration", "y": "object.radius", "z": 3}, "map.z"),
    ({"x": "duration", "y": "duration", "z": []}, "map.z"),
    ({"x": "duration", "y": "duration", "z": "m", "statistic": "median"}, "map.statistic"),
    ({"x": "duration", "y": "duration", "z": "stick_fraction", "rows": "plant.x"}, "map.rows"),
    ({"x": "duration", "y": "duration", "z": "m", "colour": "x"}, "map.colour"),
])
def test_malformed_map_table_names_the_key(table, names):
    raw = {"scenario": "x", "grid": {"duration": [0.1, 0.2]}, "map": table}
    with pytest.raises(ScenarioError, match=names):
        sweep_from_dict(raw, source="bad.toml")


# -- running -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def local_run(scenario_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    frame = run_sweep(_spec(scenario_file), out, executor="local", max_workers=2,
                      progress=False)
    return out, frame


def test_local_processes_match_direct_runs_and_record_the_failure(local_run, direct):
    """Process-pool rows equal direct ``simulate`` calls, the diverging point included."""
    out, frame = local_run
    _check_against_direct(frame, direct)
    assert list(frame["index"]) == [0, 1, 2, 3]
    failed = frame[frame["status"] == "failed"]
    assert len(failed) == 1
    assert failed.iloc[0]["plant.link2_mass"] == FAILING["plant.link2_mass"]
    assert "non-finite" in failed.iloc[0]["reason"]


def test_consolidated_csv_matches_parquet(local_run):
    out, frame = local_run
    parquet = pd.read_parquet(out / "results.parquet")
    csv = pd.read_csv(out / "results.csv", keep_default_na=False, na_values=[""])
    assert list(csv["id"]) == list(parquet["id"]) == list(frame["id"])
    for col in parquet.select_dtypes("number").columns:
        np.testing.assert_allclose(csv[col], parquet[col], rtol=1e-8, equal_nan=True)


def test_dask_local_cluster_and_existing_scheduler_match_local(scenario_file, local_run,
                                                               direct, tmp_path):
    """A LocalCluster started by the sweep, then an existing scheduler by its address."""
    from dask.distributed import LocalCluster

    frame = run_sweep(_spec(scenario_file), tmp_path / "own", executor="dask",
                      max_workers=2, progress=False)
    _check_against_direct(frame, direct)
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster:
        frame = run_sweep(_spec(scenario_file), tmp_path / "remote", executor="dask",
                          scheduler=cluster.scheduler_address, progress=False)
    _check_against_direct(frame, direct)
    assert list(frame["id"]) == list(local_run[1]["id"])


def _raw_ids(out):
    """Every stored row's id, before deduplication."""
    parts = ResultStore(out).parts()
    return pa.concat_tables([pq.read_table(p, columns=["id"]) for p in parts])["id"] \
        .to_pylist()


def test_resume_after_an_interruption(scenario_file, direct, tmp_path):
    """Interrupted after two points (Ctrl-C in the progress callback): the two are kept, the
    resume runs only the other two, and every point is stored exactly once."""
    spec = _spec(scenario_file)
    seen = []

    def interrupt(row, done, total):
        seen.append(row["id"])
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path, executor="serial", progress=interrupt)
    assert sorted(read_results(tmp_path)["id"]) == sorted(seen)
    resumed = []
    frame = run_sweep(spec, tmp_path, executor="serial",
                      progress=lambda row, done, total: resumed.append((row["id"], done)))
    ids = [p.id for p in spec.plan().points]
    assert not set(seen) & {pid for pid, _ in resumed}
    assert [done for _, done in resumed] == [3, 4]
    assert frame.attrs == {"resumed": 2, "set_aside": 0}
    assert list(frame["id"]) == ids
    assert sorted(_raw_ids(tmp_path)) == sorted(ids)
    _check_against_direct(frame, direct)


def test_another_version_of_the_code_runs_every_point_again(scenario_file, tmp_path,
                                                            monkeypatch):
    """A folder's rows computed by other code (here a changed digest of it) are not taken
    again: every point runs anew, and the rows of the old ids are counted as set aside."""
    from itsense_cosim.sweep import spec as spec_module

    first = run_sweep(_spec(scenario_file), tmp_path, executor="serial", progress=False)
    monkeypatch.setattr(spec_module, "source_digest", lambda: "another version")
    ran = []
    again = run_sweep(_spec(scenario_file), tmp_path, executor="serial",
                      progress=lambda row, done, total: ran.append(row["id"]))
    assert not set(first["id"]) & set(again["id"])
    assert sorted(ran) == sorted(again["id"]) and len(ran) == len(first)
    assert again.attrs == {"resumed": 0, "set_aside": len(first)}


def test_the_code_digest_covers_the_code_and_not_the_scenarios(tmp_path):
    """A copy of the package's code gives its digest; an edited comment in a module changes
    it; scenario files (hashed with each point) and byte code do not. Each digest is
    computed anew (the cached one is the running package's)."""
    import shutil
    from pathlib import Path

    import itsense_cosim
    from itsense_cosim.compiled.structures import source_digest

    digest = source_digest.__wrapped__
    copy = tmp_path / "itsense_cosim"
    shutil.copytree(Path(itsense_cosim.__file__).resolve().parent, copy,
                    ignore=shutil.ignore_patterns("__pycache__"))
    assert digest(copy) == source_digest()
    (copy / "extra.toml").write_text("duration = 1.0\n")
    (copy / "stale.pyc").write_bytes(b"\0")
    assert digest(copy) == source_digest()
    module = copy / "sweep" / "spec.py"
    module.write_text(module.read_text() + "# an edit\n")
    assert digest(copy) != source_digest()


def test_resume_after_the_process_is_killed(scenario_file, direct, tmp_path):
    """SIGKILL after the second point of a sweep writing every point at once: the resume
    runs the two others; a further resume runs nothing."""
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(textwrap.dedent(f"""
        scenario = "{scenario_file}"
        [grid]
        "plant.link2_mass" = {GRID["plant.link2_mass"]}
        "plant.link2_inertia_zz" = {GRID["plant.link2_inertia_zz"]}
    """))
    out = tmp_path / "out"
    script = textwrap.dedent(f"""
        import os, signal
        from itsense_cosim.sweep import run_sweep

        def kill(row, done, total):
            if done == 2:
                os.kill(os.getpid(), signal.SIGKILL)

        run_sweep({str(sweep)!r}, {str(out)!r}, executor="serial", progress=kill,
                  flush_seconds=0)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL
    assert len(_raw_ids(out)) == 2
    resumed = []
    frame = run_sweep(sweep, out, executor="serial",
                      progress=lambda row, done, total: resumed.append(row["id"]))
    assert len(resumed) == 2
    again = run_sweep(sweep, out, executor="serial",
                      progress=lambda row, done, total: resumed.append(row["id"]))
    assert len(resumed) == 2
    pd.testing.assert_frame_equal(frame, again)
    assert sorted(_raw_ids(out)) == sorted(frame["id"])
    _check_against_direct(frame, direct)
    assert os.path.isfile(out / "results.csv")


def test_unexpected_error_is_recorded_and_run_again(scenario_file, tmp_path, monkeypatch):
    """An unexpected exception gives an ``error`` row, which the resume runs again and
    replaces by its ``ok`` row; a ParameterError is a ``failed`` point, not run again."""
    spec = _spec(scenario_file)
    refused, target = spec.plan().points[:2]
    real = executors_module.build_loop

    def flaky(scenario):
        values = (scenario.get("plant.link2_mass"), scenario.get("plant.link2_inertia_zz"))
        if values == tuple(target.values.values()):
            raise MemoryError("out of memory")
        if values == tuple(refused.values.values()):
            raise ParameterError("q0: inside the object")
        return real(scenario)

    monkeypatch.setattr(executors_module, "build_loop", flaky)
    frame = run_sweep(spec, tmp_path, executor="serial", progress=False)
    error = frame[frame["status"] == "error"]
    assert list(error["id"]) == [target.id]
    assert error.iloc[0]["reason"] == "MemoryError: out of memory"
    assert frame.loc[frame["id"] == refused.id, "reason"].item() == \
        "ParameterError: q0: inside the object"
    assert frame.loc[frame["id"] == refused.id, "status"].item() == "failed"
    monkeypatch.setattr(executors_module, "build_loop", real)
    rerun = []
    frame = run_sweep(spec, tmp_path, executor="serial",
                      progress=lambda row, done, total: rerun.append(row["id"]))
    assert rerun == [target.id]
    assert frame.loc[frame["id"] == target.id, "status"].item() == "ok"
    assert sorted(_raw_ids(tmp_path)).count(target.id) == 2
    assert len(frame) == 4


def test_executor_arguments_are_checked(scenario_file):
    scenario = load_scenario(scenario_file)
    for kwargs, name in (({"executor": "cluster"}, "executor"),
                         ({"executor": "local", "scheduler": "tcp://x:1"}, "scheduler"),
                         ({"max_workers": 0}, "max_workers")):
        with pytest.raises(ParameterError, match=name), execute(scenario, [], **kwargs):
            pass


def test_points_run_in_threads_give_the_rows_they_give_one_after_the_other(
        scenario_file, tmp_path, monkeypatch):
    """A Dask worker runs as many tasks at once as it has threads: two points started
    together in threads, building and compiling their loop from nothing, give the metrics
    they give when run one after the other (CasADi's symbolic layer is not thread-safe, so a
    process runs one batch at a time)."""
    import threading

    from itsense_cosim.scenarios.loop import forget_structures

    plan = _spec(scenario_file).plan()
    points = [p for p in plan.points if p.values["plant.link2_mass"] == 0.025]
    monkeypatch.setenv("ITSENSE_CACHE", str(tmp_path))
    forget_structures()
    together = [None] * len(points)

    def run(k):
        together[k] = executors_module.run_points(plan.scenario, [points[k]])[0]

    threads = [threading.Thread(target=run, args=(k,)) for k in range(len(points))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    alone = [executors_module.run_points(plan.scenario, [p])[0] for p in points]
    for a, b in zip(alone, together, strict=True):
        assert a["status"] == b["status"] == "ok"
        for key in ("stick_fraction", "slip_speed_cv", "normal_force_rms_error_N"):
            assert a[key] == b[key], key


def test_a_row_does_not_depend_on_the_points_sharing_its_batch(scenario_file):
    """A point run alone and beside others in one batch's lanes gives the same bits: a
    resumed sweep, whose batches differ, gives the rows an uninterrupted one gives."""
    plan = _spec(scenario_file).plan()
    ok = [p for p in plan.points if p.values["plant.link2_mass"] == 0.025]
    alone = executors_module.run_points(plan.scenario, ok[:1])[0]
    together = executors_module.run_points(plan.scenario, list(reversed(plan.points)))
    beside = next(row for row in together if row["id"] == ok[0].id)
    for key in ("stick_fraction", "slip_speed_cv", "normal_force_rms_error_N",
                "estimated_radius_m"):
        assert alone[key] == beside[key], key


def test_a_varied_radius_moves_the_object_with_one_note_for_the_sweep():
    """Each point's object moves as load_scenario moves it; the plan says so once."""
    import warnings

    from itsense_cosim.scenarios import ScenarioNote

    spec = sweep_from_dict({"scenario": "cylinder_38mm",
                            "grid": {"object.radius": [0.019, 0.025, 0.03]}}, source="r.toml")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        plan = spec.plan()
    assert [str(w.message)[:32] for w in caught] == ["r.toml: 2 of 3 points move the o"]
    assert caught[0].category is ScenarioNote
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        expected = [load_scenario("cylinder_38mm", point.overrides) for point in plan.points]
        sc = [plan.scenario.with_overrides(point.overrides) for point in plan.points]
    assert [s.values for s in sc] == [s.values for s in expected]
    assert sc[2].get("object.position") == pytest.approx((0.051, -0.103, 0.0), abs=1e-15)


def test_a_sweep_off_a_terminal_prints_progress_lines(scenario_file, tmp_path, capsys,
                                                      monkeypatch):
    """One line per finished point here (every 0 s), with the failed count."""
    from itsense_cosim.scenarios import progress

    monkeypatch.setattr(progress, "PROGRESS_SECONDS", 0.0)
    run_sweep(_spec(scenario_file), tmp_path, executor="serial")
    lines = capsys.readouterr().err.splitlines()
    assert [line.split(" (")[0] for line in lines] == [f"test: {n} of 4 points"
                                                       for n in range(1, 5)]
    assert "; 1 failed)" in lines[-1]
    run_sweep(_spec(scenario_file), tmp_path / "quiet", executor="serial", progress=False)
    assert capsys.readouterr().err == ""
