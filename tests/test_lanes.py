"""Lanes: a step compiled for several copies at once, checked against CasADi's own evaluation
of the same Function (its virtual machine, scalar libm), and the runs they carry against the
scalar compiled loop of :func:`run_loop`."""

import casadi as ca
import numpy as np
import pytest

from itsense_cosim.compiled.lanes import LANES, Lanes, lane_source
from itsense_cosim.errors import ParameterError, SimulationError
from itsense_cosim.scenarios.loop import build_loop
from itsense_cosim.scenarios.runner import run_lanes, run_loop
from itsense_cosim.scenarios.scenario import load_scenario


def _every_operation():
    """A step using every operation the lanes write, NaN-propagating ones included."""
    x, u, p = ca.SX.sym("x", 3), ca.SX.sym("u", 2), ca.SX.sym("p", 2)
    a, b, c = x[0], x[1], x[2]
    y = ca.vertcat(
        ca.sin(a) * ca.cos(b) + ca.tan(0.1 * c), ca.exp(-a * a) + ca.log(1 + b * b),
        ca.power(ca.fabs(a) + 0.5, p[0]), ca.atan2(a, b), ca.fmin(a, u[0]), ca.fmax(b, u[1]),
        ca.if_else(a > b, ca.sin(c), 0), ca.floor(7 * a), ca.ceil(7 * b), ca.sign(c),
        ca.sqrt(ca.fabs(c)), a < b, a <= b, a == b, a != b, ca.logic_and(a > 0, b > 0),
        ca.logic_or(a > 0, b > 0), ca.logic_not(a > 0), ca.tanh(a), ca.sinh(0.3 * b),
        ca.cosh(0.3 * c), ca.asin(ca.sin(a)), ca.acos(ca.cos(b)), ca.atan(c), ca.asinh(a),
        ca.acosh(1 + b * b), ca.atanh(0.5 * ca.tanh(c)), ca.erf(a), ca.log1p(b * b),
        ca.expm1(0.1 * c), ca.hypot(a, b), ca.fmod(a, 0.3 + b * b), ca.copysign(a, b),
        1 / (1 + c * c), -a, 2 * b, a * a, ca.inf * (a > 10), p[1] ** 1.5,
        # The input first: fmin and fmax with a NaN either side, the logic on a NaN.
        ca.fmin(u[0], a), ca.fmax(u[1], b), ca.logic_and(u[0], b), ca.logic_or(u[1], 0 * a))
    x_next = x + 1e-3 * ca.vertcat(b, -a, u[0] * c)
    return ca.Function("every_op", [x, u, p], [x_next, y], ["x", "u", "p"], ["x_next", "y"])


def _inputs(seed, periods=1):
    """Random states, per-period inputs and parameters of :func:`_every_operation`, one
    column per lane."""
    rng = np.random.default_rng(seed)
    return (rng.uniform(-1.5, 1.5, (3, LANES)), rng.uniform(-1, 1, (periods, 2, LANES)),
            rng.uniform(0.5, 2.0, (2, LANES)))


def _assert_as_casadi(fn, outputs, x0, u, p, rtol):
    """``outputs`` (the lanes' states and outputs) equal ``fn`` stepped by CasADi's virtual
    machine lane by lane, within ``rtol`` (0: the same bits), NaN where it gives NaN."""
    for k in range(outputs[0].shape[2]):
        x = x0[:, k]
        for t in range(u.shape[0]):
            x_next, y = (np.array(v).ravel() for v in fn(x, u[t, :, k], p[:, k]))
            for got, want in ((outputs[0][t, :, k], x_next), (outputs[1][t, :, k], y)):
                np.testing.assert_allclose(got, want, rtol=rtol, atol=1e-300 if rtol else 0,
                                           equal_nan=True)
            x = x_next


