"""Block composition: the graph checks, and a composed loop against the hand-written one."""

import casadi as ca
import numpy as np
import pytest

from itsense_cosim.cosim import Block, Connection, Port, compose, graph_problems
from itsense_cosim.errors import ParameterError
from itsense_cosim.plant.parameters import Parameter


def _integrator(name="plant", unit="m"):
    """x_next = x + T u (T = 0.1 s); output y = x: no feedthrough."""
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("p", 1)
    out = ca.Function("o", [x, u, p], [x], ["x", "u", "p"], ["y"])
    upd = ca.Function("u", [x, u, p], [x + p[0] * u], ["x", "u", "p"], ["x_next"])
    return Block(name, (Port("u", 1, "m/s"),), (Port("y", 1, unit),), (Port("pos", 1, "m"),),
                 (Parameter("step", "s", 0.1),), out, upd, feedthrough=False)


def _gain(name="ctrl", unit="m"):
    """u = k (r - y) with a reference input r: direct feedthrough, no state."""
    x, y, r, p = ca.SX.sym("x", 0), ca.SX.sym("y"), ca.SX.sym("r"), ca.SX.sym("p", 1)
    out = ca.Function("o", [x, y, r, p], [p[0] * (r - y)], ["x", "y", "r", "p"], ["u"])
    upd = ca.Function("u", [x, y, r, p], [x], ["x", "y", "r", "p"], ["x_next"])
    return Block(name, (Port("y", 1, unit), Port("r", 1, unit)), (Port("u", 1, "m/s"),), (),
                 (Parameter("k", "1/s", 2.0),), out, upd, feedthrough=True)


LOOP = [Connection("plant.y", "ctrl.y"), Connection("ctrl.u", "plant.u")]


def test_composed_loop_matches_hand_recursion():
    """x_{k+1} = x_k + T k (r - x_k), iterated by hand."""
    loop = compose("loop", [_integrator(), _gain()], LOOP, external=["ctrl.r"])
    p = loop.default_parameters()
    x = np.array([0.0])
    ref = 0.0
    for _ in range(20):
        x = loop.test_update(x, p, ctrl_r=1.0)
        ref = ref + 0.1 * 2.0 * (1.0 - ref)
    assert x[0] == pytest.approx(ref, rel=1e-14)
    assert [q.name for q in loop.parameters] == ["plant.step", "ctrl.k"]


def test_unconnected_and_doubly_driven_inputs():
    with pytest.raises(ParameterError, match="input ctrl.r is not connected"):
        compose("loop", [_integrator(), _gain()], LOOP)
    with pytest.raises(ParameterError, match="driven twice"):
        compose("loop", [_integrator(), _gain()],
                [*LOOP, Connection("plant.y", "ctrl.r")], external=["ctrl.r"])


def test_unit_mismatch_and_unknown_ports():
    with pytest.raises(ParameterError, match="units 'rad' and 'm' differ"):
        compose("loop", [_integrator(unit="rad"), _gain()], LOOP, external=["ctrl.r"])
    with pytest.raises(ParameterError, match="has no output 'z'"):
        compose("loop", [_integrator(), _gain()],
                [Connection("plant.z", "ctrl.y"), LOOP[1]], external=["ctrl.r"])


def test_graph_problems_lists_every_problem_and_compares_units_by_meaning():
    """The validator returns its problems; "N*m" and "N m" (or "m" and "m") are one unit."""
    assert graph_problems([_integrator(unit="N*m"), _gain(unit="N m")], LOOP, ["ctrl.r"]) == []
    problems = graph_problems([_integrator(unit="rad"), _gain()], LOOP[:1])
    assert problems == ["connection plant.y -> ctrl.y: units 'rad' and 'm' differ",
                        "input plant.u is not connected", "input ctrl.r is not connected"]


