"""What the plots say, checked on the figures' artists rather than their pixels."""

import json
import warnings

import numpy as np
import pandas as pd
import pytest

from itsense_cosim import simulate
from itsense_cosim.scenarios import load_scenario
from itsense_cosim.scenarios.results import SimulationResult, scenario_overrides


@pytest.fixture(scope="module")
def run():
    """A short run of the paper's cylinder with two overrides."""
    return simulate("cylinder_38mm", duration=1.5, **{"sensor.seed": 3})


def test_title_names_the_scenario_and_the_overrides(run):
    assert scenario_overrides(run.scenario) == ["duration=1.5", "sensor.seed=3"]
    for plot in (run.plot_contacts, run.plot_normal_force, run.plot_slip_speed,
                 run.plot_estimates):
        title = plot().axes[0].get_title()
        assert title.startswith("cylinder_38mm: ")
        assert title.endswith("duration=1.5, sensor.seed=3")


def test_radius_rule_shows_the_moved_position():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the ScenarioNote saying where the object moved
        sc = load_scenario("cylinder_38mm", {"object.radius": 0.025})
    changed = scenario_overrides(sc)
    assert changed[0] == "object.radius=0.025"
    assert any(c.startswith("object.position=") for c in changed)
    assert scenario_overrides(load_scenario("cylinder_38mm")) == []


def test_contacts_zoom_on_the_explored_arc_and_overlay_the_fit(run):
    ax = run.plot_contacts().axes[0]
    ts = run.timeseries[run.timeseries["contact_valid"] > 0.5]
    x, y = ts["sensed_contact_point_x"] * 1e3, ts["sensed_contact_point_y"] * 1e3
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert x0 <= x.min() and x.max() <= x1 and y0 <= y.min() and y.max() <= y1
    # Zoomed: much narrower than the 38 mm cross-section drawn whole.
    assert x1 - x0 < 30
    labels = ax.get_legend_handles_labels()[1]
    assert "true cross-section" in labels
    assert any(label.startswith("batch lsq fit") for label in labels)
    assert "lsq R = " in ax.get_title()


def test_contacts_overlay_the_online_estimate_the_summary_reports():
    """The drawn online estimate is the summary's: the circle ``r^T A r + 2 b^T r + c = 0``
    (A = a I) has centre ``-A^-1 b`` and radius ``sqrt((m^T A m - c) / a)``, which is the
    summary's estimated radius."""
    run = simulate("cylinder_38mm", duration=4.0, progress=False)
    a, b, c = run.estimated_form
    centre = -np.linalg.solve(a, b)
    radius = np.sqrt((centre @ a @ centre - c) / a[0, 0])
    assert radius == pytest.approx(run.summary["estimated_radius_m"], rel=1e-9)
    labels = run.plot_contacts().axes[0].get_legend_handles_labels()[1]
    assert f"lsq online estimate (R = {radius * 1e3:.2f} mm)" in labels


def test_sensed_force_is_drawn_over_the_true_one(run):
    lines = {line.get_label(): line for line in run.plot_normal_force().axes[0].get_lines()}
    sensed, true = lines["IT sensed"], lines["true"]
    assert sensed.get_zorder() > true.get_zorder()
    assert sensed.get_color() != true.get_color()
    assert sensed.get_linewidth() < true.get_linewidth()


def test_slip_speed_says_what_commanded_is(run):
    labels = run.plot_slip_speed().axes[0].get_legend_handles_labels()[1]
    assert "material slip speed (true)" in labels
    assert any("commanded contact-point speed" in label and "control.tangential_speed"
               in label for label in labels)
    assert any(label.startswith("mean while exploring") for label in labels)


def test_estimates_on_symlog_with_batch_fits(run):
    ax = run.plot_estimates().axes[0]
    assert ax.get_yscale() == "symlog"
    labels = ax.get_legend_handles_labels()[1]
    assert {"paper", "gradient", "lsq"} <= set(labels)
    assert "batch_lsq (one fit of all contacts)" in labels
    # Each tick labelled with its value as a plain number (no mathtext to parse).
    ticks = [(label.get_position()[1], label.get_text()) for label in ax.get_yticklabels()]
    assert len(ticks) >= 3 and all(float(text) == value for value, text in ticks), ticks
    # Every estimate lies inside the axis: none hidden off scale.
    radius = run.estimates["radius"].dropna() * 1e3
    low, high = ax.get_ylim()
    assert low <= radius.min() and radius.max() <= high