def test_every_operation_equals_casadi_in_every_lane():
    """Each lane equals CasADi's virtual machine on the same inputs, to the vector math
    library's 4 ulp, NaN for NaN (fmin and fmax return the other argument, as C's do)."""
    fn = _every_operation()
    x0, u, p = _inputs(3)
    u[0, 0, 1] = np.nan  # fmin with a NaN argument
    u[0, 1, 2] = np.nan  # fmax with a NaN argument
    _assert_as_casadi(fn, Lanes(fn)(x0, u, p), x0, u, p, rtol=1e-15)


def test_a_lane_does_not_depend_on_the_others():
    """Lane 0 gives the same bits whatever the other lanes hold, NaN included."""
    fn = _every_operation()
    lanes = Lanes(fn)
    x0, u, p = _inputs(5, periods=40)
    first = lanes(x0, u, p)
    x0[:, 1:], u[:, :, 1:], p[:, 1:] = np.nan, 1e300, -np.inf
    second = lanes(x0, u, p)
    for a, b in zip(first, second, strict=True):
        assert np.array_equal(a[..., 0], b[..., 0], equal_nan=True)


def test_shapes_and_operations_are_checked():
    fn = _every_operation()
    lanes = Lanes(fn)
    ok = (np.zeros((3, LANES)), np.zeros((4, 2, LANES)), np.ones((2, LANES)))
    for k, name in enumerate(("x0", "u", "p")):
        bad = list(ok)
        bad[k] = np.zeros((5, LANES))
        with pytest.raises(ParameterError, match=name):
            lanes(*bad)
    with pytest.raises(ParameterError, match="at least one period"):
        lanes(ok[0], np.zeros((0, 2, LANES)), ok[2])
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("p")
    with pytest.raises(ParameterError, match="OP_REMAINDER"):
        lane_source(ca.Function("r", [x, u, p], [x, ca.remainder(x, p)]))
    with pytest.raises(ParameterError, match="expected"):
        lane_source(ca.Function("r", [x, p], [x, p]))
    with pytest.raises(ParameterError, match="lanes"):
        Lanes(fn, lanes=0)


@pytest.fixture(scope="module")
def ideal_loops():
    """Eight stick-slip loops of one structure, link stiffness 10-80 N m/rad, ideal sensor."""
    return [build_loop(load_scenario("stick_slip_uncompensated", {
        "duration": 3.0, "sensor.noise": False, "plant.joint1_stiffness": k,
        "plant.joint2_stiffness": k})) for k in np.linspace(10.0, 80.0, LANES)]


@pytest.mark.parametrize("name", ["stick_slip_uncompensated", "ellipsoid_3d"])
def test_the_loop_step_on_lanes_equals_the_compiled_step(name):
    """One control period of the closed loop, eight parameter sets (planar finger; spatial
    finger with an ellipsoidal tip), two periods: each lane equals CasADi's evaluation of the
    composed step to 1e-10 relative (ten RK4 substeps a period through the contact stiffness
    amplify the last-bit differences of the vector sin and cos about a thousandfold)."""
    loops = [build_loop(load_scenario(name, {"sensor.noise": False,
                                             "control.normal_force": force}))
             for force in np.linspace(0.5, 1.5, LANES)]
    step = loops[0].block.info["step"]
    rng = np.random.default_rng(1)
    x0 = np.column_stack([lp.x0 for lp in loops])
    u = rng.standard_normal((2, 6, LANES))
    p = np.column_stack([lp.p for lp in loops])
    xs, ys = loops[0].lanes()(x0, u, p)
    for k in range(LANES):
        x = x0[:, k]
        for t in range(2):
            x_ref, y_ref = (np.array(v).ravel() for v in step(x, u[t, :, k], p[:, k]))
            np.testing.assert_allclose(xs[t, :, k], x_ref, rtol=1e-10, atol=1e-15)
            np.testing.assert_allclose(ys[t, :, k], y_ref, rtol=1e-10, atol=1e-13)
            x = x_ref


