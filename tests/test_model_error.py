"""Model errors and sensor imperfections: the scenario keys, what they set, the sensor's
calibration errors in both sensor models, the controller's tare, and the combined case of
the issue on cylinder_38mm."""

import numpy as np
import pytest

from itsense_cosim import simulate
from itsense_cosim.errors import ScenarioError
from itsense_cosim.scenarios.imperfections import COMBINED, contact_point_error
from itsense_cosim.scenarios.loop import Loop
from itsense_cosim.scenarios.reconstruction import Reconstruction
from itsense_cosim.scenarios.scenario import load_scenario
from itsense_cosim.sensing import ForceTorqueSensor
from itsense_cosim.sensing.sensor_block import sensor_block, sensor_parameters


@pytest.mark.parametrize("key, value, fragment", [
    ("model_error.link_lengths", 0.9, "model_error.link_lengths: expected a number in 1 >= "
     "-0.5 and <= 0.5, got 0.9"),
    ("model_error.joint_stiffness", -1.0, "model_error.joint_stiffness: expected a number in "
     "1 > -1"),
    ("model_error.tip_radius", "1 cm", "model_error.tip_radius: expected a number in m >= "
     "-0.005 and <= 0.005, got 0.01"),
    ("model_error.contact_stiffness", "0.3 N", "model_error.contact_stiffness: unit 'N' is "
     "not a unit of 1"),
    ("model_error.offset", 0.1, "model_error.offset: unknown key"),
    ("sensor.bias_force", [0.05, 0.0], "sensor.bias_force: expected a list of 3 numbers in N"),
    ("sensor.bias_torque", [0.0, 0.0, 1.0], "sensor.bias_torque[2]: expected a list of 3 "
     "numbers in N m >= -0.1 and <= 0.1, got 1"),
    ("sensor.bias_drift", ["1 mN", 0, 0], "sensor.bias_drift[0]: unit 'mN' is not a unit of "
     "N/s"),
    ("sensor.scale_error", 0.6, "sensor.scale_error: expected a number in 1 >= -0.5 and <= "
     "0.5, got 0.6"),
    ("sensor.crosstalk", True, "sensor.crosstalk: expected a number in 1, got a boolean"),
    ("control.tare", 1, "control.tare: expected true or false, got 1"),
])
def test_a_bad_value_gets_one_line_naming_the_key(key, value, fragment):
    with pytest.raises(ScenarioError) as err:
        load_scenario("cylinder_38mm", {key: value})
    lines = str(err.value).splitlines()
    assert len(lines) == 1 and fragment in lines[0], lines


def test_defaults_are_a_perfect_model_and_a_tared_sensor():
    v = load_scenario("cylinder_38mm").values
    assert v["model_error"] == {"link_lengths": 0.0, "joint_stiffness": 0.0,
                                "tip_radius": 0.0, "contact_stiffness": 0.0,
                                "sensor_latency": 0.0}
    assert v["sensor"]["bias_force"] == v["sensor"]["bias_torque"] == (0.0, 0.0, 0.0)
    assert v["sensor"]["bias_drift"] == (0.0, 0.0, 0.0)
    assert v["sensor"]["scale_error"] == v["sensor"]["crosstalk"] == 0.0
    assert v["control"]["tare"] is True
    assert load_scenario("cylinder_38mm", {"sensor.bias_drift": ["2 mN/s", 0, 0]}).values[
        "sensor"]["bias_drift"] == pytest.approx((2e-3, 0.0, 0.0))


def test_model_errors_set_the_controllers_and_estimators_model():
    """Link lengths and joint stiffnesses scaled, the tip radius moved, the penetration
    correction's pad stiffness scaled; the plant and the sensor block get the imperfections
    of the [sensor] table, in the run-time parameters of the same compiled structure."""
    changes = {"model_error.link_lengths": 0.02, "model_error.joint_stiffness": 0.2,
               "model_error.tip_radius": 2e-4, "model_error.contact_stiffness": 0.3,
               "sensor.bias_force": [0.05, -0.03, 0.02], "sensor.scale_error": 0.01,
               "sensor.crosstalk": 0.005, "sensor.bias_drift": [1e-3, 0, 0]}
    exact, wrong = Loop(load_scenario("cylinder_38mm")), Loop(load_scenario("cylinder_38mm",
                                                                             changes))
    assert wrong.block is exact.block
    np.testing.assert_array_equal(wrong.p_plant, exact.p_plant)
    plant = exact.model.parameter_set.as_dict(exact.p_plant)
    ctrl = wrong.blocks[2]
    p = dict(zip([q.name for q in ctrl.parameters], wrong.p[-len(ctrl.parameters):],
                 strict=True))
    for i in (1, 2):
        assert p[f"model_link{i}_length"] == pytest.approx(1.02 * plant[f"link{i}_length"])
        assert p[f"model_joint{i}_stiffness"] == pytest.approx(1.2 * plant[f"joint{i}_stiffness"])
    assert p["model_tip_radius"] == pytest.approx(plant["tip_radius"] + 2e-4)
    assert p["model_tip_offset"] == plant["tip_offset"]
    assert Reconstruction.for_loop(wrong).contact_stiffness == pytest.approx(
        1.3 * plant["contact_stiffness"])
    sensor = wrong.blocks[1]
    start = len(wrong.p_plant)
    s = dict(zip([q.name for q in sensor.parameters], wrong.p[start:start + len(sensor.parameters)],
                 strict=True))
    assert (s["force_bias_x"], s["force_bias_y"], s["force_bias_z"]) == (0.05, -0.03, 0.02)
    assert (s["scale_error"], s["crosstalk"], s["force_drift_x"]) == (0.01, 0.005, 1e-3)


