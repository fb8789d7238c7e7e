"""The 3-D view of a run: the page holds the figure plotly.js plays, with the expected frames
and traces, and what it draws is where the run had it.

References: the frame count is the formula of the view's contract; the links are checked
against the sensor origin and fingertip centre the compiled loop recorded; the object's
form against the numpy geometry classes built from the scenario's values with scipy's
rotations; the last estimate against the run's own online estimate at its end.
"""

import base64
import json
import math
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import itsense_cosim as it
from itsense_cosim.geometry import Cylinder, Ellipsoid
from itsense_cosim.view import FPS, MAX_CONTACTS, MAX_FRAMES, write_view
from itsense_cosim.view.page import FIGURE_ID
from itsense_cosim.view.poses import finger_poses
from itsense_cosim.view.scene import frame_rows

MOVING = ["finger links", "fingertip", "IT-sensed force (10 mm/N)", "IT contact centroids"]


@pytest.fixture(scope="module")
def planar():
    return it.simulate("cylinder_38mm", duration=1.0, progress=False)


@pytest.fixture(scope="module")
def spatial():
    return it.simulate("sphere_3d", duration=1.5, progress=False)


def read_figure(path) -> dict:
    """The figure JSON a view page embeds."""
    text = path.read_text(encoding="utf-8")
    found = re.search(rf'<script type="application/json" id="{FIGURE_ID}">(.*?)</script>',
                      text, re.S)
    return json.loads(found.group(1))


def decoded(spec) -> np.ndarray:
    """A plotly.js typed array (``dtype f4``, base64, optional shape) as numpy."""
    values = np.frombuffer(base64.b64decode(spec["bdata"]), dtype="<f4")
    shape = spec.get("shape")
    return values.reshape([int(n) for n in shape.split(",")]) if shape else values


def drawn_contacts(result) -> int:
    ts = result.timeseries
    valid = int(((ts["contact_valid"] > 0.5) & (ts["phase"] >= 1)).sum())
    return len(range(0, valid, max(1, math.ceil(valid / MAX_CONTACTS))))


@pytest.mark.parametrize("which, estimate", [("planar", "lsq"), ("spatial", "bias_compensated")])
def test_page_holds_every_frame_and_trace(which, estimate, request, tmp_path):
    result = request.getfixturevalue(which)
    path = write_view(result, tmp_path / "view.html")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["view.html"]  # no temporary left
    text = path.read_text(encoding="utf-8")
    assert "<script src" not in text and "plotly.js v" in text  # plotly.js is embedded
    figure = read_figure(path)
    time = result.timeseries["time"].to_numpy()
    frames = min(MAX_FRAMES, math.ceil((time[-1] - time[0]) * FPS - 1e-9) + 1)
    names = ["object (true)", *MOVING, f"{estimate} online estimate"]
    assert [trace["name"] for trace in figure["data"]] == names
    assert len(figure["frames"]) == frames == len(figure["layout"]["sliders"][0]["steps"])
    for frame in figure["frames"]:
        assert frame["traces"] == [1, 2, 3, 4, 5]
        assert [trace["name"] for trace in frame["data"]] == names[1:]
    counts = [np.isfinite(decoded(f["data"][3]["x"])).sum() for f in figure["frames"]]
    assert counts == sorted(counts) and counts[-1] == drawn_contacts(result)
    last = decoded(figure["frames"][-1]["data"][4]["z"])
    assert np.isfinite(last).any()  # the estimate is determined by the end


def test_plotly_accepts_the_figure(planar, tmp_path):
    """plotly's own schema validation of every trace, layout entry and frame."""
    go = pytest.importorskip("plotly.graph_objects")
    figure = read_figure(write_view(planar, tmp_path / "view.html", fps=5.0))
    go.Figure(figure)


def test_links_end_at_the_recorded_sensor_and_tip(planar, spatial):
    for result in (planar, spatial):
        ts = result.timeseries
        poses = finger_poses(result.scenario, result.summary)
        q = ts[[c for c in ts.columns if c.startswith("q_")]].to_numpy()[::50]
        points, rotations = poses.place(q)
        sensor = ts[[f"sensor_origin_{a}" for a in "xyz"]].to_numpy()[::50]
        centre = ts[[f"tip_center_{a}" for a in "xyz"]].to_numpy()[::50]
        offset = result.scenario.values["plant"].get("tip_offset", 0.008)
        # Both are double-precision evaluations of the same kinematics (0.1 m long): a
        # thousand round-offs of it at most.
        np.testing.assert_allclose(points[:, -1], sensor, rtol=0, atol=1e-13)
        np.testing.assert_allclose(points[:, -1] + rotations[:, :, 0] * offset, centre,
                                   rtol=0, atol=1e-13)


def _normalised(form) -> np.ndarray:
    a, b, c = form
    v = np.concatenate([np.ravel(a), b, [c]])
    return v / v[np.argmax(np.abs(v))]