def test_algebraic_loop_is_detected():
    # Two feedthrough gains in a ring, all their ports in m/s so that the units agree.
    a, b = _gain("a", unit="m/s"), _gain("b", unit="m/s")
    with pytest.raises(ParameterError, match="algebraic loop through a, b"):
        compose("ring", [a, b], [Connection("a.u", "b.y"), Connection("b.u", "a.y")],
                external=["a.r", "b.r"])


def test_merged_step_evaluates_a_feedthrough_block_once_and_agrees():
    """The composed step calls the controller's output and update as one Function with common
    subexpressions merged: its results equal the separate output and update Functions."""
    loop = compose("loop", [_integrator(), _gain()], LOOP, external=["ctrl.r"])
    p = loop.default_parameters()
    x_next, y = loop.info["step"](np.array([0.3]), 1.0, p)
    assert float(x_next) == pytest.approx(0.3 + 0.1 * 2.0 * 0.7, rel=1e-15)
    assert np.asarray(y).ravel() == pytest.approx([0.3, 2.0 * 0.7], rel=1e-15)


def test_buffered_call_equals_the_function_call():
    """BufferedCall writes into preallocated arrays exactly what the Function returns, and
    rejects an argument of the wrong shape by name."""
    from itsense_cosim.compiled.codegen import BufferedCall

    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    fn = ca.Function("f", [x, p], [ca.mtimes(x, p.T), ca.sin(x) * p[0]], ["x", "p"],
                     ["outer", "scaled"])
    call = BufferedCall(fn)
    for xv, pv in ((np.array([1.0, 2.0, 3.0]), np.array([0.5, -1.0])),
                   (np.array([-1.0, 0.0, 4.0]), np.array([2.0, 3.0]))):
        outer, scaled = call(xv, pv)
        want = fn(xv, pv)
        np.testing.assert_array_equal(outer, np.asarray(want[0]))
        np.testing.assert_array_equal(scaled, np.asarray(want[1]))
    with pytest.raises(ParameterError, match="'p'"):
        call(np.zeros(3), np.zeros(3))


def test_buffered_call_keeps_each_threads_arrays_apart():
    """A call in another thread does not overwrite this thread's results: one instance
    serves every loop of a structure in a process, and a Dask worker may run points in
    threads. Compared with the Function's own results."""
    import threading

    from itsense_cosim.compiled.codegen import BufferedCall

    x = ca.SX.sym("x", 2)
    fn = ca.Function("f", [x], [3.0 * x])
    call = BufferedCall(fn)
    mine = call(np.array([1.0, 2.0]))[0]
    theirs = []
    worker = threading.Thread(target=lambda: theirs.append(call(np.array([5.0, 7.0]))[0]))
    worker.start()
    worker.join()
    np.testing.assert_array_equal(mine, np.asarray(fn([1.0, 2.0])))
    np.testing.assert_array_equal(theirs[0], np.asarray(fn([5.0, 7.0])))


def test_threads_building_one_library_at_once_all_get_it(tmp_path, monkeypatch):
    """Four threads compile the same new Function into an empty cache at once, four times
    over: each loads the library and evaluates it as the Function does. Unserialised, a
    thread could rename another's half-written library (it failed to load about one time in
    five), and CasADi's code generation in four threads at once once corrupted the heap."""
    import threading

    from itsense_cosim.compiled.codegen import compiled

    x = ca.SX.sym("x", 3)
    for trial in range(4):
        monkeypatch.setenv("ITSENSE_CACHE", str(tmp_path / str(trial)))
        expr = x
        for _ in range(300):
            expr = ca.sin(expr) * 1.0001 + float(trial)
        fn = ca.Function("concurrent", [x], [expr])
        want = np.asarray(fn([0.1, 0.2, 0.3]))
        results, errors = [], []

        def build(fn=fn, results=results, errors=errors):
            try:
                results.append(np.asarray(compiled(fn)([0.1, 0.2, 0.3])))
            except RuntimeError as exc:
                errors.append(str(exc))

        threads = [threading.Thread(target=build) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert not errors
        for got in results:
            np.testing.assert_array_equal(got, want)
