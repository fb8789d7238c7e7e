"""The co-simulation master: FMUs and native blocks as units, against the native composed
loop, fmpy's own simulation, hand-worked Jacobi/Gauss-Seidel sequences; bad FMUs and graphs."""

import shutil
import tempfile
import zipfile
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from fmpy import simulate_fmu

from itsense_cosim.cosim import Block, Connection, Port, compose
from itsense_cosim.cosim.fmu_unit import FMUUnit
from itsense_cosim.cosim.master import BlockUnit, Master, check_connections
from itsense_cosim.errors import ParameterError
from itsense_cosim.fmi import ExportableModel, Variable, export_fmu
from itsense_cosim.fmi.plant_fmu import export_plant_fmu
from itsense_cosim.plant.block import plant_block
from itsense_cosim.plant.parameters import Parameter
from itsense_cosim.scenarios.loop import CONNECTIONS, Loop
from itsense_cosim.scenarios.loop_parameters import sensor_from
from itsense_cosim.scenarios.scenario import load_scenario
from itsense_cosim.sensing.sensor_block import sensor_block, sensor_parameters

SOURCES = Path(__file__).parent / "fmu_sources"
PERIOD = 1e-3  # s, control period of the default scenario


def _oscillator() -> ExportableModel:
    """x'' + 2 zeta w x' + w^2 x = w^2 u: a known linear ODE, explicit Euler as CS step."""
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", 1), ca.SX.sym("p", 2)
    w, zeta = p[0], p[1]
    xdot = ca.vertcat(x[1], w**2 * (u[0] - x[0]) - 2 * zeta * w * x[1])
    h = 1e-4
    io = ["x", "u", "p"]
    return ExportableModel(
        name="oscillator", rhs=ca.Function("rhs", [x, u, p], [xdot], io, ["xdot"]),
        outputs=ca.Function("outputs", [x, u, p], [x[0], x], io, ["position", "state"]),
        step=ca.Function("step", [x, u, p], [x + h * xdot], io, ["x_next"]), step_size=h,
        states=[Variable("x", "m", 0.01), Variable("v", "m/s")],
        inputs=[Variable("u", "m", 0.0)],
        parameters=[Variable("w", "rad/s", 30.0, min=0.0), Variable("zeta", "1", 0.1)],
        output_variables=[Variable("position", "m"), Variable("state", "m")],
    )


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("units")
    return {
        "plant": export_plant_fmu(folder / "plant.fmu", fmi_version=2, scheme="ros2"),
        "oscillator": export_fmu(_oscillator(), folder / "oscillator.fmu", fmi_version=3,
                                 stop_time=0.5, default_step=1e-3),
    }


@pytest.fixture(scope="module")
def controller_fmu(tmp_path_factory):
    builder = pytest.importorskip("pythonfmu3").FmuBuilder
    return builder.build_FMU(SOURCES / "joint_pd_controller.py",
                             dest=tmp_path_factory.mktemp("controller"))


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenario") / "noise_free.toml"
    # The plant FMU integrates with ROS2 (export_plant_fmu's default): so does this loop.
    path.write_text('duration = 0.3\n[sensor]\nnoise = false\n[simulation]\nscheme = "ros2"\n')
    return Loop(load_scenario(path))


def _native_run(block, x0, p, n, inputs=()):
    """A composed block's output and update Functions stepped in Python."""
    x, rows = np.asarray(x0, dtype=float), []
    for _ in range(n):
        ys = block.output(x, *inputs, p)
        ys = ys if isinstance(ys, (list, tuple)) else [ys]
        rows.append(np.concatenate([np.asarray(y).ravel() for y in ys]))
        x = np.asarray(block.update(x, *inputs, p)).ravel()
    return np.array(rows)


def _relative(got, want):
    return np.max(np.abs(got - want) / np.maximum(np.abs(want).max(axis=0), 1e-12))


