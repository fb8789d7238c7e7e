"""The robust design's tools (itsense_cosim.design.robust): the acceptance of a run and the
coordinate search, the latter on a score whose minimum is known."""

import math

import pytest

from itsense_cosim.design import robust


def test_acceptance_limits_follow_the_compensation():
    a = robust.Acceptance(rms=0.06, ringing=0.01, rms_limit=robust.RMS_LIMIT_UNCOMPENSATED,
                          failure="")
    assert a.ok and a.excess == 0.0
    b = robust.Acceptance(rms=0.06, ringing=0.03, rms_limit=robust.RMS_LIMIT_COMPENSATED,
                          failure="")
    assert not b.ok and b.excess == pytest.approx(0.2 + 0.5)
    c = robust.Acceptance(rms=math.inf, ringing=math.inf, rms_limit=0.05, failure="stopped")
    assert not c.ok and c.excess == 12.0


def test_coordinate_search_reaches_a_known_minimum(monkeypatch):
    """On a separable score with its minimum at kp = 0.4, ki = 20 (inside the bounds and
    within the search's reach, a factor 4 of the start: each pass moves a parameter one step
    at most, 2, then sqrt 2, ...), it ends within a factor 2^(1/4) of both."""
    def score(gains, points):
        return 0, math.log(gains["kp"] / 0.4) ** 2 + math.log(gains["ki"] / 20) ** 2

    monkeypatch.setattr(robust, "envelope_score", score)
    lines = []
    best = robust.coordinate_search({"kp": 0.15, "ki": 8.0}, [], {"kp": (0.01, 10.0),
                                                                 "ki": (1.0, 100.0)},
                                    sweeps=6, log=lines.append)
    assert abs(math.log(best["kp"] / 0.4)) <= math.log(2) / 4
    assert abs(math.log(best["ki"] / 20)) <= math.log(2) / 4
    assert lines


def test_the_defaults_are_the_robust_design():
    from itsense_cosim.control.hybrid import controller_parameters

    defaults = {p.name: p.default for p in controller_parameters()}
    assert set(robust.ROBUST) == set(robust.NOMINAL) == set(robust.START)
    assert all(defaults[k] == v for k, v in robust.ROBUST.items())
    assert all(low <= robust.ROBUST[k] <= high for k, (low, high) in robust.SEARCH_SPACE.items())