@pytest.mark.parametrize("name", ["ellipsoid_3d", "cylinder_3d_tilted"])
def test_object_form_is_the_scenarios_object(name):
    sc = it.load_scenario(name)
    obj = sc.values["object"]
    rot = Rotation.from_euler("ZYX", obj.get("orientation") or (0, 0, 0)).as_matrix()
    summary = {"object_position_m": list(obj["position"])}
    if obj["kind"] == "ellipsoid":
        surface = Ellipsoid(obj["semi_axes"], obj["position"], rot)
    else:
        surface = Cylinder(obj["radius"], rot[:, 2], obj["position"])
    quadric = surface.as_quadric()
    expected = (quadric.Q, quadric.p, -1.0)
    form = finger_poses(sc, summary).object_form
    # Entries of order 1e3 1/m^2 from two evaluations of the same rotation: round-off.
    np.testing.assert_allclose(_normalised(form), _normalised(expected), rtol=0, atol=1e-12)


def test_last_estimate_lies_on_the_runs_online_estimate(planar, tmp_path):
    figure = read_figure(write_view(planar, tmp_path / "view.html"))
    trace = figure["frames"][-1]["data"][4]
    grid = np.stack([decoded(trace[a]) for a in "xyz"], axis=-1).reshape(-1, 3) * 1e-3
    a, b, c = planar.estimated_form
    r = grid[np.isfinite(grid).all(axis=1), :2]
    value = np.einsum("ni,ij,nj->n", r, a, r) + 2 * r @ b + c
    distance = np.abs(value) / np.linalg.norm(2 * (r @ a + b), axis=1)
    # The grid is stored as float32 mm: 2e-6 mm of rounding at 100 mm, 2e-9 m.
    assert distance.max() < 1e-8


def test_frames_follow_simulated_time_and_are_capped():
    time = np.arange(10001) * 1e-3
    rows = frame_rows(time, fps=25.0, max_frames=300)
    np.testing.assert_array_equal(rows, np.arange(251) * 40)
    capped = frame_rows(np.arange(20001) * 1e-3, fps=25.0, max_frames=300)
    assert len(capped) == 300 and capped[0] == 0 and capped[-1] == 20000
    assert (np.diff(capped) > 0).all()


def _sphere_replay():
    """A replayed log of noiseless contacts on a 30 mm sphere about the world origin: the
    fingertip (10 mm about (8, 0, 0) mm) rolls over a patch of it, the sensor posed so."""
    from itsense_cosim.geometry import Sphere
    from itsense_cosim.replay import WrenchLog, sense

    tip = Sphere(0.01, (0.008, 0.0, 0.0))
    n = 600
    u, v = np.linspace(-0.5, 0.5, n), 0.4 * np.sin(np.linspace(0, 6 * np.pi, n))
    normal_w = np.column_stack([np.sin(u), np.cos(u) * np.cos(v), np.cos(u) * np.sin(v)])
    n_s = -normal_w  # the sensor axes parallel to the world's
    point_s = tip.center + tip.radius * n_s
    origin = 0.03 * normal_w - point_s
    force = -1.0 * n_s + 0.2 * np.cross(n_s, [0.0, 0.0, 1.0])
    log = WrenchLog(np.arange(n) * 1e-3, force, np.cross(point_s, force), origin,
                    np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), "sphere.csv")
    return sense(log, tip, tare_time=0.0, estimator={"shape": "general"})


def test_replay_view_converges_on_the_logged_sphere(tmp_path):
    replay = _sphere_replay()
    figure = read_figure(write_view(replay, tmp_path / "replay.html", fps=100.0))
    assert [t["name"] for t in figure["data"]] == ["IT contact centroids",
                                                   "batch lsq fit of the contacts so far"]
    assert len(figure["frames"]) == 61  # 0.599 s at 100 frames/s and the end
    trace = figure["frames"][-1]["data"][1]
    grid = np.stack([decoded(trace[a]) for a in "xyz"], axis=-1).reshape(-1, 3) * 1e-3
    grid = grid[np.isfinite(grid).all(axis=1)]
    assert len(grid) > 100
    # Noiseless contacts: the fit is the sphere to round-off; float32 mm store 2e-9 m.
    np.testing.assert_allclose(np.linalg.norm(grid, axis=1), 0.03, rtol=0, atol=1e-8)


def test_view_refuses_what_is_not_a_result(tmp_path):
    from itsense_cosim.errors import ParameterError

    with pytest.raises(ParameterError, match="expected a SimulationResult or a ReplayResult"):
        write_view(object(), tmp_path / "view.html")


def test_run_view_and_the_results_view_write_the_same_page(planar, tmp_path):
    """``itsense-cosim run --view`` writes view.html beside the run's files, and
    ``SimulationResult.view`` writes the page of a result: frames at FPS of simulated time
    plus the last instant, as the page builder itself counts them."""
    from itsense_cosim.cli import main

    out = tmp_path / "run"
    assert main(["run", "cylinder_38mm", "--set", "duration=1.0", "--no-plots", "--view",
                 "--quiet", "--out", str(out)]) == 0
    from_cli = read_figure(out / "view.html")
    from_result = read_figure(planar.view(tmp_path / "planar.html"))
    assert len(from_cli["frames"]) == len(from_result["frames"]) == round(1.0 * FPS) + 1
    assert [t["name"] for t in from_cli["data"]] == [t["name"] for t in from_result["data"]]