def test_a_switch_takes_each_lanes_own_case():
    """A ``Function.conditional`` of three cases and a default, the case picked per lane by
    ``floor(x0)``, NaN and out-of-range indices included: every lane equals CasADi's virtual
    machine, which evaluates only the case taken (so its NaN-free cases stay NaN-free)."""
    x, u, p = ca.SX.sym("x", 3), ca.SX.sym("u", 2), ca.SX.sym("p", 2)
    cases = [ca.Function(f"case{i}", [x, u, p], [x + 1e-3 * ca.vertcat(f(x[1]), u[0], p[1])])
             for i, f in enumerate((ca.sin, ca.exp, lambda v: v * v))]
    default = ca.Function("default", [x, u, p], [ca.log(x)])  # NaN for the negative states
    switch = ca.Function.conditional("pick", cases, default)
    xm, um, pm = ca.MX.sym("x", 3), ca.MX.sym("u", 2), ca.MX.sym("p", 2)
    index = ca.Function("index", [x], [ca.floor(x[0])])
    x_next = switch(index(xm), xm, um, pm)
    step = ca.Function("switched", [xm, um, pm], [x_next, index(xm)], ["x", "u", "p"],
                       ["x_next", "y"])
    x0, u, p0 = _inputs(6)
    x0[0] = [0.5, 1.5, 2.5, 3.5, -0.5, np.nan, 1.2, 0.1]
    x0[1:, 4] = -1.0
    assert lane_source(step).count("any |=") == 4  # written as branches, not expanded
    _assert_as_casadi(step, Lanes(step)(x0, u, p0), x0, u, p0, rtol=1e-15)
    # One lane at a time: a plain switch statement, each case written as its own call.
    assert lane_source(step, 1).count("case ") == 3 and "any |=" not in lane_source(step, 1)
    single = Lanes(step, 1)
    for k in range(x0.shape[1]):
        _assert_as_casadi(step, single(x0[:, k:k + 1], u[:, :, k:k + 1], p0[:, k:k + 1]),
                          x0[:, k:k + 1], u[:, :, k:k + 1], p0[:, k:k + 1], rtol=1e-15)


def test_what_depends_on_the_parameters_alone_is_computed_once_a_call():
    """A step whose MX graph calls a Function of the parameters only (as the plant's
    step_constants) and holds a constant, and calls a Function of the state too: the first
    two are written into the once-a-call function, the state's call into the period's; the
    results equal CasADi's virtual machine, one lane bit for bit, eight to 4 ulp."""
    x, u, p = ca.SX.sym("x", 3), ca.SX.sym("u", 2), ca.SX.sym("p", 2)
    w, c = ca.SX.sym("w", 2), ca.SX.sym("c", 2)
    derived = ca.Function("derived", [p], [ca.vertcat(ca.sin(p[0]), ca.exp(p[1]))])
    moved = ca.Function("moved", [x, u, w, c],
                        [x + 1e-3 * ca.vertcat(w[0] * u[0] + c[0], w[1], x[0] * c[1])])
    xm, um, pm = ca.MX.sym("x", 3), ca.MX.sym("u", 2), ca.MX.sym("p", 2)
    x_next = moved(xm, um, derived(pm), ca.MX(ca.DM([0.25, -0.5])))
    step = ca.Function("parametric", [xm, um, pm], [x_next, derived(pm)], ["x", "u", "p"],
                       ["x_next", "y"])
    for lanes in (1, LANES):
        source = lane_source(step, lanes)
        once = source[source.index("_hoisted(const double* p"):]
        once = once[:once.index("\n}")]
        assert "derived" in source and "static const double c[]" in once
        period = source[source.index("/* parametric */"):]
        period = period[:period.index("\n}")]
        for body, name in ((once, "derived"), (period, "moved")):
            assert {f for f in ("derived", "moved") if f"_{f}(a, r)" in body} == {name}
        inputs = _inputs(7, periods=3)
        inputs = (inputs[0][:, :lanes], inputs[1][:, :, :lanes], inputs[2][:, :lanes])
        _assert_as_casadi(step, Lanes(step, lanes)(*inputs), *inputs,
                          rtol=0 if lanes == 1 else 1e-15)


