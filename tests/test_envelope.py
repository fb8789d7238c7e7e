"""The operating envelope, defined once (itsense_cosim.design.envelope): the sweep file
that samples it, the linked friction pairs, and the hold after explore_length."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from itsense_cosim import simulate
from itsense_cosim.design.envelope import ENVELOPE, FIXED, envelope_points
from itsense_cosim.scenarios.scenario import load_scenario
from itsense_cosim.sweep import load_sweep, sweep_from_dict

SWEEP = Path(__file__).parents[1] / "scenarios" / "sweeps" / "envelope.toml"


def test_the_envelope_sweep_file_is_the_envelope():
    """scenarios/sweeps/envelope.toml holds exactly the envelope's tables (200 points from
    seed 1), so the two cannot drift apart."""
    raw = tomllib.loads(SWEEP.read_text())
    want = ENVELOPE.sweep(200, 1)
    assert raw["scenario"] == want["scenario"]
    assert raw["fixed"] == want["fixed"] == FIXED
    assert raw["random"] == want["random"]
    spec = load_sweep(SWEEP)
    assert spec.variations() == [{k: v for k, v in p.items() if k not in FIXED}
                                 for p in envelope_points(200, 1)]


def test_points_cover_the_envelope():
    points = envelope_points(200, 1)
    radius = np.array([p["object.radius"] for p in points])
    speed = np.array([p["control.tangential_speed"] for p in points])
    assert ENVELOPE.radius[0] <= radius.min() and radius.max() <= ENVELOPE.radius[1]
    assert ENVELOPE.tangential_speed[0] <= speed.min()
    assert speed.max() <= ENVELOPE.tangential_speed[1]
    assert {(p["plant.friction_mu_s"], p["plant.friction_mu_c"]) for p in points} \
        == set(ENVELOPE.friction)
    assert all(p["plant.joint1_stiffness"] == p["plant.joint2_stiffness"] for p in points)
    assert {p["control.friction_compensation"] for p in points} == {False, True}


def test_a_linked_key_takes_one_value_each_from_a_list():
    spec = sweep_from_dict({"scenario": "cylinder_38mm", "grid": {
        "plant.friction_mu_s+plant.friction_mu_c": [[0.9, 0.7], [1.0, 0.5]],
        "plant.joint1_stiffness+plant.joint2_stiffness": [20.0]}})
    assert spec.variations() == [
        {"plant.friction_mu_s": 0.9, "plant.friction_mu_c": 0.7,
         "plant.joint1_stiffness": 20.0, "plant.joint2_stiffness": 20.0},
        {"plant.friction_mu_s": 1.0, "plant.friction_mu_c": 0.5,
         "plant.joint1_stiffness": 20.0, "plant.joint2_stiffness": 20.0}]


def test_a_slide_holds_after_explore_length():
    """With explore_length 3 mm at 2 mm/s the target stops 1.5 s into the exploration: the
    controller's phase turns to hold (3), the target no longer moves, the force is kept, and
    the slip metrics count the sliding only."""
    r = simulate("cylinder_38mm", duration=3.0, progress=False,
                 **{"control.explore_length": 0.003, "sensor.noise": False})
    ts = r.timeseries
    phase = ts["phase"].to_numpy()
    explore, hold = phase == 2, phase == 3
    assert hold.any() and explore.any()
    assert np.all(np.diff(phase) >= 0)
    assert explore.sum() * 1e-3 == pytest.approx(0.003 / 0.002, abs=2e-3)
    target = ts[["target_x", "target_y"]].to_numpy()[hold]
    assert np.ptp(target, axis=0).max() < 2e-4
    assert abs(ts["true_normal_force"].to_numpy()[hold][-200:].mean() - 1.0) < 0.02
    assert r.summary["exploration_time_s"] == pytest.approx(explore.sum() * 1e-3)


def test_the_controller_meets_the_acceptance_on_twelve_envelope_points():
    """The first 12 points of scenarios/sweeps/envelope.toml, simulated as shipped (Nano17
    noise, each point's seed): ringing within 2 % of f_d and the RMS force error within 5 %
    (compensated) or 8 % (uncompensated) at every one, with the robust gains the controller
    ships; the nominal design (its gains, on actuators without the drivers' damping) fails
    some of the same points."""
    from itsense_cosim.design.robust import NOMINAL, NOMINAL_ACTUATORS, acceptance

    points = envelope_points(200, 1)[:12]
    judged = [acceptance(point) for point in points]
    bad = [(k, round(a.rms, 4), round(a.ringing, 4), a.failure) for k, a in enumerate(judged)
           if not a.ok]
    assert not bad
    assert not all(acceptance({**point, **NOMINAL_ACTUATORS}, NOMINAL).ok for point in points)


def test_the_joint_damping_grows_with_the_latency_the_controller_knows():
    """Compensated slides behind a slow sensor: envelope point 98 (4.3 ms) and the
    compensated stick-slip scenario with stiff joints (100 N m/rad) behind 10 ms, twice the
    envelope's. The controller's damping grows with the latency it knows beyond
    damping_latency (and the force prediction reads it); a controller told the latency is 0
    (model_error.sensor_latency = -latency) keeps the design's damping and rings more than
    twice as much at both (measured 0.04 % against 0.33 % of f_d, and 0.12 % against 1.2 %):
    the reference is the same loop without the schedule."""
    from itsense_cosim.design.robust import acceptance

    point = envelope_points(200, 1)[98]
    assert point["control.friction_compensation"] and point["sensor.latency"] > 0.004
    unaware = {"model_error.sensor_latency": -point["sensor.latency"]}
    assert acceptance({**point, **unaware}).ringing > 2 * acceptance(point).ringing
    slow = {"duration": 6.0, "plant.joint1_stiffness": 100.0, "plant.joint2_stiffness": 100.0,
            "sensor.latency": 0.01}
    ringing = [simulate("stick_slip_compensated", progress=False, **slow, **extra).summary[
        "normal_force_ringing_N"] for extra in ({}, {"model_error.sensor_latency": -0.01})]
    assert ringing[1] > 2 * ringing[0]


def test_the_force_prediction_carries_the_jamming_slide_behind_latency():
    """Envelope point 111, a compensated slide round an 18 mm cylinder behind 4.7 ms of
    latency, jams as the contact turns round it; it meets the acceptance because the force
    law's integral reads the force predicted ahead from the actuator rates, and without the
    prediction (force_prediction = 0) its RMS error is above 5 % of f_d. Uncompensated, the
    prediction is off: the run is the same with and without it."""
    from itsense_cosim.design.robust import acceptance

    point = envelope_points(200, 1)[111]
    assert point["control.friction_compensation"] and point["sensor.latency"] > 0.0045
    assert acceptance(point).ok
    assert acceptance({**point, "control.force_prediction": 0.0}).rms > 0.05
    plain = {**point, "control.friction_compensation": False}
    assert acceptance(plain) == acceptance({**plain, "control.force_prediction": 0.0})


def test_a_modelled_latency_below_zero_names_the_key():
    from itsense_cosim.errors import ScenarioError

    with pytest.raises(ScenarioError, match=r"model_error\.sensor_latency: expected an error "
                       r"leaving the modelled latency >= 0 s"):
        simulate("cylinder_38mm", progress=False, **{"model_error.sensor_latency": -0.002})


def test_a_held_compensated_slide_meets_the_margins_once_the_compensation_fades():
    """Held (envelope point 7 at 6 s: 15 mm explored in 3.2 s), the tip sticks and the
    compensation is a positive feedback of the friction the servo applies, of gain g: kept
    at g = 0.9 with the position integral still winding against the stuck tip, the
    position loop's gain may rise only about 1/g, between 20 log10(1/0.9) = 0.9 dB and
    20 log10(1/0.8) = 1.9 dB (the servo's own stiffness adds a little); faded out and the
    integral stopped (the defaults), the state meets PM 45 deg and GM 6 dB both ways in
    both channels."""
    from itsense_cosim.design.margin_map import margin_rows

    point = envelope_points(200, 1)[7]
    assert point["control.friction_compensation"]
    kept = margin_rows({**point, "control.hold_compensation_gain": 0.9,
                        "control.hold_integration": 1.0}, 7, {}, times=(6.0,))
    faded = margin_rows(point, 7, {}, times=(6.0,))
    assert {r["phase"] for r in kept + faded} == {3}
    rise = next(r["gain_rise_db"] for r in kept if r["channel"] == "position")
    assert 20 * np.log10(1 / 0.9) < rise < 20 * np.log10(1 / 0.8)
    assert all(r["meets"] for r in faded)


def test_a_held_slide_keeps_its_contact_without_winding_against_stiction():
    """Envelope point 112 at noise seed 4 (1.96 N, compensated, stiff joints): held after
    its 15 mm, the tip sticks short of the target. Compared with the same run whose position
    integral keeps winding while it holds: there the tangential load creeps up to 82 % of
    the normal force over 4.7 s until the tip breaks away at up to 0.18 m/s and the contact
    is lost (RMS error 5.6 % of f_d); with the integral stopped (the default) the normal
    force stays within 10 % of f_d to the end and the RMS error within 1 %."""
    point = {**envelope_points(200, 1)[112], "sensor.seed": 4}
    assert point["control.friction_compensation"]
    f_d = point["control.normal_force"]
    winding = simulate("cylinder_38mm", progress=False,
                       **{**point, "control.hold_integration": 1.0})
    held = simulate("cylinder_38mm", progress=False, **point)
    assert winding.timeseries["true_normal_force"].to_numpy()[3000:].min() < 0.1 * f_d
    force = held.timeseries["true_normal_force"].to_numpy()[3000:]
    assert np.abs(force - f_d).max() < 0.1 * f_d
    assert held.summary["normal_force_rms_error_N"] < 0.01 * f_d


@pytest.mark.parametrize("name", ["sphere_3d", "ellipsoid_3d", "cylinder_3d_tilted"])
def test_the_spatial_fingers_scenarios_ring_within_the_envelopes_limit(name):
    """The envelope is the planar finger's; the three-joint spatial finger of the 3-D
    built-in scenarios runs the same defaults and must not ring more than the envelope
    allows (2 % of f_d above 40 Hz): measured 0.9-1.4 % over seeds 1-8. All the damping in
    the motor drivers would ring the compensated slides; with 0.019 N m s/rad in the
    controller alone these rang at 2.2-2.5 %."""
    from itsense_cosim.design.robust import RINGING_LIMIT

    s = simulate(name, progress=False).summary
    assert s["normal_force_ringing_N"] <= RINGING_LIMIT * load_scenario(name).get(
        "control.normal_force")


def test_stiff_joints_behind_twice_the_envelopes_latency_do_not_ring():
    """The corner of the compensation-benefit map (100 N m/rad behind 10 ms, twice the
    envelope's), over a whole 10 s stick-slip run, with and without compensation: the force
    rings within the envelope's 2 % of f_d (measured 1.2 % and 0.22 %). Before the motor
    drivers took their share of the damping it rang at 39 % and 75 %: the 1 kHz loop's
    damping reached the stiff joints' 210-280 Hz elastic modes a period late."""
    slow = {"plant.joint1_stiffness": 100.0, "plant.joint2_stiffness": 100.0,
            "sensor.latency": 0.01}
    for name in ("stick_slip_uncompensated", "stick_slip_compensated"):
        s = simulate(name, progress=False, **slow).summary
        assert s["normal_force_ringing_N"] <= 0.02 * load_scenario(name).get(
            "control.normal_force"), name
