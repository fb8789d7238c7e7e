"""The console entry point, run as a user would: through a subprocess."""

import json
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pandas as pd
import pytest

from itsense_cosim import __version__
from itsense_cosim.scenarios.results import read_timeseries


def _run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "itsense_cosim.cli", *args],
                          capture_output=True, text=True, timeout=300, cwd=cwd)


def test_version():
    out = _run("--version")
    assert out.returncode == 0
    assert __version__ in out.stdout


def test_help_lists_commands():
    out = _run("--help")
    assert out.returncode == 0
    for command in ("run", "show", "keys", "demo", "sweep", "export-fmu"):
        assert command in out.stdout


def test_run_writes_timeseries_summary_and_plots(tmp_path):
    out = _run("run", "cylinder_38mm", "--out", str(tmp_path), "--set", "duration=0.4",
               "--set", "control.normal_force=1.2")
    assert out.returncode == 0, out.stderr
    frame, units = read_timeseries(tmp_path / "timeseries.parquet")
    assert frame.columns[0] == "time" and units["time"] == "s" and len(frame) == 400
    assert units["true_normal_force"] == "N" and units["tau_1"] == "N m"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["completed"] is True and summary["scenario"] == "cylinder_38mm"
    for name in ("contacts", "normal_force", "slip_speed"):
        assert (tmp_path / f"{name}.png").stat().st_size > 5000


def test_user_mistakes_exit_2_with_one_line_per_problem(tmp_path):
    out = _run("run", "cylinder_38mm", "--out", str(tmp_path), "--set", "object.radius=-1")
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "itsense-cosim: --set: object.radius: expected a number in m > 0, got -1"]
    assert "Traceback" not in out.stderr
    missing = _run("run", str(tmp_path / "nope.toml"))
    assert missing.returncode == 2 and "nope.toml: cannot read scenario file" in missing.stderr


def test_failed_simulation_exits_1_and_keeps_what_it_computed(tmp_path):
    out = _run("run", "cylinder_38mm", "--out", str(tmp_path), "--set", "duration=1",
               "--set", "plant.contact_stiffness=1e4", "--no-plots")
    assert out.returncode == 1
    assert "simulation failed: stopped at t = " in out.stderr and "penetrated" in out.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["completed"] is False and "penetrated" in summary["failure"]
    assert 0 < len(read_timeseries(tmp_path)[0]) < 1000