def _synthetic_3d():
    """A spatial result without a run: contacts along an arc of sphere_3d's sphere."""
    sc = load_scenario("sphere_3d")
    centre, radius = np.array([0.051, -0.098, 0.0]), 0.025
    a = np.linspace(-0.3, 0.3, 200)
    normal = np.stack([np.sin(a), np.cos(a), 0.3 * np.sin(2 * a)], axis=1)
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    point = centre + radius * normal
    columns = {"time": np.arange(200) * 1e-3, "contact_valid": np.ones(200),
               "phase": np.full(200, 2.0), "true_slip_speed": np.zeros(200),
               "true_normal_force": np.ones(200), "sensed_normal_force": np.ones(200)}
    for k, axis in enumerate("xyz"):
        columns[f"sensed_contact_point_{axis}"] = point[:, k]
        columns[f"true_contact_point_{axis}"] = point[:, k]
        columns[f"sensed_normal_{axis}"] = -normal[:, k]
    summary = {"finger_joints": 3, "object_position_m": list(centre),
               "estimator_method": "lsq", "estimator_shape": "sphere",
               "estimated_radius_m": radius, "true_radius_m": radius}
    return SimulationResult(pd.DataFrame(columns), {}, summary, sc)


def test_3d_contacts_have_an_equal_box_and_both_surfaces():
    ax = _synthetic_3d().plot_contacts().axes[0]
    spans = [np.ptp(lim) for lim in (ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d())]
    assert spans == pytest.approx([spans[0]] * 3)
    aspect = ax.get_box_aspect()
    assert aspect == pytest.approx([aspect[0]] * 3)
    labels = ax.get_legend_handles_labels()[1]
    assert "true surface" in labels and "batch lsq fit of the centroids" in labels


def _sweep_frame():
    """A sweep's table without running it: latency x compensation x two seeds."""
    rows = []
    for latency in (0.0, 0.005, 0.01):
        for comp in (False, True):
            for seed in (1, 2):
                over = {"sensor.latency": latency, "control.friction_compensation": comp,
                        "sensor.seed": seed}
                rows.append({"id": len(rows), "status": "ok", **over,
                             "overrides": json.dumps(over, sort_keys=True),
                             "stick_fraction": 0.1 * seed + latency,
                             "normal_force_rms_error_N": 0.01 * seed})
    return pd.DataFrame(rows)


def test_sweep_lines_have_units_booleans_and_what_they_average():
    from itsense_cosim.sweep.plot import sweep_figure

    plot = {"x": "sensor.latency", "y": ["stick_fraction", "normal_force_rms_error_N"],
            "hue": "control.friction_compensation", "logx": False}
    first, second = sweep_figure(_sweep_frame(), plot).axes
    assert first.get_xlabel() == "sensor.latency (s)"
    assert first.get_ylabel() == "stick_fraction (1)"
    assert second.get_ylabel() == "normal_force_rms_error_N (N)"
    assert first.get_legend_handles_labels()[1] == [
        "control.friction_compensation = false", "control.friction_compensation = true"]
    assert first.get_title() == "each point the mean over sensor.seed (2 values)"


def test_sweep_map_shows_booleans_as_in_the_sweep_file():
    from itsense_cosim.sweep.plot import map_figure

    heat = {"x": "sensor.latency", "y": "control.friction_compensation",
            "z": "stick_fraction", "rows": None, "columns": None}
    fig = map_figure(_sweep_frame(), heat)
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["false", "true"]
    assert ax.get_xlabel() == "sensor.latency (s)"
    assert ax.get_ylabel() == "control.friction_compensation"
    assert "sensor.seed (2 values)" in fig.get_suptitle()
    assert fig.axes[-1].get_ylabel() == "stick_fraction (1)"  # the colour bar
    assert "the mean over" in fig.get_suptitle()  # the statistic's default


