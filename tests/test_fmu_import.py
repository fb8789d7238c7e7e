"""The FMU importer on small C FMUs built here (tests/fmu_sources/c_fmus.py), against
fmpy: time events, a state event, an early stop, every variable type, units from type
definitions; FMI 2 and 3, Model Exchange and Co-Simulation; broken archives and binaries,
interfaces out of scope."""

import os
import re
import shutil
import zipfile

import casadi as ca
import numpy as np
import pytest
from fmpy import simulate_fmu
from fmu_sources import c_fmus

from itsense_cosim.cosim import Block, Connection, Port
from itsense_cosim.cosim.fmu_events import DEFAULT_TOLERANCE, MAX_EVENT_ITERATIONS
from itsense_cosim.cosim.fmu_unit import FMUUnit
from itsense_cosim.cosim.master import BlockUnit, Master, check_connections
from itsense_cosim.errors import ParameterError, SimulationError
from itsense_cosim.units import same_unit

VERSIONS = (2, 3)
INTERFACES = ("ModelExchange", "CoSimulation")
CASES = [(fmi, kind) for fmi in VERSIONS for kind in INTERFACES]


@pytest.fixture(scope="session")
def c_fmu(tmp_path_factory):
    """``c_fmu(name, fmi)``: the FMU built once per session (skipped without gcc)."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc is needed to build the test FMUs")
    folder, built = tmp_path_factory.mktemp("c_fmus"), {}

    def get(name: str, fmi: int):
        if (name, fmi) not in built:
            built[name, fmi] = c_fmus.build(name, fmi, folder)
        return built[name, fmi]
    return get


def _run(unit, n, step, external=None, record=None):
    master = Master([unit], [], step, external=external)
    try:
        return master.run(n, record=record)
    finally:
        master.close()


def _at(reference, times):
    """fmpy's rows at ``times``, the last one at each (after the events there)."""
    rows = [np.flatnonzero(np.isclose(reference["time"], t, atol=1e-9))[-1] for t in times]
    return reference[rows]


def _sink(unit: str) -> BlockUnit:
    """A native unit with one input in ``unit`` and no outputs."""
    x, u, p = ca.SX.sym("x", 0), ca.SX.sym("u"), ca.SX.sym("p", 0)
    names = ["x", "u", "p"]
    block = Block("sink", (Port("u", 1, unit),), (), (), (),
                  ca.Function("o", [x, u, p], [], names, []),
                  ca.Function("s", [x, u, p], [x], names, ["x_next"]), feedthrough=False)
    return BlockUnit(block, 0.1)


@pytest.mark.parametrize("fmi", VERSIONS)
def test_units_from_type_definitions(c_fmu, fmi):
    """The ball's h and v have only declaredType="Position"/"Velocity": their ports read
    m and m/s (and g's m/s2), so h connects to an input in m and v does not."""
    with FMUUnit(c_fmu("bouncing_ball", fmi), name="ball") as ball:
        assert {p.name: p.unit for p in ball.outputs} == {"h": "m", "v": "m/s"}
        assert {p.name: p.unit for p in ball.parameters} == {"g": "m/s2", "e": "1"}
        check_connections([ball, _sink("m")], [Connection("ball.h", "sink.u")])
        with pytest.raises(ParameterError, match="units 'm/s' and 'm' differ"):
            check_connections([ball, _sink("m")], [Connection("ball.v", "sink.u")])


@pytest.mark.parametrize("fmi", VERSIONS)
def test_units_the_fmu_defines_compare_by_their_definition(c_fmu, fmi):
    """The FMU's <BaseUnit>s, the reference: metre = m, millimetre = 1e-3 m, degC = K +
    273.15 and m/s2 = m s^-2 connect to the native spellings of the same units and to no
    other; furlong, without a BaseUnit, only to furlong."""
    with FMUUnit(c_fmu("units", fmi), name="u") as unit:
        same = [("length", "m"), ("gap", "mm"), ("acceleration", "m/s^2"),
                ("distance", "furlong")]
        for port, native in same:
            check_connections([unit, _sink(native)], [Connection(f"u.{port}", "sink.u")])
        differ = [("gap", "millimetre", "m"), ("length", "metre", "mm"),
                  ("temperature", "degC", "K"), ("distance", "furlong", "m")]
        for port, spelled, native in differ:
            with pytest.raises(ParameterError, match=f"units '{spelled}' and '{native}' "
                               "differ"):
                check_connections([unit, _sink(native)], [Connection(f"u.{port}", "sink.u")])
    # The one parser reads several '/' as one denominator (a PI gain's N m/rad/s).
    assert same_unit("N m/rad/s", "kg m^2 s^-3 rad^-1")


