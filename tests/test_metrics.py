"""The run's force metrics against signals whose answer is known analytically, and the
failure of a run that never presses."""

import math
import subprocess
import sys

import numpy as np
import pytest

from itsense_cosim import simulate
from itsense_cosim.errors import SimulationError
from itsense_cosim.scenarios.metrics import (
    NO_CONTACT_AFTER,
    PRESS_TOLERANCE,
    RINGING_CUTOFF,
    SETTLE_AFTER_CONTACT,
    press_failure,
    summarise,
)

PERIOD = 1e-3


def _series(force, contact_from=0.2, explore_from=0.4, tau=0.1, duration=6.0):
    time = np.arange(int(round(duration / PERIOD))) * PERIOD
    return {
        "time": time,
        "phase": np.where(time >= explore_from, 2.0, np.where(time >= contact_from, 1.0, 0.0)),
        "contact_valid": (time >= contact_from).astype(float),
        "true_normal_force": force(time),
        "true_slip_speed": np.full(time.size, 0.002),
        "tau_1": np.full(time.size, tau), "tau_2": np.full(time.size, -tau),
    }


def test_ringing_is_the_content_above_the_cutoff():
    """A 100 Hz ripple of amplitude A and a 5 Hz swing of amplitude B on f_d: the RMS error
    is sqrt((A^2 + B^2) / 2) and the ringing A / sqrt(2), less the zero-phase Butterworth's
    gain |H|^2 = 1 / (1 + (fc / f)^8) at each frequency (0.9993 at 100 Hz, 6e-8 at 5 Hz),
    over whole periods of both."""
    a, b, fd = 0.03, 0.1, 1.0
    ts = _series(lambda t: fd + a * np.sin(2 * math.pi * 100 * t) + b * np.sin(2 * math.pi * 5 * t),
                 contact_from=0.3)
    s = summarise(ts, fd, 0.002, 1.0)
    gain = 1 / (1 + (RINGING_CUTOFF / 100) ** 8)
    # The window starts 0.8 s in and runs 5.2 s: whole periods of 5 Hz and of 100 Hz.
    assert s["normal_force_rms_error_N"] == pytest.approx(math.hypot(a, b) / math.sqrt(2),
                                                          rel=1e-3)
    assert s["normal_force_ringing_N"] == pytest.approx(gain * a / math.sqrt(2), rel=5e-3)
    assert s["normal_force_max_error_N"] == pytest.approx(a + b, rel=0.02)


def test_the_window_starts_after_the_first_contact():
    """An error before SETTLE_AFTER_CONTACT after the first valid contact (the impact)
    counts for nothing; one after it counts in full."""
    fd, contact = 1.0, 0.2

    def force(t):
        return fd + np.where(t < contact + SETTLE_AFTER_CONTACT - 0.01, 0.5, 0.0)

    assert summarise(_series(force, contact_from=contact), fd, 0.002, 1.0)[
        "normal_force_rms_error_N"] == 0.0
    no_contact = _series(force, contact_from=10.0, explore_from=10.0)
    assert math.isnan(summarise(no_contact, fd, 0.002, 1.0)["normal_force_rms_error_N"])


def test_press_failure_names_the_torque_limit():
    fd, limit = 30.0, 0.6
    pressing = _series(lambda t: np.full(t.size, 1.05 * fd * (1 - PRESS_TOLERANCE)))
    assert press_failure(pressing, fd, limit, 2) == ""
    weak = _series(lambda t: np.full(t.size, 20.0), explore_from=10.0, tau=limit)
    reason = press_failure(weak, fd, limit, 2)
    assert "never came within 20%" in reason and "exploration never began" in reason
    assert "joint 1, 2 torque at control.torque_limit = 0.6 N m" in reason
    untouched = _series(lambda t: np.zeros(t.size), contact_from=10.0, explore_from=10.0)
    assert "never touched" in press_failure(untouched, fd, limit, 2)
    short = _series(lambda t: np.zeros(t.size), contact_from=10.0, explore_from=10.0,
                    duration=NO_CONTACT_AFTER - 0.01)
    assert press_failure(short, fd, limit, 2) == ""
    just_pressing = _series(lambda t: np.full(t.size, 20.0), contact_from=0.1,
                            explore_from=10.0, duration=0.1 + SETTLE_AFTER_CONTACT - 0.01)
    assert press_failure(just_pressing, fd, limit, 2) == ""


def test_a_run_that_never_presses_fails_with_its_reason(tmp_path):
    """control.normal_force = 30 N asks more than the 0.6 N m actuators give: the run fails,
    keeps its partial result (completed false, the reason), and the CLI exits 1."""
    with pytest.raises(SimulationError, match="control.torque_limit") as err:
        simulate("cylinder_38mm", progress=False, duration=1.5,
                 **{"control.normal_force": 30.0})
    summary = err.value.partial.summary
    assert summary["completed"] is False and "normal force never came" in summary["failure"]
    run = subprocess.run([sys.executable, "-m", "itsense_cosim.cli", "run", "cylinder_38mm",
                          "--set", "duration=1.5", "--set", "control.normal_force=30",
                          "--no-plots", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 1 and "control.torque_limit" in run.stderr
