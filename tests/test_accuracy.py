"""The fused closed loop against the unit-by-unit master (same blocks, same scheme) and the
chosen fixed-step scheme against a CVODES reference of the same closed loop."""

import casadi as ca
import numpy as np
import pytest

from itsense_cosim.benchmarks.loop import (
    COMPARED,
    FOLLOWED,
    loop_blocks,
    noise_samples,
    output_rows,
    parting_time,
    reference_run,
    trajectory_errors,
)
from itsense_cosim.cosim.master import BlockUnit, Master
from itsense_cosim.scenarios.loop import CONNECTIONS, Loop
from itsense_cosim.scenarios.scenario import load_scenario

CHOSEN = {"simulation.scheme": "dopri5", "simulation.plant_step": 5e-4}
"""The scheme and step the benchmark chose (see itsense_cosim/benchmarks/__main__.py)."""


def _loop(**keys):
    return Loop(load_scenario("cylinder_38mm", {"sensor.noise": False, **keys}))


@pytest.mark.parametrize("keys", [
    {"simulation.scheme": "rk4", "simulation.plant_step": 2.5e-4, "sensor.noise": False},
    {"simulation.scheme": "dopri5", "simulation.plant_step": 5e-4, "sensor.noise": True},
], ids=["rk4-ideal-sensor", "dopri5-as-shipped"])
def test_fused_loop_equals_the_unit_by_unit_master(keys):
    """The runner's compiled loop (plant, sensor, controller fused in one C function) and
    the Master stepping the same three blocks as BlockUnits in CasADi's virtual machine
    agree to 1e-9 relative per output over 0.3 s (approach, contact, press): RK4 at
    2.5e-4 s on an ideal sensor, and the scenario as it ships (DOPRI5 with its bisections,
    the Nano17 noise and quantisation, the same samples in both)."""
    loop = Loop(load_scenario("cylinder_38mm", keys))
    n = 300
    noise = noise_samples(loop, n)
    _, ys = loop.advance(loop.x0, noise, loop.p)
    ys = ys.T
    units = [BlockUnit(b, loop.period, p=p, x0=x0) for b, p, x0 in loop_blocks(loop).values()]
    master = Master(units, CONNECTIONS, loop.period,
                    external={"sensor.noise": lambda t: noise[:, int(round(t / loop.period))]})
    try:
        got = master.run(n)
    finally:
        master.close()
    names = [c for port in loop.block.outputs for c in port.component_names()]
    want = got[names].to_numpy()
    assert want[:, names.index("plant_normal_force")].max() > 0.5  # N: contact was made
    scale = np.maximum(np.abs(want).max(axis=0), 1e-12)
    assert np.max(np.abs(ys - want) / scale) < 1e-9


def test_chosen_scheme_matches_the_cvodes_reference_loop():
    """DOPRI5 at 5e-4 s against the same closed loop with the plant integrated by CVODES
    (rtol 1e-10, atol 1e-12) across each 1 ms control period, torque held, sensor and
    controller updated between periods: link angles, normal and friction force and the
    torques within 1e-4 of their peak over 0.5 s (approach, contact onset, press, start
    of the exploration). The fused period runs in CasADi's virtual machine here: the same
    Function the runner compiles."""
    loop = _loop(**CHOSEN)
    n = 500
    x, noise = ca.MX.sym("x", loop.block.nx), ca.MX.sym("noise", 6)
    p = ca.MX.sym("p", loop.block.n_params)
    outs = loop.block.output(x, noise, p)
    step = ca.Function("period", [x, noise, p],
                       [loop.block.update(x, noise, p), ca.vertcat(*[ca.vec(o) for o in outs])])
    _, ys = step.mapaccum("run", n, [0], [0])(loop.x0, np.zeros((6, n)), loop.p)
    _, ys_ref = reference_run(loop, n * loop.period)
    errors = trajectory_errors(loop.block, np.asarray(ys).T, ys_ref)
    phases = ys_ref[:, [c for port in loop.block.outputs for c in port.component_names()]
                    .index("controller_phase")]
    assert phases.max() == 2  # the exploration has started
    assert set(errors) >= {"plant_q_0", "plant_q_1", "plant_normal_force"}
    assert errors["max"] < 1e-4, errors


def test_chosen_scheme_with_sensor_noise_matches_the_reference_before_the_breakaway():
    """With the scenario's Nano17 model (the same noise samples in both loops), the compiled
    loop as a run advances it stays within 1e-4 of the CVODES reference loop over the first
    1.1 s: contact, press and the exploration's first second (the errors stay below 1e-6
    there). Not for the whole run: the quantised readings make the loop discontinuous, and a
    difference however small flips one sooner or later. With seed 2 the two are still
    together at 1.5 s; seeds 1, 5 and 7 part at 0.33-0.41 s, early in the exploration."""
    loop = Loop(load_scenario("cylinder_38mm", {**CHOSEN, "sensor.seed": 2}))
    n = 1100
    _, ys = loop.advance(loop.x0, noise_samples(loop, n), loop.p)
    _, ys_ref = reference_run(loop, n * loop.period)
    errors = trajectory_errors(loop.block, ys.T, ys_ref)
    assert errors["max"] < 1e-4, errors
    assert parting_time(loop.block, ys.T, ys_ref, loop.period) == n * loop.period


def test_parting_time_is_the_first_period_off_by_the_threshold():
    """Against a copy changed by hand: the first period where any compared component moves
    by more than FOLLOWED of its largest reference value; the run's length when none does."""
    loop = _loop()
    ref = np.random.default_rng(3).uniform(-2.0, 2.0, (50, sum(p.size for p in
                                                                loop.block.outputs)))
    torque = output_rows(loop.block, "controller_tau").start + 1
    scale = np.abs(ref[:, torque]).max()
    moved = ref.copy()
    moved[20:, torque] += 0.9 * FOLLOWED * scale   # within the threshold
    moved[31:, torque] += 0.2 * FOLLOWED * scale   # beyond it from period 31
    assert parting_time(loop.block, moved, ref, loop.period) == pytest.approx(31 * loop.period)
    assert parting_time(loop.block, ref, ref, loop.period) == pytest.approx(50 * loop.period)


@pytest.mark.parametrize("name", COMPARED)
def test_compared_outputs_exist(name):
    """The compared outputs are outputs of the composed loop (a renamed port would make the
    accuracy check compare nothing)."""
    assert name in [port.name for port in _loop().block.outputs]