@pytest.mark.parametrize(("fmi", "interface"), CASES)
def test_counter_time_events_match_fmpy(c_fmu, fmi, interface):
    """A count stepped by time events every 1 s: over 10 s in 0.5 s macro steps the master
    counts 0..9 like fmpy (ME: events at the announced times, not at the steps' ends)."""
    path = c_fmu("counter", fmi)
    got = _run(FMUUnit(path, name="c", interface=interface, step_size=0.5), 20, 0.5)
    times = np.arange(20) * 0.5
    assert np.array_equal(got["c_count"], np.floor(times))
    assert got["c_count"].dtype == np.int64
    want = simulate_fmu(str(path), fmi_type=interface, stop_time=9.5, output_interval=0.5,
                        solver="Euler", step_size=0.5)
    assert np.array_equal(got["c_count"], _at(want, times)["count"])


@pytest.mark.parametrize(("fmi", "interface"), CASES)
def test_bouncing_ball_state_event_matches_fmpy(c_fmu, fmi, interface, monkeypatch):
    """A ball dropped from 1 m bouncing with e = 0.7 over 2 s (four bounces): ME locates
    each bounce by bisection to 1e-12 s and matches fmpy's CVode (rtol 1e-10) to 1e-8 m
    and 1e-7 m/s (measured: 5.7e-10 m, 4.6e-9 m/s);
    CS equals fmpy's run of the same FMU to round-off, FMI 3 CS although the FMU returns
    early from doStep at each bounce and the master steps on to the step's end. Each bounce
    takes two event iterations in ME (the FMU asks for a second)."""
    from fmpy.fmi2 import FMU2Model
    from fmpy.fmi3 import FMU3Model, FMU3Slave

    early, again = [], []  # doStep's earlyReturn, the event update's "needed again"

    def recording(original, flags, flag):
        def call(self, *args):
            result = original(self, *args)
            flags.extend([True] if result[flag] else [])
            return result
        return call
    monkeypatch.setattr(FMU3Slave, "doStep", recording(FMU3Slave.doStep, early, 2))
    monkeypatch.setattr(FMU2Model, "newDiscreteStates",
                        recording(FMU2Model.newDiscreteStates, again, 0))
    monkeypatch.setattr(FMU3Model, "updateDiscreteStates",
                        recording(FMU3Model.updateDiscreteStates, again, 0))
    path = c_fmu("bouncing_ball", fmi)
    me = interface == "ModelExchange"
    got = _run(FMUUnit(path, name="b", interface=interface, step_size=1e-3 if me else None),
               200, 0.01)
    assert len(early) == (4 if (fmi, interface) == (3, "CoSimulation") else 0)
    assert len(again) == (4 if me else 0)
    monkeypatch.undo()
    kwargs = dict(solver="CVode", relative_tolerance=1e-10) if interface == "ModelExchange" \
        else {}
    want = _at(simulate_fmu(str(path), fmi_type=interface, stop_time=1.99,
                            output_interval=0.01, **kwargs), got["time"])
    tol = 1e-8 if me else 1e-12
    assert np.max(np.abs(got["b_h"] - want["h"])) < tol
    assert np.max(np.abs(got["b_v"] - want["v"])) < 10 * tol
    # Four bounces: v jumps up (by more than a step's 0.0981 m/s of gravity) four times.
    assert np.sum(np.diff(got["b_v"]) > 1.0) == 4


@pytest.mark.parametrize("fmi", VERSIONS)
def test_model_exchange_controls_its_step_on_a_stiff_lag(c_fmu, fmi):
    """x' = -k (x - sin t), k = 1e4 1/s, over 0.2 s in 1 ms macro steps: a fixed explicit
    step of 1 ms is unstable there (h k = 10; RK4's bound is 2.79), the error-controlled
    pair follows the analytic solution within 10 times its tolerance (measured at rtol
    1e-8: 1.0e-8; at the default 1e-6: 8.0e-7) and agrees with fmpy's CVode at rtol 1e-10
    (itself 6.2e-11 off the analytic solution) as closely."""
    path = c_fmu("stiff", fmi)
    runs = {tolerance: _run(FMUUnit(path, name="s", interface="ModelExchange", step_size=1e-3,
                                    tolerance=tolerance), 201, 1e-3)
            for tolerance in (1e-8, None)}
    t, k = runs[None]["time"].to_numpy(), 1e4
    exact = (k * k * np.sin(t) - k * np.cos(t) + k * np.exp(-k * t)) / (1 + k * k)
    want = _at(simulate_fmu(str(path), fmi_type="ModelExchange", solver="CVode",
                            relative_tolerance=1e-10, stop_time=0.2, output_interval=1e-3),
               t)["x"]
    for tolerance, got in runs.items():
        bound = 10 * (tolerance or DEFAULT_TOLERANCE)
        assert np.max(np.abs(got["s_x"] - exact)) < bound
        assert np.max(np.abs(got["s_x"] - want)) < bound
    with pytest.raises(ParameterError, match="tolerance: expected a relative tolerance"):
        FMUUnit(path, interface="ModelExchange", tolerance=0.0)


