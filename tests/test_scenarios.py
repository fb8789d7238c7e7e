"""Scenario files, the runner and the paper's experiments, end to end.

The stick-slip acceptance compares the two built-in scenarios that differ only in
control.friction_compensation; its thresholds are those of the closed-loop issue.
"""

import json
import re
import warnings

import numpy as np
import pandas as pd
import pytest

from itsense_cosim import simulate
from itsense_cosim.errors import ScenarioError, SimulationError
from itsense_cosim.scenarios import builtin_names, load_scenario
from itsense_cosim.scenarios.results import read_timeseries

BUILTIN = ["cylinder_38mm", "stick_slip_uncompensated", "stick_slip_compensated"]


@pytest.fixture(scope="module")
def stick_slip():
    return {name: simulate(name) for name in ("stick_slip_uncompensated",
                                              "stick_slip_compensated")}


def test_builtin_scenarios_load():
    assert set(BUILTIN) <= set(builtin_names())
    for name in BUILTIN:
        sc = load_scenario(name)
        assert sc.name == name
        assert sc.get("object.radius") == pytest.approx(0.019)


def test_keys_that_must_exist_for_outside_variation():
    sc = load_scenario("cylinder_38mm", ["duration=2", "object.radius=0.025",
                                         "control.friction_compensation=true",
                                         "control.normal_force='1500 mN'", "sensor.seed=7"])
    assert sc.get("duration") == 2.0
    assert sc.get("object.radius") == 0.025
    assert sc.get("control.friction_compensation") is True
    assert sc.get("control.normal_force") == pytest.approx(1.5)
    assert sc.get("sensor.seed") == 7


@pytest.mark.parametrize("text, fragment", [
    ("durration = 3\n", "bad.toml: durration: unknown key"),
    ("[object]\nradius = -0.01\n", "bad.toml: object.radius: expected a number in m > 0"),
    ("[object]\nradius = '19'\n", "bad.toml: object.radius: '19' is a string without a unit"),
    ("[control]\nfriction_compensation = 1\n",
     "bad.toml: control.friction_compensation: expected true or false"),
    ("[plant]\njoint1_stiffness = -5\n", "bad.toml: plant.joint1_stiffness: expected"),
    ("[sensor]\nseed = 'x'\n", "bad.toml: sensor.seed: expected an integer"),
    ("duration = \n", "bad.toml: not valid TOML"),
])
def test_schema_errors_name_file_key_and_expectation(tmp_path, text, fragment):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert fragment in str(err.value).replace(str(tmp_path) + "/", "")


def test_override_errors_name_the_override():
    with pytest.raises(ScenarioError, match=r"^--set: object\.radiuss: unknown key"):
        load_scenario("cylinder_38mm", ["object.radiuss=1"])
    with pytest.raises(ScenarioError, match="expected KEY=VALUE"):
        load_scenario("cylinder_38mm", ["object.radius"])


def test_simulate_records_si_signals_and_summary():
    result = simulate("cylinder_38mm", duration=0.5, **{"sensor.seed": 3})
    ts = result.timeseries
    assert isinstance(ts, pd.DataFrame) and len(ts) == 500
    for col in ("time", "phase", "true_normal_force", "sensed_normal_force", "tau_1",
                "true_slip_speed", "sensed_contact_point_x"):
        assert col in ts and result.units[col]
    assert result.units["true_normal_force"] == "N" and result.units["time"] == "s"
    for key in ("normal_force_rms_error_N", "normal_force_max_error_N", "stick_fraction",
                "slip_speed_cv", "sim_time_s", "wall_time_s", "real_time_factor",
                "estimated_radius_m", "radius_error_m"):
        assert key in result.summary


