"""The ringing metric's numpy Butterworth filter against scipy.signal, the independent
reference (``butter(..., output="sos")``, ``sosfreqz`` and ``sosfiltfilt``).

Tolerance: both sides compute the same linear map in floating point. The design's poles
carry a relative rounding of a few ulp, and a pole's perturbation dp moves the output by
about |x| dp sum_k k rho^(k-1) = |x| dp / (1 - rho)^2, rho the largest pole radius; the
recursions' own rounding is amplified by less than that. So each comparison allows
``64 eps max|x| / (1 - rho)^2``: a few hundred ulp of headroom for the four passes and the
padding, and still many orders below any physical content (the metric's case, 40 Hz at
1 kHz, gives 2e-12 of |x|; the differences seen are 1e-15).
"""

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import signal

from itsense_cosim.errors import ParameterError
from itsense_cosim.scenarios.butterworth import filtfilt, highpass_sections, padding
from itsense_cosim.scenarios.metrics import RINGING_CUTOFF, summarise

CASES = [(4, 40.0, 1000.0, 10000), (4, 40.0, 1000.0, 16), (2, 5.0, 1000.0, 300),
         (6, 100.0, 1000.0, 5000), (4, 40.0, 7200.0, 20000), (8, 1.0, 1000.0, 3000)]
"""(order, cutoff (Hz), sampling frequency (Hz), samples): the metric's filter, the
shortest signal it accepts, low and high orders, the Nano17's rate, poles near z = 1."""


def _tolerance(sections, scale):
    """``64 eps scale / (1 - rho)^2`` (see the module docstring)."""
    rho = max(np.abs(np.roots([1.0, a1, a2])).max() for a1, a2 in sections[:, 4:])
    return 64 * np.finfo(float).eps * scale / (1 - rho) ** 2


@pytest.mark.parametrize(("order", "cutoff", "fs", "n"), CASES)
def test_the_sections_have_scipys_response(order, cutoff, fs, n):
    """The cascade's complex frequency response equals scipy's design at 512 frequencies
    (the sections differ only in where the gain sits: scipy puts it all in the first)."""
    ours = highpass_sections(order, cutoff, fs)
    theirs = signal.butter(order, cutoff, "highpass", fs=fs, output="sos")
    _, h_ours = signal.sosfreqz(ours, worN=512, fs=fs)
    _, h_theirs = signal.sosfreqz(theirs, worN=512, fs=fs)
    np.testing.assert_allclose(h_ours, h_theirs, rtol=0, atol=_tolerance(ours, 1.0))
    np.testing.assert_array_equal(ours[:, 3], 1.0)


@pytest.mark.parametrize(("order", "cutoff", "fs", "n"), CASES)
def test_filtfilt_is_scipys_sosfiltfilt(order, cutoff, fs, n):
    """A random walk plus white noise (content at every frequency, an offset at the ends
    that the padding and the initial states must handle) filtered both ways."""
    rng = np.random.default_rng(n)
    x = np.cumsum(rng.normal(size=n)) + rng.normal(size=n)
    ours = highpass_sections(order, cutoff, fs)
    want = signal.sosfiltfilt(signal.butter(order, cutoff, "highpass", fs=fs, output="sos"), x)
    assert padding(ours) == 3 * (2 * len(ours) + 1)
    np.testing.assert_allclose(filtfilt(ours, x), want, rtol=0,
                               atol=_tolerance(ours, np.abs(x).max()))


def test_the_ringing_metric_is_as_with_scipy():
    """The metric of a recorded-like force (an impact, a 100 Hz ripple decaying, a slow
    swing) equals the RMS of scipy's sosfiltfilt of the same window."""
    period, fd = 1e-3, 1.0
    time = np.arange(4000) * period
    force = fd + 0.05 * np.exp(-time) * np.sin(2 * math.pi * 100 * time) + 0.1 * np.sin(time)
    ts = {"time": time, "phase": np.full(time.size, 2.0), "contact_valid": np.ones(time.size),
          "true_normal_force": force, "true_slip_speed": np.full(time.size, 0.002)}
    got = summarise(ts, fd, 0.002, 1.0)["normal_force_ringing_N"]
    err = force[time >= 0.5 - period / 2] - fd
    sos = signal.butter(4, RINGING_CUTOFF, "highpass", fs=1 / period, output="sos")
    want = float(np.sqrt(np.mean(signal.sosfiltfilt(sos, err) ** 2)))
    sections = highpass_sections(4, RINGING_CUTOFF, 1 / period)
    assert got == pytest.approx(want, rel=0, abs=_tolerance(sections, np.abs(err).max()))


def test_bad_designs_and_signals_are_named():
    with pytest.raises(ParameterError, match="order: expected an even integer"):
        highpass_sections(3, 40.0, 1000.0)
    with pytest.raises(ParameterError, match=r"cutoff: expected a frequency in \(0, 500\)"):
        highpass_sections(4, 600.0, 1000.0)
    sections = highpass_sections(4, 40.0, 1000.0)
    with pytest.raises(ParameterError, match="x: expected a signal of more than 15 samples"):
        filtfilt(sections, np.zeros(15))


def test_the_metrics_do_not_import_scipy_signal():
    """scipy.signal brings scipy.stats, optimize and integrate: most of a run's imports."""
    code = ("import sys, itsense_cosim.scenarios.metrics; "
            "print(sorted(m for m in sys.modules if m.startswith('scipy.signal')))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True).stdout
    assert out.strip() == "[]"