@pytest.mark.parametrize(("fmi", "interface"), CASES)
def test_an_fmu_that_terminates_early_ends_the_run(c_fmu, fmi, interface):
    """x' = 1 asking to stop at 0.55 s (FMI 2 CS: Discard + fmi2Terminated; FMI 3 CS:
    terminateSimulation with early return; ME: the event update's terminate flag at the time
    event): the run ends with a row at 0.55 s, as fmpy's does, and says which unit stopped;
    stepping it further, or a stop during ME initialization, is an error (as in fmpy)."""
    path = c_fmu("stopper", fmi)
    me = interface == "ModelExchange"
    got = _run(FMUUnit(path, name="s", interface=interface, step_size=0.05 if me else None),
               20, 0.1)
    assert got.attrs["terminated"] == {"s": pytest.approx(0.55, abs=1e-12)}
    solver = dict(solver="Euler", step_size=0.05) if me else {}
    want = simulate_fmu(str(path), fmi_type=interface, stop_time=2.0, output_interval=0.1,
                        early_return_allowed=True, **solver)
    assert np.allclose(got["time"], want["time"], atol=1e-12, rtol=0)
    assert np.allclose(got["s_x"], want["x"], atol=1e-12, rtol=0)
    assert np.allclose(got["s_x"], got["time"], atol=1e-12, rtol=0)
    if me:
        with pytest.raises(SimulationError, match="terminate during its initialization"):
            _run(FMUUnit(path, name="s", interface=interface, step_size=0.05,
                         start_values={"stop": 0.0}), 2, 0.1)
    with pytest.raises(SimulationError, match="stepped after it terminated"):
        unit = FMUUnit(path, name="s", interface=interface)
        try:
            unit.setup(0.0)
            unit.do_step(0.0, 1.0)
            unit.do_step(1.0, 1.0)
        finally:
            unit.close()


@pytest.mark.parametrize("fmi", VERSIONS)
def test_event_handling_that_goes_wrong_stops_the_run(c_fmu, fmi):
    """At the time event at 0.5 s: an event update that asks for another iteration every
    time stops after MAX_EVENT_ITERATIONS with the records up to the last macro step; one
    that announces its next event at 0.4 s stops at the next step. Both at 0.5 s."""
    path = c_fmu("bad_events", fmi)
    with pytest.raises(SimulationError, match=f"event iteration did not converge in "
                       f"{MAX_EVENT_ITERATIONS} iterations") as stuck:
        _run(FMUUnit(path, name="e", interface="ModelExchange", step_size=0.1), 10, 0.1)
    assert stuck.value.time == pytest.approx(0.5, abs=1e-12)
    assert np.allclose(stuck.value.partial["time"], np.arange(5) * 0.1, atol=1e-12)
    with pytest.raises(SimulationError, match=r"next event time 0\.4 s is not after the "
                       r"current time 0\.5 s") as stale:
        _run(FMUUnit(path, name="e", interface="ModelExchange", step_size=0.1,
                     start_values={"mode": 2.0}), 10, 0.1)
    assert stale.value.time == pytest.approx(0.5, abs=1e-12)
    assert stale.value.partial["e_iterations"].tolist() == [0] * 5 + [1]


@pytest.mark.parametrize("fmi", VERSIONS)
def test_a_discarded_step_without_termination_stops_the_run(c_fmu, fmi):
    """The FMU discards the step that reaches 0.35 s (FMI 2 fmi2Discard with fmi2Terminated
    false, FMI 3 fmi3Discard): the master, which does not retry steps, stops at that step's
    start with one clear line, whatever the FMI version."""
    with pytest.raises(SimulationError, match=r"unit 'd' .*doStep\(t = 0\.3 s, h = 0\.1 s\) "
                       "was discarded without termination; this master does not retry "
                       "steps") as discarded:
        _run(FMUUnit(c_fmu("discarder", fmi), name="d"), 10, 0.1)
    assert discarded.value.time == pytest.approx(0.3, abs=1e-12)
    assert np.allclose(discarded.value.partial["d_x"], [0.0, 0.1, 0.2, 0.3], atol=1e-12)