def test_a_run_keeps_blas_to_one_thread_and_gives_the_threads_back(monkeypatch):
    """While a run's estimators and batch fits compute, BLAS has one thread (its splitting
    of their tall, thin products over busy cores made them 50 times slower); afterwards the
    caller's setting is back, also after a failed run."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from itsense_cosim.scenarios import reconstruction

    def blas_threads():
        return {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}

    seen = []
    fit = reconstruction.fit_quadrics

    def watched(*args, **kwargs):
        seen.append(blas_threads())
        return fit(*args, **kwargs)

    monkeypatch.setattr(reconstruction, "fit_quadrics", watched)
    with threadpool_limits(limits=2, user_api="blas"):
        simulate("cylinder_38mm", duration=0.3)
        assert seen and all(threads == {1} for threads in seen)
        assert blas_threads() == {2}
        with pytest.raises(SimulationError):
            simulate("cylinder_38mm", duration=1.0, **{"plant.contact_stiffness": 1e4})
        assert blas_threads() == {2}


def test_summary_says_where_a_placed_object_is():
    """object.placement = below_fingertip moves a larger cylinder down by the extra radius:
    its axis is 6 mm lower for a 25 mm radius than for the 19 mm of the default."""
    small = simulate("cylinder_38mm", duration=0.05, **{"object.placement": "below_fingertip"})
    large = simulate("cylinder_38mm", duration=0.05, **{"object.placement": "below_fingertip",
                                                         "object.radius": 0.025})
    dy = large.summary["object_position_m"][1] - small.summary["object_position_m"][1]
    assert dy == pytest.approx(-0.006, abs=1e-12)


def test_same_seed_same_run_other_seed_other_noise():
    a = simulate("cylinder_38mm", duration=0.3)
    b = simulate("cylinder_38mm", duration=0.3)
    c = simulate("cylinder_38mm", duration=0.3, **{"sensor.seed": 99})
    pd.testing.assert_frame_equal(a.timeseries, b.timeseries)
    assert not np.allclose(a.timeseries["measured_force_y"], c.timeseries["measured_force_y"])


def test_stick_slip_without_compensation(stick_slip):
    """The issue's threshold: the uncompensated finger sticks at least 20 % of the time."""
    assert stick_slip["stick_slip_uncompensated"].summary["stick_fraction"] >= 0.2


@pytest.fixture(scope="module")
def stick_slip_seeds():
    """Summaries of both stick-slip scenarios over sensor seeds 1-8: the same finger and
    controller, eight realisations of the sensor noise."""
    return {name: [simulate(name, **{"sensor.seed": seed}).summary for seed in range(1, 9)]
            for name in ("stick_slip_uncompensated", "stick_slip_compensated")}


def test_compensation_removes_stick_slip(stick_slip_seeds):
    """The closed-loop issue's targets, compensated against uncompensated (same physics, the
    robust controller) over eight noise realisations: the uncompensated finger sticks at
    least 20 % of the time in every run, with a normal-force RMS error within 8 % of f_d
    (stick-slip's breakaways jolt the force); the compensated one sticks under 2 % on
    average, with a slip-speed CV at least 5 times lower and a normal-force RMS error within
    3 % of f_d in every run (the built-in scenarios' limit with compensation)."""
    off = stick_slip_seeds["stick_slip_uncompensated"]
    on = stick_slip_seeds["stick_slip_compensated"]
    ratios = [a["slip_speed_cv"] / b["slip_speed_cv"] for a, b in zip(off, on, strict=True)]
    assert min(a["stick_fraction"] for a in off) >= 0.2
    assert max(a["normal_force_rms_error_N"] for a in off) <= 0.08 * 1.0
    assert np.mean([b["stick_fraction"] for b in on]) <= 0.02 and np.mean(ratios) >= 5
    assert max(b["normal_force_rms_error_N"] for b in on) <= 0.03 * 1.0


def test_exploration_follows_the_cylinder(stick_slip):
    """Ground truth: the contact stays on the 19 mm cylinder (penetration below 0.2 mm, the
    Hertz depth at 1 N being 0.1 mm), and the IT contact centroids sit on the true contact
    points (the deepest point of the undeformed tip, radius 19 mm minus the penetration)
    within the Nano17 noise: median 0.05 mm, worst 0.3 mm."""
    ts = stick_slip["stick_slip_compensated"].timeseries
    explore = ts[ts["phase"] >= 2]
    assert explore["penetration"].between(0.0, 2e-4).all()
    valid = explore[explore["contact_valid"] > 0.5]
    err = np.hypot(valid["sensed_contact_point_x"] - valid["true_contact_point_x"],
                   valid["sensed_contact_point_y"] - valid["true_contact_point_y"])
    assert np.median(err) < 5e-5 and err.max() < 3e-4
    centre = np.array([0.051, -0.092])
    r = np.hypot(valid["true_contact_point_x"] - centre[0],
                 valid["true_contact_point_y"] - centre[1])
    np.testing.assert_allclose(r, 0.019 - valid["penetration"], atol=1e-9)