def test_an_mx_step_with_operations_of_its_own_is_expanded_first():
    """An MX graph with arithmetic between its calls (not only calls, slices and
    repetitions) runs through its SX expansion: the same numbers as CasADi's."""
    inner = _every_operation()
    x, u, p = ca.MX.sym("x", 3), ca.MX.sym("u", 2), ca.MX.sym("p", 2)
    x_next, y = inner(x, u, p)
    step = ca.Function("mx_step", [x, u, p], [0.5 * x_next + 0.5 * x, ca.sin(y)])
    inputs = _inputs(4)
    _assert_as_casadi(step, Lanes(step)(*inputs), *inputs, rtol=1e-15)


def test_runs_on_lanes_equal_scalar_runs_on_an_ideal_sensor(ideal_loops):
    """3 s of stick-slip at eight stiffnesses: the normal force on lanes stays within 1e-7 N
    of :func:`run_loop`'s (the loop amplifies the vector math's last-bit differences about
    5000-fold at breakaways) and the summary metrics agree to 1e-6."""
    lanes = run_lanes(ideal_loops)
    for loop, on_lanes in zip(ideal_loops, lanes, strict=True):
        alone = run_loop(loop)
        force = "true_normal_force"
        assert np.abs(on_lanes.timeseries[force] - alone.timeseries[force]).max() < 1e-7
        for key in ("stick_fraction", "slip_speed_cv", "normal_force_rms_error_N",
                    "estimated_radius_m"):
            assert on_lanes.summary[key] == pytest.approx(alone.summary[key], rel=1e-6), key
        assert on_lanes.estimates.shape == alone.estimates.shape


def test_dopri5_lanes_run_without_the_integrators_memory():
    """DOPRI5 loops (``cylinder_38mm``, ideal sensor, 0.5 s through contact and pressing) on
    lanes start from ``lane_x0``, the step depth's memory off: each equals the scalar run from
    that state to round-off, and the scalar run with the memory to the integration error."""
    loops = [build_loop(load_scenario("cylinder_38mm", {
        "sensor.noise": False, "duration": 0.5, "control.normal_force": f}))
        for f in (0.8, 1.0, 1.2)]
    force = "true_normal_force"
    for loop, on_lanes in zip(loops, run_lanes(loops), strict=True):
        assert loop.lane_x0[loop.model.nx] == -1.0 and loop.x0[loop.model.nx] == 0.0
        remembered = run_loop(loop).timeseries[force]
        loop.x0 = loop.lane_x0
        alone = run_loop(loop).timeseries[force]
        assert np.abs(on_lanes.timeseries[force] - alone).max() < 1e-9
        assert 0 < np.abs(remembered - alone).max() < 1e-4 * alone.max()


def test_a_failing_lane_stops_alone_with_its_time_and_reason():
    """A point whose integration diverges stops where :func:`run_loop` stops it, with the
    same reason and its partial result; the shorter and the longer runs beside it complete."""
    fine = {"sensor.noise": False, "duration": 0.4}
    scenarios = [load_scenario("cylinder_38mm", fine),
                 load_scenario("cylinder_38mm", {**fine, "plant.link2_mass": 1e-9,
                                                 "plant.link2_inertia_zz": 1e-14}),
                 load_scenario("cylinder_38mm", {**fine, "duration": 0.25})]
    loops = [build_loop(sc) for sc in scenarios]
    outcomes = run_lanes(loops)
    with pytest.raises(SimulationError) as alone:
        run_loop(loops[1])
    failed = outcomes[1]
    assert isinstance(failed, SimulationError)
    assert (failed.reason, failed.time) == (alone.value.reason, alone.value.time)
    assert len(failed.partial.timeseries) == len(alone.value.partial.timeseries)
    assert [len(outcomes[k].timeseries) for k in (0, 2)] == [400, 250]