def test_python_m_and_dir_show_the_entry_points():
    """``python -m itsense_cosim`` runs the command; dir() lists the lazy entry points."""
    out = subprocess.run([sys.executable, "-m", "itsense_cosim", "--version"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and __version__ in out.stdout
    import itsense_cosim

    assert {"simulate", "load_scenario"} <= set(dir(itsense_cosim))


def test_help_lists_builtin_scenarios_and_export_choices():
    """``run --help`` names the built-ins; ``export-fmu --help`` says what --tip/--object take."""
    from itsense_cosim.scenarios import builtin_names

    out = _run("run", "--help")
    assert out.returncode == 0
    for name in builtin_names():
        assert f"  {name} " in out.stdout
    export = " ".join(_run("export-fmu", "--help").stdout.split())
    assert "fingertip surface" in export and "kind of object" in export


def _shown(*args):
    out = _run("show", "cylinder_38mm", *args)
    assert out.returncode == 0, out.stderr
    return tomllib.loads(out.stdout), out.stderr


def test_a_changed_radius_keeps_the_surface_under_the_fingertip():
    """The axis moves down by the change of radius, with a note; a set position is kept.

    The approach is -y. An explicit position or placement is left alone.
    """
    shown, note = _shown("--set", "object.radius=0.025")
    assert shown["object"]["position"] == pytest.approx([0.051, -0.098, 0.0], abs=1e-15)
    assert "object.position moved to" in note
    for extra in ("object.position=[0.05, -0.1, 0.0]", "object.placement=below_fingertip"):
        shown, note = _shown("--set", "object.radius=0.025", "--set", extra)
        assert note == ""
        expected = [0.05, -0.1, 0.0] if "position" in extra else [0.051, -0.092, 0.0]
        assert shown["object"]["position"] == expected


def test_readme_radius_example_runs(tmp_path):
    """The README's first example, which used to start the fingertip inside the cylinder."""
    out = _run("run", "cylinder_38mm", "--out", str(tmp_path), "--set", "object.radius=0.025",
               "--set", "duration=0.6", "--no-plots")
    assert out.returncode == 0, out.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["completed"] is True and summary["true_radius_m"] == 0.025


@pytest.mark.parametrize("name", ["cylinder_38mm", "sphere_3d"])
def test_show_prints_a_scenario_that_loads_back_the_same(tmp_path, name):
    """Every resolved key, as TOML that reads back to the same values."""
    from itsense_cosim.scenarios import load_scenario

    out = _run("show", name, "--set", "control.normal_force=1.5")
    assert out.returncode == 0, out.stderr
    path = tmp_path / "shown.toml"
    path.write_text(out.stdout)
    assert load_scenario(path).values == load_scenario(name, ["control.normal_force=1.5"]).values


def test_keys_lists_every_key_with_default_unit_and_range():
    """One ``key = value  [unit, range]`` line per schema key, then its description."""
    from itsense_cosim.scenarios import load_scenario
    from itsense_cosim.scenarios.schema import Section
    from itsense_cosim.scenarios.spec import scenario_schema

    out = _run("keys")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert "object.radius = 0.019  [m, > 0]" in lines
    assert "object.gap = 0.0003  [m, 0 to 0.05]" in lines
    assert 'object.placement = "position"  [one of "position", "below_fingertip"]' in lines
    keys = {line.split(" = ")[0] for line in lines if " = " in line and line[0] != " "}
    expected = set()
    for name, spec in scenario_schema().fields.items():
        expected |= {f"{name}.{key}" for key in spec.fields} if isinstance(spec, Section) \
            else {name}
    assert keys == expected
    spatial = _run("keys", "sphere_3d").stdout.splitlines()
    q0 = load_scenario("sphere_3d").values["finger"]["initial_joint_angles"]
    assert f"finger.initial_joint_angles = {list(q0)}  [3 values, rad]" in spatial
    assert all(len(line) <= 100 for line in lines + spatial)


def test_demo_table_fits_100_columns():
    """The longest built-in name and every column, with room to spare."""
    from itsense_cosim.cli import DEMO_SCENARIOS, _table

    summary = {"normal_force_rms_error_N": 0.0123, "stick_fraction": 0.5,
               "slip_speed_cv": 12.345, "radius_error_m": 1.23e-4, "wall_time_s": 123.45}
    table = _table([(name, summary) for name in DEMO_SCENARIOS] + [("x", {})])
    assert max(len(line) for line in table.splitlines()) <= 100
    assert table.splitlines()[-1].split() == ["x", "-", "-", "-", "-", "-"]


def test_export_fmu_names_carry_the_fmi_version(tmp_path):
    """FMI 2 and 3 exported to one folder (created if missing) do not overwrite each other."""
    folder = tmp_path / "new"
    for version in (2, 3):
        out = _run("export-fmu", "--fmi", str(version), "--out", str(folder))
        assert out.returncode == 0, out.stderr
    assert sorted(p.name for p in folder.iterdir()) == ["finger_sphere_cylinder_fmi2.fmu",
                                                        "finger_sphere_cylinder_fmi3.fmu"]


def _descendants(pid: int) -> set:
    """Process ids below ``pid`` (its sweep's forkserver and workers), from /proc."""
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue  # ended meanwhile
        # The command name, in parentheses, may hold spaces: the parent id follows it.
        parents[int(stat.parent.name)] = int(text.rsplit(")", 1)[1].split()[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier}
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, reaped by nobody yet, does not)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads processes from /proc")
def test_sigterm_stops_a_sweep_as_ctrl_c_does(tmp_path):
    """Six 2 s points on two workers: three native ones in one batch, three with the plant
    as an FMU (ten times slower) in the other. SIGTERM once the first batch is stored: exit
    143, one line, the finished points kept, and no worker left behind."""
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('scenario = "cylinder_38mm_fmu"\n[fixed]\nduration = 2.0\n[grid]\n'
                     '"simulation.plant" = ["native", "fmu"]\n"sensor.seed" = [1, 2, 3]\n')
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "itsense_cosim", "sweep", str(sweep),
                             "--out", str(out), "--workers", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 280
        while not list((out / "points").glob("part-*.parquet")):
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.2)
        workers = _descendants(proc.pid)
        assert len(workers) >= 2
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 143, stderr
    assert stderr.strip().splitlines()[-1] == (
        f"itsense-cosim: terminated; 3 finished points are kept in {out}: run the same "
        "command again to resume")
    from itsense_cosim.sweep import read_results

    kept = read_results(out)
    assert len(kept) == 3 and set(kept["status"]) == {"ok"}
    assert len(set(kept["simulation.plant"])) == 1
    deadline = time.monotonic() + 10  # the forkserver notices its parent's exit
    while [pid for pid in workers if _alive(pid)] and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [pid for pid in workers if _alive(pid)]


def test_a_sweep_with_a_failed_point_exits_1_unless_failures_are_allowed(tmp_path):
    """A link of 1 ng diverges: exit 1 naming the count and the table; --allow-failures
    exits 0 (here on the resume, which runs nothing and says so), --quiet prints no
    progress."""
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('scenario = "cylinder_38mm"\n[fixed]\nduration = 0.3\n[grid]\n'
                     '"plant.link2_mass+plant.link2_inertia_zz" = [[0.025, 3.3e-6], '
                     '[1e-9, 1e-14]]\n')
    out = tmp_path / "out"
    first = _run("sweep", str(sweep), "--out", str(out), "--executor", "serial", "--quiet")
    assert first.returncode == 1, first.stderr
    assert first.stderr.strip().splitlines() == [
        f"itsense-cosim: 1 of 2 points failed; their reasons are in the status and reason "
        f"columns of {out / 'results.csv'} (pass --allow-failures to exit 0)"]
    again = _run("sweep", str(sweep), "--out", str(out), "--executor", "serial",
                 "--allow-failures")
    assert again.returncode == 0, again.stderr
    assert again.stderr.strip().endswith(f"columns of {out / 'results.csv'}")
    assert "2 of them from an earlier run in this folder" in again.stdout
    assert "earlier run" not in first.stdout
    assert pd.read_csv(out / "results.csv")["status"].tolist() == ["ok", "failed"]


def test_sweep_set_adds_to_every_point_what_fixed_would(tmp_path):
    """``sweep --set`` gives the rows of the same sweep with the key in its [fixed] table;
    a key the design varies is refused with one line naming it (exit 2, nothing run)."""
    body = '[grid]\n"control.normal_force" = [0.8, 1.2]\n'
    plain = tmp_path / "plain.toml"
    plain.write_text(f'scenario = "cylinder_38mm"\n[fixed]\nduration = 0.7\n{body}')
    fixed = tmp_path / "fixed.toml"
    fixed.write_text('scenario = "cylinder_38mm"\n[fixed]\nduration = 0.7\n'
                     f'"model_error.link_lengths" = 0.02\n{body}')
    args = ("--executor", "serial", "--quiet")
    assert _run("sweep", str(plain), "--set", "model_error.link_lengths=0.02",
                "--out", str(tmp_path / "a"), *args).returncode == 0
    assert _run("sweep", str(fixed), "--out", str(tmp_path / "b"), *args).returncode == 0
    a, b = (pd.read_csv(tmp_path / name / "results.csv") for name in "ab")
    clock = ("elapsed_s", "worker", "finished_at", "wall_time_s", "real_time_factor")
    columns = [c for c in a.columns if c not in clock]
    pd.testing.assert_frame_equal(a[columns], b[columns])
    assert (a["status"] == "ok").all()
    refused = _run("sweep", str(plain), "--set", "control.normal_force=2",
                   "--out", str(tmp_path / "c"), *args)
    assert refused.returncode == 2
    assert refused.stderr.strip().splitlines() == [
        f"itsense-cosim: --set control.normal_force: varied by the [grid] of {plain}; only "
        "keys it does not vary can be set"]
    assert not (tmp_path / "c").exists()


def test_run_exports_the_wrench_that_sense_replays(tmp_path):
    """``run --export-bag --export-wrench-csv`` then ``sense`` of each: the replay finds the
    run's valid IT contacts (the same count), the bag and the CSV give the same contacts
    (the bag's nanosecond stamps round the time by at most 1 ns), and the cylinder's radius
    is estimated in the world frame from the exported sensor pose."""
    run = tmp_path / "run"
    done = _run("run", "cylinder_38mm", "--set", "duration=1", "--out", str(run), "--no-plots",
                "--quiet", "--export-bag", "--export-wrench-csv")
    assert done.returncode == 0, done.stderr
    tip = ["--tip", "sphere:radius=0.01,center=0.008,0,0", "--dim", "2", "--shape", "sphere",
           "--no-plots"]
    for log, extra in (("wrench.csv", []), ("wrench_bag", ["--pose-topic", "/ft_sensor/pose"])):
        done = _run("sense", str(run / log), "--out", str(tmp_path / log), *tip, *extra)
        assert done.returncode == 0, done.stderr
    ts = read_timeseries(run)[0]
    from_csv = pd.read_csv(tmp_path / "wrench.csv" / "contacts.csv")
    from_bag = pd.read_csv(tmp_path / "wrench_bag" / "contacts.csv")
    summary = json.loads((tmp_path / "wrench.csv" / "summary.json").read_text())
    assert summary["valid_contacts"] == int((ts["contact_valid"] > 0.5).sum()) > 500
    assert summary["frame"] == "world"
    assert abs(summary["estimated_radius_m"] - 0.019) < 1e-3
    assert (from_csv["time [s]"] - from_bag["time [s]"]).abs().max() <= 1e-9
    pd.testing.assert_frame_equal(from_csv.drop(columns="time [s]"),
                                  from_bag.drop(columns="time [s]"))