@pytest.mark.parametrize("fmi", VERSIONS)
def test_step_events_and_a_step_termination(c_fmu, fmi):
    """ME: completedIntegratorStep asks for an event at each integer x (n counts them) and
    to terminate at x = 3.25: n = floor(t) as fmpy counts, and the run ends at 3.25 s,
    where fmpy stops without a last row."""
    path = c_fmu("step_events", fmi)
    got = _run(FMUUnit(path, name="s", interface="ModelExchange", step_size=0.05), 20, 0.25)
    assert got.attrs["terminated"] == {"s": pytest.approx(3.25, abs=1e-12)}
    assert got["s_n"].tolist() == np.floor(got["time"] + 1e-9).astype(int).tolist()
    want = simulate_fmu(str(path), fmi_type="ModelExchange", stop_time=5.0,
                        output_interval=0.25, solver="Euler", step_size=0.05)
    assert np.array_equal(got["s_n"][:-1], _at(want, got["time"][:-1])["n"])


_VALUES = {"float64_in": 1.25, "float32_in": 0.5, "int8_in": -128, "uint8_in": 255,
           "int16_in": -32768, "uint16_in": 65535, "int32_in": -2**31, "uint32_in": 2**32 - 1,
           "int64_in": -2**62, "uint64_in": 2**63 + 5, "enum_in": 3, "bool_in": True,
           "string_in": "grip"}
_PARAMETERS = {"label": "finger", "level": "fast"}


@pytest.mark.parametrize(("fmi", "interface"), CASES)
def test_feedthrough_of_every_type_matches_fmpy(c_fmu, fmi, interface):
    """Every type an FMU of that version has, as inputs and as String and Enumeration
    parameters, copied to outputs: the master's typed records equal fmpy's exactly."""
    path = c_fmu("feedthrough", fmi)
    unit = FMUUnit(path, name="f", interface=interface, step_size=0.1,
                   start_values=_PARAMETERS)
    inputs = {p.name: _VALUES[p.name] for p in unit.inputs}
    assert len(inputs) == (13 if fmi == 3 else 5)
    got = _run(unit, 3, 0.1, external={f"f.{k}": [v] for k, v in inputs.items()})
    assert got["f_string_out"].tolist() == ["grip"] * 3
    assert got["f_label_out"].tolist() == ["finger"] * 3
    assert got["f_level_out"].tolist() == [3] * 3
    want = simulate_fmu(str(path), fmi_type=interface, stop_time=0.2, output_interval=0.1,
                        solver="Euler", start_values=inputs | {"label": "finger", "level": 3})
    for name in want.dtype.names[1:]:
        assert got[f"f_{name}"].tolist() == want[name][-3:].tolist(), name
    for name, value in inputs.items():
        assert got[f"f_{name[:-3]}_out"].tolist() == [value] * 3, name


@pytest.mark.parametrize("fmi", VERSIONS)
def test_discrete_inputs_change_in_event_mode(c_fmu, fmi):
    """ME: an Int32 and a String input changing every step are set in Event Mode (an
    input event) and seen by the outputs at once."""
    path = c_fmu("feedthrough", fmi)
    unit = FMUUnit(path, name="f", interface="ModelExchange", step_size=0.1)
    external = {f"f.{p.name}": [_VALUES[p.name]] for p in unit.inputs}
    external["f.int32_in"] = lambda t: [round(10 * t)]
    external["f.string_in"] = lambda t: [f"t{round(10 * t)}"]
    got = _run(unit, 5, 0.1, external=external, record=["f.int32_out", "f.string_out"])
    assert got["f_int32_out"].tolist() == [0, 1, 2, 3, 4]
    assert got["f_string_out"].tolist() == ["t0", "t1", "t2", "t3", "t4"]