def test_loops_of_another_structure_are_refused(ideal_loops):
    spatial = build_loop(load_scenario("sphere_3d", {"duration": 0.01}))
    with pytest.raises(ParameterError, match="structure"):
        run_lanes([ideal_loops[0], spatial])


def test_without_a_compiler_lanes_warn_and_run_on_casadis_virtual_machine(monkeypatch):
    """The same numbers as the compiled lanes' reference, CasADi's evaluation, exactly."""
    import itsense_cosim.compiled.lanes as lanes_module

    monkeypatch.setattr(lanes_module, "has_compiler", lambda: False)
    fn = _every_operation()
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        lanes = Lanes(fn)
    inputs = _inputs(2, periods=3)
    _assert_as_casadi(fn, lanes(*inputs), *inputs, rtol=0)
    _assert_final_is_the_last_state(lanes, *inputs)


def _assert_final_is_the_last_state(lanes, x0, u, p):
    """``Lanes.final`` against the states of every period (calling the lanes) and numpy's
    isfinite on them, bit for bit."""
    xs, ys = lanes(x0, u, p)
    x_end, ys_final, finite = lanes.final(x0, u, p)
    np.testing.assert_array_equal(x_end, xs[-1])
    np.testing.assert_array_equal(ys_final, ys)
    np.testing.assert_array_equal(finite, np.isfinite(xs).all(axis=1))


@pytest.mark.parametrize("periods", [1, 2, 5])
def test_final_keeps_the_last_state_and_which_were_finite(periods):
    """Over one, two and five periods (the rolling slots both ways), compiled, with lanes
    whose state turns NaN (the log of a negative state) or holds an infinity of either
    sign beside finite ones."""
    x, u, p = ca.SX.sym("x", 3), ca.SX.sym("u", 2), ca.SX.sym("p", 2)
    step = ca.Function("logs", [x, u, p], [ca.vertcat(ca.log(x[0]) + 1.0, x[1:] + u[0] * p),
                                           x[0:2]], ["x", "u", "p"], ["x_next", "y"])
    x0, u0, p0 = _inputs(3, periods)
    x0[0] = np.abs(x0[0]) + 3.0
    x0[0, ::3] = -1.0  # NaN from the first period on
    x0[1, 1::3] = np.inf
    x0[2, 2] = -np.inf
    lanes = Lanes(step)
    _assert_final_is_the_last_state(lanes, x0, u0, p0)
    finite = lanes.final(x0, u0, p0)[2]
    assert not finite[:, :3].any() and finite[:, 5].all()


def test_without_a_vector_math_library_lanes_compile_scalar(monkeypatch):
    """Where the first build fails (no libmvec outside glibc, say), the same C without the
    vector declarations is built: scalar libm, CasADi's numbers to the last bits."""
    import itsense_cosim.compiled.lanes as lanes_module

    real, calls = lanes_module.build_library, []

    def no_libmvec(name, source, flags, libraries=("-lm",), key=None):
        calls.append(libraries)
        if "-lmvec" in libraries:
            raise RuntimeError("cannot find -lmvec")
        assert "declare simd" not in source()
        return real(name, source, flags, libraries, key=key)

    monkeypatch.setattr(lanes_module, "build_library", no_libmvec)
    fn = _every_operation()
    lanes = Lanes(fn)
    assert len(calls) == 2
    inputs = _inputs(6, periods=2)
    _assert_as_casadi(fn, lanes(*inputs), *inputs, rtol=1e-15)


def test_a_step_calling_compiled_code_is_refused_with_the_reason():
    """A compiled (external) Function has no instruction list to write out: the error names
    the step and the call."""
    from itsense_cosim.compiled.codegen import compiled

    x, u, p = ca.MX.sym("x"), ca.MX.sym("u"), ca.MX.sym("p")
    inner = compiled(ca.Function("inner_ext", [x], [2 * x]))
    step = ca.Function("ext_step", [x, u, p], [inner(x), x + u])
    with pytest.raises(ParameterError, match="OP_CALL of ext_step has no C form"):
        lane_source(step)