def test_failure_stops_with_time_reason_and_partial_result():
    """A contact far too soft for the pressing force: the tip sinks beyond the contact
    model's validity and the run stops, keeping what it computed."""
    with pytest.raises(SimulationError) as err:
        simulate("cylinder_38mm", duration=1.0, **{"plant.contact_stiffness": 1e4})
    exc = err.value
    assert 0.0 < exc.time < 1.0
    assert "penetrated" in exc.reason
    partial = exc.partial
    assert len(partial.timeseries) == round(exc.time / 1e-3)
    assert partial.summary["completed"] is False


def test_save_writes_units_in_header_and_json(tmp_path):
    result = simulate("cylinder_38mm", duration=0.3)
    written = result.save(tmp_path)
    assert written["timeseries"] == tmp_path / "timeseries.parquet"
    frame, units = read_timeseries(tmp_path)
    assert frame.columns[0] == "time" and units["time"] == "s"
    assert units["true_normal_force"] == "N"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["sim_time_s"] == pytest.approx(0.299)
    assert {"contacts", "normal_force", "slip_speed"} <= set(written)
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind


def _same(a, b) -> bool:
    """Equal, NaN equal to NaN, through dicts and lists."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and np.isnan(a):
        return isinstance(b, float) and np.isnan(b)
    return a == b


def test_time_series_equals_the_frame_of_the_recorded_rows():
    """Compared with the DataFrame of the recorded rows with the time inserted first and the
    slip speed appended (as the result was assembled before the run recorded it column by
    column), and with summarise() reading that DataFrame: the same columns, dtypes and
    numbers, bit for bit. make_result of the rows (the co-simulated plant's path) gives the
    same time series."""
    from itsense_cosim.scenarios.loop import build_loop
    from itsense_cosim.scenarios.metrics import summarise
    from itsense_cosim.scenarios.reconstruction import Reconstruction
    from itsense_cosim.scenarios.recording import make_result

    result = simulate("cylinder_38mm", duration=0.6)
    loop = build_loop(result.scenario)
    names = [c[0] for c in loop.columns]
    data = result.timeseries[names].to_numpy()
    want = pd.DataFrame(data, columns=names)
    want.insert(0, "time", np.arange(len(want)) * loop.period)
    want["true_slip_speed"] = np.sqrt(sum(want[f"true_slip_velocity_{a}"] ** 2 for a in "xyz"))
    pd.testing.assert_frame_equal(result.timeseries, want, check_exact=True)
    metrics = summarise(want, 1.0, 0.002, result.summary["wall_time_s"])
    assert _same({k: result.summary[k] for k in metrics}, metrics)
    tracker = Reconstruction.for_loop(loop)
    tracker.update(data, loop.columns, want["time"].to_numpy())
    again = make_result(loop, data, 0.1, tracker, "")
    pd.testing.assert_frame_equal(again.timeseries, want, check_exact=True)
    assert again.units == result.units


def test_estimates_history_equals_the_frame_built_row_by_row():
    """Compared with the DataFrame of one (step, time, method, radius) tuple per record and
    method, as history() built it before: equal with the same dtypes; and without records,
    the columns without rows, untyped, as before."""
    from itsense_cosim.scenarios.loop import build_loop
    from itsense_cosim.scenarios.reconstruction import Reconstruction

    loop = build_loop(load_scenario("cylinder_38mm"))
    tracker = Reconstruction.for_loop(loop)
    columns = ["step", "time", "method", "radius"]
    pd.testing.assert_frame_equal(tracker.history(), pd.DataFrame([], columns=columns))
    result = simulate("cylinder_38mm", duration=0.6)
    data = result.timeseries[[c[0] for c in loop.columns]].to_numpy()
    tracker.update(data, loop.columns, result.timeseries["time"].to_numpy())
    radii = np.stack([est.recorded_radii() for est in tracker.estimators.values()], axis=-1)
    rows = [(step, time, method, radius)
            for (step, time), row in zip(tracker._records, radii.tolist(), strict=True)
            for method, radius in zip(tracker.estimators, row, strict=True)]
    got, want = tracker.history(), pd.DataFrame(rows, columns=columns)
    assert len(got) == 5 * len(tracker._records) > 0
    pd.testing.assert_frame_equal(got, want, check_exact=True)
    assert list(got.dtypes) == list(want.dtypes)


def test_a_changed_radius_keeps_the_surface_under_the_fingertip_in_the_library():
    """load_scenario, with_overrides and so simulate and sweeps move the cylinder's axis down
    the approach (-y) by the change of radius, with a ScenarioNote; as the CLI does."""
    from itsense_cosim.scenarios import ScenarioNote

    with pytest.warns(ScenarioNote, match=r"object\.position moved to \[0\.051, -0\.098, 0\]"):
        sc = load_scenario("cylinder_38mm", {"object.radius": 0.025})
    assert sc.get("object.position") == pytest.approx((0.051, -0.098, 0.0), abs=1e-15)
    assert sc.raw["object"]["position"] == list(sc.get("object.position"))
    with pytest.warns(ScenarioNote):
        back = sc.with_overrides({"object.radius": 0.019})
    assert back.get("object.position") == pytest.approx((0.051, -0.092, 0.0), abs=1e-15)
    kept = {"object.position": [0.05, -0.1, 0.0]}, {"object.placement": "below_fingertip"}
    for extra in kept:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            sc = load_scenario("cylinder_38mm", {"object.radius": 0.025, **extra})
        assert sc.get("object.position") == ((0.05, -0.1, 0.0) if "object.position" in extra
                                             else (0.051, -0.092, 0.0))


def test_a_radius_override_validates_the_scenario_once(monkeypatch):
    """One validation per load, and at most one schema and one look at the file's folder
    (none once a schema of that finger is kept); the moved scenario equals the reference of
    the file loaded with that position given explicitly (validated as any override, nothing
    moved)."""
    import itsense_cosim.scenarios.scenario as scenario

    calls = {"validate": 0, "scenario_folder": 0}

    def counted(name):
        original = getattr(scenario, name)

        def wrapper(*args, **kwargs):
            calls[name] += 1
            return original(*args, **kwargs)
        monkeypatch.setattr(scenario, name, wrapper)

    for name in calls:
        counted(name)
    with pytest.warns(scenario.ScenarioNote):
        moved = load_scenario("cylinder_38mm", {"object.radius": 0.025})
    assert calls["validate"] == 1 and calls["scenario_folder"] <= 1
    monkeypatch.undo()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        given = load_scenario("cylinder_38mm", {"object.radius": 0.025,
                                                "object.position": moved.raw["object"]["position"]})
    assert moved.values == given.values
    assert moved.raw == given.raw


def test_a_kept_scenario_file_is_read_again_once_changed(tmp_path):
    """A file is parsed once while its time and size stay, and again once they change; what
    a load's overrides or its user change is not kept for the next load (compared with the
    values the file states)."""
    path = tmp_path / "short.toml"
    path.write_text('name = "short"\nduration = 0.5\n', encoding="utf-8")
    first = load_scenario(path, {"duration": 0.25})
    first.raw["duration"] = 7.0
    first.values["object"]["radius"] = 1.0
    again = load_scenario(path)
    assert (first.get("duration"), again.get("duration")) == (0.25, 0.5)
    assert again.raw == {"name": "short", "duration": 0.5}
    assert again.get("object.radius") != 1.0
    path.write_text('name = "short"\nduration = 0.75\n', encoding="utf-8")
    assert load_scenario(path).get("duration") == 0.75


def test_the_default_radius_leaves_the_scenario_as_it_was():
    """No move and no note when the radius is not changed: values, and so runs, are the
    same bit for bit."""
    default = load_scenario("cylinder_38mm")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        same = load_scenario("cylinder_38mm", {"object.radius": 0.019, "duration": 0.2})
        assert default.with_overrides({"duration": 0.2}).values == same.values
        assert load_scenario("sphere_3d", {"object.radius": 0.03}).get(
            "object.position") == load_scenario("sphere_3d").get("object.position")


def test_api_errors_name_the_key_not_set():
    """A value given in Python is named by its key; --set text keeps its --set."""
    with pytest.raises(ScenarioError) as err:
        simulate("cylinder_38mm", **{"object.radius": -1, "objct.radius": 1})
    assert sorted(str(err.value).splitlines()) == [
        "objct: unknown key (known keys here: control, description, duration, estimator, "
        "finger, model_error, name, object, plant, sensor, simulation)",
        "object.radius: expected a number in m > 0, got -1"]
    with pytest.raises(ScenarioError, match=r"^duration\.x: 'duration' is not a table$"):
        load_scenario("cylinder_38mm").with_overrides({"duration.x": 1})


def test_a_tip_starting_inside_the_object_names_the_keys_that_move_it():
    """The axis 2 mm up puts the tip 1.66 mm into the cylinder: one line naming the file and
    the three ways out, as the CLI prints it (exit 2)."""
    with pytest.raises(ScenarioError) as err:
        simulate("cylinder_38mm", duration=0.1, **{"object.position": [0.051, -0.090, 0.0]})
    message = str(err.value)
    assert message.startswith(f"{load_scenario('cylinder_38mm').source}: object: the fingertip "
                              "starts 1.66 mm inside the object at finger.initial_joint_angles "
                              "(at most 0.5 mm); move it with object.position")
    assert 'object.placement = "below_fingertip"' in message and "\n" not in message


def test_a_penetration_during_the_run_says_what_to_change():
    from itsense_cosim.scenarios.recording import penetration_failure

    assert penetration_failure(3e-3).endswith(
        "no longer valid; stiffen the contact (plant.contact_stiffness) or lower "
        "control.normal_force or control.approach_speed")


def test_a_result_and_a_scenario_show_a_short_repr():
    """One line: the scenario, the time simulated, the outcome and a few metrics."""
    result = simulate("cylinder_38mm", duration=0.8)
    text = repr(result)
    assert text.startswith("<SimulationResult cylinder_38mm: 0.799 s, completed, "
                           "normal_force_rms_error_N=")
    assert "stick_fraction=" in text and "\n" not in text and len(text) < 200
    assert repr(result.scenario) == (f"Scenario('cylinder_38mm', "
                                     f"source={result.scenario.source!r})")
    with pytest.raises(SimulationError) as err:
        simulate("cylinder_38mm", duration=1.0, **{"plant.contact_stiffness": 1e4})
    assert re.match(r"<SimulationResult cylinder_38mm: [\d.]+ s, failed: stopped at t = "
                    r"[\d.]+ s: the fingertip penetrated", repr(err.value.partial))


def test_progress_lines_every_few_seconds():
    """Off a terminal: a line at most every ``every`` seconds, with what remains."""
    import io

    from itsense_cosim.scenarios.progress import ProgressLines

    now, log = [0.0], io.StringIO()
    lines = ProgressLines(10000, "c38", "s simulated", 1e-3, every=5.0, file=log,
                          clock=lambda: now[0])
    now[0] = 2.0
    lines.update(2000)
    assert log.getvalue() == ""
    now[0] = 6.0
    lines.update(2000)
    now[0] = 130.0
    lines.set_postfix(failed=1)
    lines.update(6000)
    assert log.getvalue().splitlines() == [
        "c38: 4 of 10 s simulated (40 %), 6 s elapsed, about 9 s left",
        "c38: 10 of 10 s simulated (100 %; 1 failed), 2 min 10 s elapsed"]


def test_a_run_off_a_terminal_prints_progress_lines_unless_told_not_to(capsys, monkeypatch):
    from itsense_cosim.scenarios import progress

    monkeypatch.setattr(progress, "PROGRESS_SECONDS", 0.0)
    simulate("cylinder_38mm", duration=0.3)
    lines = capsys.readouterr().err.splitlines()
    assert lines and all(re.match(r"cylinder_38mm: [\d.]+ of 0\.3 s simulated \(\d+ %\), "
                                  r"\d+ s elapsed", line) for line in lines)
    simulate("cylinder_38mm", duration=0.3, progress=False)
    assert capsys.readouterr().err == ""