def _random_frame(n=200):
    """A random design's table: every point its own force (0.3-3 N) and speed (0.5-10
    mm/s, log-uniform), compensation off and on; the metrics known functions of them."""
    rng = np.random.default_rng(3)
    force = rng.uniform(0.3, 3.0, n)
    speed = np.exp(rng.uniform(np.log(5e-4), np.log(1e-2), n))
    comp = np.arange(n) % 2 == 1
    rows = []
    for k in range(n):
        over = {"control.normal_force": force[k], "control.tangential_speed": speed[k],
                "control.friction_compensation": bool(comp[k])}
        rows.append({"id": k, "status": "ok", **over,
                     "overrides": json.dumps(over, sort_keys=True),
                     "normal_force_rms_error_N": 0.01 * force[k],
                     "normal_force_ringing_N": 1e-3 * force[k] * (1 + comp[k])})
    return pd.DataFrame(rows)


def test_a_random_designs_map_bins_its_keys_and_takes_the_worst_of_each_bin():
    """200 points, each of its own force and speed: each axis in MAX_LEVELS bins (the speed,
    spanning 20x, log-spaced), labelled by their ranges; a row of panels and a colour bar
    per metric; each cell the max of its points, which for these metrics (force times a
    constant) is the constant times the largest force in the cell."""
    from itsense_cosim.sweep.plot import MAX_LEVELS, map_figure

    frame = _random_frame()
    heat = {"x": "control.normal_force", "y": "control.tangential_speed",
            "z": ["normal_force_rms_error_N", "normal_force_ringing_N"], "rows": None,
            "columns": "control.friction_compensation", "statistic": "max"}
    fig = map_figure(frame, heat)
    panels = [ax for ax in fig.axes if ax.get_images()]
    colour_bars = [ax for ax in fig.axes if not ax.get_images()]
    assert len(panels) == 4
    assert [ax.get_ylabel() for ax in colour_bars] == ["normal_force_rms_error_N (N)",
                                                       "normal_force_ringing_N (N)"]
    labels = [t.get_text() for t in panels[0].get_xticklabels()]
    assert len(labels) == MAX_LEVELS and labels[0].startswith("0.3") and labels[-1].endswith("3")
    speeds = [t.get_text() for t in panels[0].get_yticklabels()]
    edges = [float(b) for b in speeds[0].split("-")] + [float(b) for b in speeds[1].split("-")]
    assert edges[1] / edges[0] == pytest.approx(edges[3] / edges[2], rel=0.05)  # log bins
    cells = panels[0].get_images()[0].get_array()
    off = frame[~frame["control.friction_compensation"]]
    assert np.nanmax(cells) == pytest.approx(0.01 * off["control.normal_force"].max())
    assert "control.normal_force in 8 bins" in fig.get_suptitle()
    assert "the max over" in fig.get_suptitle()


def test_a_random_designs_lines_are_bin_means_at_the_bin_centres():
    """The line plot of the same design: MAX_LEVELS points per line, at the bins' centres
    (within the swept range), each the mean of the metric over the bin: for a metric
    linear in the force, within half a bin of the centre's value."""
    from itsense_cosim.sweep.plot import MAX_LEVELS, sweep_figure

    frame = _random_frame()
    plot = {"x": "control.normal_force", "y": ["normal_force_rms_error_N"],
            "hue": "control.friction_compensation", "logx": False}
    (ax,) = sweep_figure(frame, plot).axes
    xs, ys = ax.get_lines()[0].get_data()
    assert len(xs) == MAX_LEVELS and 0.3 < xs.min() < xs.max() < 3.0
    force = frame["control.normal_force"][~frame["control.friction_compensation"]]
    half_bin = (force.max() - force.min()) / MAX_LEVELS / 2
    assert np.all(np.abs(ys / 0.01 - xs) <= half_bin * (1 + 1e-9))


def test_a_key_linked_to_a_shown_one_is_not_averaged_over():
    """Both joints' stiffness swept together (a linked key): against one of them, the
    title does not claim an average over the other."""
    from itsense_cosim.sweep.plot import sweep_figure

    frame = _sweep_frame()
    frame["plant.joint1_stiffness"] = frame["plant.joint2_stiffness"] = 30.0 + frame["id"] % 3
    frame["overrides"] = [json.dumps({**json.loads(o), "plant.joint1_stiffness": 1.0,
                                      "plant.joint2_stiffness": 1.0}) for o in frame["overrides"]]
    plot = {"x": "plant.joint2_stiffness", "y": ["stick_fraction"], "hue": None,
            "logx": False}
    title = sweep_figure(frame, plot).axes[0].get_title()
    assert "joint1" not in title and "sensor.seed" in title