def test_plant_fmu_with_native_sensor_and_controller_reproduces_the_native_loop(fmus, loop):
    """Plant as the exported FMU (CS, 10 substeps of 1e-4 s per 1 ms period) + the native
    sensor and hybrid controller blocks, run by the master, equal the runner's composed loop
    stepped in Python over 0.3 s (approach, contact, press), to 1e-6 relative per column."""
    model, nxp = loop.model, loop.model.nx
    sensor = sensor_block(loop.period, loop.scenario.values["sensor"]["max_latency"])
    p_sensor = sensor_parameters(sensor, sensor_from(loop.scenario),
                                 loop.scenario.values["sensor"]["latency"])
    start = dict(zip(model.parameter_names, loop.p_plant, strict=True))
    start |= dict(zip(model.state_names, loop.x0[:nxp], strict=True))
    units = [FMUUnit(fmus["plant"], name="plant", start_values=start, step_size=1e-4),
             BlockUnit(sensor, loop.period, p=p_sensor, x0=loop.x0[nxp:nxp + sensor.nx]),
             BlockUnit(loop.controller.block, loop.period,
                       p=loop.p[len(loop.p_plant) + p_sensor.size:],
                       x0=loop.x0[nxp + sensor.nx:])]
    master = Master(units, CONNECTIONS, loop.period, external={"sensor.noise": np.zeros(6)})
    try:
        result = master.run(300)
    finally:
        master.close()
    native = _native_run(loop.block, loop.x0, loop.p, 300, [np.zeros(6)])
    assert result.shape == (300, 1 + native.shape[1])
    assert result["plant_normal_force"].max() > 0.5  # contact was made
    assert result.attrs["units"]["plant_force_sensor_1"] == "N"
    assert np.allclose(result["time"], np.arange(300) * loop.period)
    assert _relative(result.drop(columns="time").to_numpy(), native) < 1e-6


def _pd_block(n: int = 2) -> Block:
    """The law of tests/fmu_sources/joint_pd_controller.py as a native CasADi block."""
    x = ca.SX.sym("x", n)  # previous angles
    force, torque, theta = ca.SX.sym("force", 3), ca.SX.sym("torque", 3), ca.SX.sym("theta", n)
    p = ca.SX.sym("p", 4 + 2 * n)
    kp, kd, kf, period = p[0], p[1], p[2], p[3]
    tau0, ref = p[4:4 + n], p[4 + n:4 + 2 * n]
    tau = tau0 + kp * (ref - theta) - kd * (theta - x) / period + kf * (force[0] + force[1])
    args, names = [x, force, torque, theta, p], ["x", "force", "torque", "theta", "p"]
    params = tuple(Parameter(name, "1", 0.0) for name in ("kp", "kd", "kf", "period",
                                                           *[f"tau0_{j}" for j in range(n)],
                                                           *[f"ref_{j}" for j in range(n)]))
    return Block("controller", (Port("force", 3, "N"), Port("torque", 3, "N m"),
                                Port("theta", n, "rad")),
                 (Port("tau", n, "N m"),), (Port("theta_prev", n, "rad"),), params,
                 ca.Function("o", args, [tau], names, ["tau"]),
                 ca.Function("u", args, [theta], names, ["x_next"]))


def test_pythonfmu3_controller_replaces_the_native_controller(controller_fmu, loop):
    """A third-party CS controller FMU (pythonfmu3, FMI 3, pure Python) in place of the same
    law as a native block: the master's loop equals the composed native loop, 1e-9."""
    model, nxp = loop.model, loop.model.nx
    plant = plant_block(model, PERIOD, 1e-4)
    sensor = sensor_block(PERIOD, 0.0)
    p_sensor = sensor_parameters(sensor, sensor_from(loop.scenario), 0.0)
    x0_plant = loop.x0[:nxp]
    theta0 = x0_plant[4:6]
    hold = model.holding_torque(x0_plant[:2], loop.p_plant)
    gains = {"kp": 0.5, "kd": 0.002, "kf": 0.01, "period": PERIOD}
    ref = theta0 + np.array([-0.05, -0.1])  # rad: presses the tip onto the cylinder
    start = gains | {f"tau0[{j + 1}]": hold[j] for j in range(2)}
    start |= {f"theta_ref[{j + 1}]": ref[j] for j in range(2)}
    start |= {f"theta0[{j + 1}]": theta0[j] for j in range(2)}
    p_ctrl = np.concatenate([list(gains.values()), hold, ref])
    controller = FMUUnit(controller_fmu, name="controller", start_values=start)
    assert [p.name for p in controller.inputs] == ["force", "torque", "theta"]
    units = [BlockUnit(plant, PERIOD, p=loop.p_plant, x0=x0_plant),
             BlockUnit(sensor, PERIOD, p=p_sensor), controller]
    master = Master(units, CONNECTIONS, PERIOD, external={"sensor.noise": np.zeros(6)},
                    algorithm="jacobi")
    try:
        result = master.run(200, record=["plant.q", "plant.normal_force", "controller.tau"])
    finally:
        master.close()
    native_block = _pd_block()
    composed = compose("loop", [plant, sensor, native_block], CONNECTIONS,
                       external=["sensor.noise"])
    x0 = np.concatenate([x0_plant, np.zeros(sensor.nx), theta0])
    native = _native_run(composed, x0, np.concatenate([loop.p_plant, p_sensor, p_ctrl]), 200,
                         [np.zeros(6)])
    names = [p.name for p in composed.outputs]
    offsets = np.cumsum([0] + [p.size for p in composed.outputs])
    pick = {n: native[:, offsets[i]:offsets[i + 1]] for i, n in enumerate(names)}
    want = np.hstack([pick["plant_q"], pick["plant_normal_force"], pick["controller_tau"]])
    assert want[:, 2].max() > 0.1  # N: the law does press on the object
    assert _relative(result.drop(columns="time").to_numpy(), want) < 1e-9