def test_typed_ports_connect_by_type(c_fmu):
    """Typed ports refuse a connection of another type, with units alike (both 1)."""
    path = c_fmu("feedthrough", 3)
    with FMUUnit(path, name="a") as a, FMUUnit(path, name="b") as b:
        assert {p.name: p.type for p in a.outputs}["uint64_out"] == "UInt64"
        ok = [Connection("a.int32_out", "b.int32_in")]
        rest = [f"b.{p.name}" for p in b.inputs if p.name != "int32_in"]
        check_connections([a, b], ok, [f"a.{p.name}" for p in a.inputs] + rest)
        bad = [Connection("a.int32_out", "b.enum_in")]
        rest = [f"b.{p.name}" for p in b.inputs if p.name != "enum_in"]
        with pytest.raises(ParameterError, match="types Int32 and Enumeration differ"):
            check_connections([a, b], bad, [f"a.{p.name}" for p in a.inputs] + rest)


@pytest.mark.parametrize(("name", "value", "text"), [
    ("int8_in", 128, r"integer in \[-128, 127\] \(Int8\)"),
    ("uint64_in", -1, r"integer in \[0, 18446744073709551615\]"),
    ("int32_in", 1.5, "integer"),
    ("bool_in", 1, "Boolean"),
    ("string_in", 3, "expects a string"),
    ("level", "fastest", "enumeration .slow=1, medium=2, fast=3"),
    ("level", 7, "enumeration"),
    ("float32_in", float("nan"), "finite real value .Float32"),
])
def test_start_values_are_checked_by_type(c_fmu, name, value, text):
    """A start value of the wrong type or out of its type's range names the variable."""
    with pytest.raises(ParameterError, match=text) as info:
        FMUUnit(c_fmu("feedthrough", 3), start_values={name: value})
    assert name in str(info.value)


def _rewrite(source, target, edit):
    with zipfile.ZipFile(source) as old, zipfile.ZipFile(target, "w",
                                                         zipfile.ZIP_DEFLATED) as new:
        for item in old.infolist():
            data = edit(item.filename, old.read(item.filename))
            if data is not None:
                new.writestr(item.filename, data)
    return target


def _corrupt_deflate(source, target):
    """The archive with the binary's deflate stream overwritten (its headers intact)."""
    data = bytearray(source.read_bytes())
    with zipfile.ZipFile(source) as archive:
        info = next(i for i in archive.infolist() if i.filename.endswith(".so"))
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    data[start + 100:start + 400] = b"\xff" * 300
    target.write_bytes(bytes(data))
    return target


def test_broken_archives_binaries_and_scope_give_clear_errors(c_fmu, tmp_path):
    """A corrupt deflate stream, a binary that does not load or lacks FMI functions (the
    working directory is kept, so the next FMU still loads), Scheduled Execution only, a
    clock: ParameterError naming the FMU and the problem."""
    good = c_fmu("bouncing_ball", 3)
    cwd = os.getcwd()
    not_elf = _rewrite(good, tmp_path / "not_elf.fmu",
                       lambda n, d: b"not a shared library" if n.endswith(".so") else d)
    se_only = _rewrite(good, tmp_path / "se.fmu", lambda n, d: re.sub(
        rb"<ModelExchange[^>]*/><CoSimulation[^>]*/>",
        b'<ScheduledExecution modelIdentifier="bouncing_ball"/>', d)
        if n == "modelDescription.xml" else d)
    clocked = _rewrite(good, tmp_path / "clock.fmu", lambda n, d: d.replace(
        b"</ModelVariables>", b'<Clock name="tick" valueReference="7" causality="input" '
        b'intervalVariability="constant" intervalDecimal="1"/></ModelVariables>')
        if n == "modelDescription.xml" else d)
    cases = [(_corrupt_deflate(good, tmp_path / "deflate.fmu"), "corrupt archive"),
             (not_elf, "cannot load its binary"),
             (c_fmus.build("bouncing_ball", 3, tmp_path, stubs=False),
              "cannot load its binary .* undefined symbol: fmi3"),
             (se_only, "only Scheduled Execution, which is out of scope"),
             (clocked, "'tick' is a clock")]
    for path, text in cases:
        with pytest.raises(ParameterError, match=text) as info:
            FMUUnit(path)
        assert path.name in str(info.value)
        assert os.getcwd() == cwd
    got = _run(FMUUnit(good, name="b"), 3, 0.1)
    assert np.allclose(got["b_h"], 1 - 9.81 / 2 * got["time"] ** 2, rtol=0, atol=1e-12)
    with pytest.raises(ParameterError, match="does not offer ModelExchange .it offers "
                                             "CoSimulation"):
        FMUUnit(_rewrite(good, tmp_path / "cs.fmu", lambda n, d: re.sub(
            rb"<ModelExchange[^>]*/>", b"", d) if n == "modelDescription.xml" else d),
            interface="ModelExchange")