def test_sensor_block_reads_as_the_numpy_sensor_with_calibration_errors_and_drift():
    """Scale error, crosstalk, bias and drift: the control-rate block and the numpy model
    sampled at the same rate read the same, and both equal the calibration matrix's form."""
    period = 1e-3
    sensor = ForceTorqueSensor.ideal(force_bias=[0.05, -0.03, 0.02],
                                     torque_bias=[1e-4, -1e-4, 5e-5],
                                     force_drift=[1e-3, 0.0, -2e-3], scale_error=0.01,
                                     crosstalk=0.02, sample_rate=1 / period)
    block = sensor_block(period, max_latency=0.0)
    p = sensor_parameters(block, sensor, 0.0)
    state = sensor.new_state(0)
    rng = np.random.default_rng(4)
    x = np.zeros(block.nx)
    for k in range(50):
        f, m = rng.normal(size=3), rng.normal(size=3) * 1e-3
        args = dict(force_true=f, torque_true=m, noise=np.zeros(6))
        out = block.test_output(x, p, **args)
        x = block.test_update(x, p, **args)
        f_np, m_np = state.measure(f, m, period if k else 0.0)
        want = sensor.calibration @ np.concatenate([f, m]) + np.concatenate(
            [sensor.force_bias, sensor.torque_bias]) + k * period * np.concatenate(
            [sensor.force_drift, np.zeros(3)])
        np.testing.assert_allclose(np.concatenate([out["force"], out["torque"]]), want,
                                   rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(np.concatenate([f_np, m_np]), want, rtol=1e-12, atol=1e-15)
    assert sensor.calibration[0, 1] == pytest.approx(1.01 * 0.02)
    assert sensor.calibration[0, 3] == 0.0


def test_tare_changes_nothing_without_an_offset_and_removes_one():
    """On an ideal sensor the tare reads exactly zero: the run is the same bit for bit; with
    an offset of 50 mN (the contact threshold) the untared loop mistakes it for contact and
    never explores, the tared one explores with the normal force of the run without it."""
    base = {"sensor.noise": False, "duration": 1.0}
    off = simulate("cylinder_38mm", progress=False, **base, **{"control.tare": False})
    on = simulate("cylinder_38mm", progress=False, **base)
    cols = ["true_normal_force", "sensed_contact_point_x", "tau_1", "tau_2"]
    np.testing.assert_array_equal(on.timeseries[cols].to_numpy(),
                                  off.timeseries[cols].to_numpy())
    bias = {**base, "sensor.bias_force": [0.03, -0.06, 0.0],
            "sensor.bias_torque": [0.0, 0.0, 2e-4]}
    tared = simulate("cylinder_38mm", progress=False, **bias)
    assert tared.summary["exploration_time_s"] == on.summary["exploration_time_s"]
    assert abs(tared.summary["normal_force_rms_error_N"]
               - on.summary["normal_force_rms_error_N"]) < 2e-3
    assert contact_point_error(tared) < contact_point_error(on) + 5e-6
    untared = simulate("cylinder_38mm", progress=False, **bias, **{"control.tare": False})
    assert untared.summary["exploration_time_s"] < on.summary["exploration_time_s"] - 0.05 \
        or contact_point_error(untared) > 10 * contact_point_error(on)


@pytest.fixture(scope="module")
def combined():
    """The issue's combined case, the full 10 s (under a second a run once compiled)."""
    return {shape: simulate("cylinder_38mm", progress=False,
                            **{**COMBINED, "estimator.shape": shape})
            for shape in ("sphere", "general")}


def test_combined_case_general_conic_within_one_and_a_half_millimetres(combined):
    """Link lengths +2 %, joint stiffnesses +20 %, tip radius +0.2 mm, pad stiffness +30 %,
    a force and torque offset and a 1 % gain error, the sensor tared: a general conic's
    radius within 1.5 mm with the scenario's estimator (online least squares)."""
    general = combined["general"].summary
    assert general["completed"]
    assert general["radius_error_m"] <= 1.5e-3


def test_combined_case_circle_radius_within_half_a_millimetre(combined):
    """With the circle prior the radius is within 0.5 mm, and what the combined errors
    leave is no more than the kinematic model's share and 0.1 mm: links 2 % long scale the
    explored arc and its radius (2-3 %, about 0.53 mm alone), which neither a tare nor the
    sensor's calibration can remove; the tip radius's +0.2 mm partly offsets it."""
    links = simulate("cylinder_38mm", progress=False, **{"model_error.link_lengths": 0.02,
                                                         "estimator.shape": "sphere"})
    kinematic = links.summary["radius_error_m"]
    assert 0.02 * 0.019 <= kinematic <= 0.03 * 0.019
    circle = combined["sphere"].summary
    assert circle["completed"] and circle["radius_error_m"] <= 0.5e-3
    assert circle["radius_error_m"] <= kinematic + 1e-4


def test_combined_case_force_as_with_a_perfect_model(combined):
    """The tare removes the offset, so the normal force is held as well as with a perfect
    model and sensor (within 10 % of that run's RMS error, plus the 1 % gain error)."""
    perfect = simulate("cylinder_38mm", progress=False).summary["normal_force_rms_error_N"]
    rms = combined["sphere"].summary["normal_force_rms_error_N"]
    assert rms <= 1.1 * perfect + 0.01


def test_combined_case_force_within_8_percent(combined):
    """The issue's acceptance: the force RMS error within 8 % of f_d (uncompensated, as the
    paper's experiment ran)."""
    assert combined["sphere"].summary["normal_force_rms_error_N"] <= 0.08 * 1.0