def test_master_runs_an_ode_fmu_like_fmpy(fmus):
    """A linear-oscillator FMU (FMI 3): the master's CS run equals fmpy's CS run exactly;
    its ME run (RK4 at 1e-4 s) matches fmpy's CVode (rtol 1e-10) to 1e-6 of the amplitude."""
    path = fmus["oscillator"]
    cs = FMUUnit(path, name="osc", step_size=1e-3)
    me = FMUUnit(path, name="osc", interface="ModelExchange", step_size=1e-4)
    reference = {
        "CoSimulation": simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=0.499,
                                     output_interval=1e-3, output=["x"]),
        "ModelExchange": simulate_fmu(str(path), fmi_type="ModelExchange", solver="CVode",
                                      stop_time=0.499, output_interval=1e-3,
                                      relative_tolerance=1e-10, output=["x"]),
    }
    for unit, tol in ((cs, 1e-14), (me, 1e-6)):
        master = Master([unit], [], 1e-3, external={"osc.u": [0.0]})
        try:
            got = master.run(500, record=["osc.position"])
        finally:
            master.close()
        want = reference[unit.interface]["x"]
        assert len(want) == len(got)
        assert np.max(np.abs(got["osc_position"].to_numpy() - want)) < tol * 0.01


def _counter(name: str, feedthrough: bool) -> Block:
    """x_{k+1} = x_k + 1 + u; output y = x (+ u with feedthrough)."""
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("p", 0)
    y = x + u if feedthrough else x
    names = ["x", "u", "p"]
    return Block(name, (Port("u", 1),), (Port("y", 1),), (Port("x", 1),), (),
                 ca.Function("o", [x, u, p], [y], names, ["y"]),
                 ca.Function("s", [x, u, p], [x + 1 + u], names, ["x_next"]),
                 feedthrough=feedthrough)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_jacobi_and_gauss_seidel_sequences(algorithm):
    """Two counters a -> b (b.u = a.y, a.u = 0): worked by hand, Jacobi gives b the value of
    a at t_k (b_k = k(k+1)/2), Gauss-Seidel the value after a's step (b_k = k(k+3)/2)."""
    a, b = _counter("a", False), _counter("b", False)
    master = Master([BlockUnit(a, 0.1), BlockUnit(b, 0.1)], [Connection("a.y", "b.u")], 0.1,
                    external={"a.u": [0.0]}, algorithm=algorithm)
    result = master.run(6)
    k = np.arange(6)
    want = k * (k + 1) / 2 if algorithm == "jacobi" else k * (k + 3) / 2
    assert np.array_equal(result["a_y"], k) and np.array_equal(result["b_y"], want)


@pytest.mark.parametrize("algorithm", ["jacobi", "jacobi-lagged"])
def test_lagged_jacobi_reads_feedthrough_outputs_with_their_previous_inputs(algorithm):
    """Counters a -> f -> c, f feeding through (y_f = x_f + u_f). Worked by hand: u_f(k) =
    k and x_f(k) = k(k+1)/2 either way; c reads y_f(k) = x_f(k) + k under Jacobi, but under
    the lagged algorithm, after the start, the output f had right after its step, with its
    previous input: u_c(k) = x_f(k) + k - 1 (libcosim's fixed-step algorithm)."""
    a, f, c = _counter("a", False), _counter("f", True), _counter("c", False)
    master = Master([BlockUnit(b, 0.1) for b in (a, f, c)],
                    [Connection("a.y", "f.u"), Connection("f.y", "c.u")], 0.1,
                    external={"a.u": [0.0]}, algorithm=algorithm)
    result = master.run(6)
    k = np.arange(6)
    u_c = k * (k + 1) / 2 + k - (algorithm == "jacobi-lagged") * (k > 0)
    x_c = np.concatenate([[0], np.cumsum(1 + u_c[:-1])])
    assert np.array_equal(result["a_y"], k) and np.array_equal(result["c_y"], x_c)


def test_multi_rate_substeps_and_feedthrough_order():
    """A 0.1 s block under a 0.3 s master takes three steps per macro step (y = 3k), and a
    feedthrough unit placed first still reads its driver's output at the same instant."""
    fast, sink = _counter("fast", False), _counter("sink", True)
    master = Master([BlockUnit(sink, 0.3), BlockUnit(fast, 0.1)],
                    [Connection("fast.y", "sink.u")], 0.3, external={"fast.u": [0.0]})
    result = master.run(4)
    assert np.array_equal(result["fast_y"], 3 * np.arange(4))
    # sink: y_k = x_k + 3k with x_{k+1} = x_k + 1 + 3k
    x = np.concatenate([[0], np.cumsum(1 + 3 * np.arange(3))])
    assert np.array_equal(result["sink_y"], x + 3 * np.arange(4))
    with pytest.raises(ParameterError, match="does not divide"):
        Master([BlockUnit(fast, 0.1)], [], 0.25, external={"fast.u": [0.0]})


def test_bad_graphs_are_reported_before_the_run(fmus):
    """Unknown units and ports, causality, sizes, units, double and missing drivers: one
    ParameterError listing each problem, naming the FMU's ports."""
    with FMUUnit(fmus["oscillator"], name="osc", step_size=1e-3) as osc:
        counter = BlockUnit(_counter("c", False), 1e-3)
        cases = [
            ([Connection("osc.position", "c.u")], ["osc.u"], "units 'm' and '1' differ"),
            ([Connection("osc.state", "c.u")], ["osc.u"], "sizes 2 and 1 differ"),
            ([Connection("osc.u", "c.u")], ["osc.u"], "osc.u is an input, not an output"),
            ([Connection("c.y", "osc.w")], ["c.u"], "osc.w is a parameter"),
            ([Connection("osc.speed", "c.u")], ["osc.u"], "no output 'speed'"),
            ([Connection("nobody.y", "c.u")], ["osc.u"], "no unit 'nobody'"),
            ([], ["osc.u"], "input c.u is not connected"),
            ([Connection("c.y", "c.u")], ["c.u", "osc.u"], "c.u is driven twice"),
        ]
        for connections, external, text in cases:
            with pytest.raises(ParameterError, match=text):
                check_connections([osc, counter], connections, external)
        loop_a, loop_b = _counter("a", True), _counter("b", True)
        with pytest.raises(ParameterError, match="algebraic loop"):
            check_connections([BlockUnit(loop_a, 1.0), BlockUnit(loop_b, 1.0)],
                              [Connection("a.y", "b.u"), Connection("b.y", "a.u")])
        with pytest.raises(ParameterError, match="unknown variable 'omega'"):
            FMUUnit(fmus["oscillator"], start_values={"omega": 2.0})


def _rewrite(source: Path, target: Path, edit) -> Path:
    with zipfile.ZipFile(source) as old, zipfile.ZipFile(target, "w") as new:
        for item in old.infolist():
            data = edit(item.filename, old.read(item.filename))
            if data is not None:
                new.writestr(item.filename, data)
    return target


def test_bad_fmus_give_clear_errors_and_leave_nothing_behind(fmus, tmp_path, monkeypatch):
    """Corrupt archive, missing binary, FMI 1.0, a path-traversal entry: a ParameterError
    naming the FMU and the problem; no temporary folder left, nothing written outside."""
    good = fmus["oscillator"]
    corrupt = tmp_path / "corrupt.fmu"
    corrupt.write_bytes(good.read_bytes()[: 2000])
    no_binary = _rewrite(good, tmp_path / "nobin.fmu",
                         lambda n, d: None if n.startswith("binaries/") else d)
    old = _rewrite(good, tmp_path / "old.fmu",
                   lambda n, d: d.replace(b'fmiVersion="3.0"', b'fmiVersion="1.0"')
                   if n == "modelDescription.xml" else d)
    evil = _rewrite(good, tmp_path / "evil.fmu", lambda n, d: d)
    with zipfile.ZipFile(evil, "a") as archive:
        archive.writestr("../escaped.txt", "outside")
    cases = [(corrupt, "corrupt"), (no_binary, "no binary for this platform"),
             (old, "unsupported FMI version '1.0'"), (evil, "outside the extraction folder"),
             (tmp_path / "missing.fmu", "no such file")]
    # Extraction folders go to a folder of the test's own: FMUs other processes run at the
    # same time (pytest -n) are not counted.
    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    before = set(temp.glob("itsense-fmu-unit-*"))
    work = tmp_path / "run"
    work.mkdir()
    for path, text in cases:
        with pytest.raises(ParameterError, match=text) as info:
            FMUUnit(path, workdir=work)
        assert path.name in str(info.value)
        with pytest.raises(ParameterError, match=text):
            FMUUnit(path)
    assert not (tmp_path.parent / "escaped.txt").exists()
    assert list(work.iterdir()) == []
    unit = FMUUnit(good, name="osc", workdir=work)
    assert [p.name for p in work.iterdir()] == ["osc"]
    unit.close()
    temporary = FMUUnit(good)
    folder = temporary._folder
    assert folder.is_dir()
    temporary.close()
    assert not folder.exists()
    assert set(temp.glob("itsense-fmu-unit-*")) == before
    shutil.rmtree(work)
