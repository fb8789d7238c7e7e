"""The margin map (:mod:`itsense_cosim.design.margin_map`) and the two-way gain margins.

The gain margins read from a frequency response are checked against the closed loop's own
poles: the gain factors at which ``feedback(k L)`` turns unstable, found by bisection on
the eigenvalues. The envelope rows are checked against python-control's
``stability_margins``, which reports the nearer of the two gain margins.
"""

import math
from pathlib import Path

import control
import numpy as np
import pandas as pd
import pytest

from itsense_cosim.design.envelope import envelope_points
from itsense_cosim.design.margin_map import (
    CAUSES,
    GAIN_MARGIN_DB,
    GROWTH_LIMIT,
    PHASE_MARGIN_DEG,
    main,
    margin_rows,
    summary_lines,
    write_margin_map,
)
from itsense_cosim.design.margins import gain_margins_both_ways
from itsense_cosim.errors import ParameterError

PERIOD = 1e-3


def _stable(loop, k) -> bool:
    closed = control.feedback(k * loop, 1)
    return bool(np.all(np.abs(np.linalg.eigvals(closed.A)) < 1))


def _edge(loop, stable_k, unstable_k) -> float:
    """The gain factor between a stable and an unstable one where the loop turns, by
    bisection in log k on the closed-loop poles."""
    lo, hi = math.log(stable_k), math.log(unstable_k)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _stable(loop, math.exp(mid)) else (lo, mid)
    return math.exp(0.5 * (lo + hi))


def _response(loop, points=20000):
    w = np.geomspace(0.1, math.pi / PERIOD, points)
    return np.array([complex(loop(np.exp(1j * x * PERIOD))) for x in w])


def test_both_gain_margins_are_where_the_closed_loop_poles_leave_the_unit_circle():
    """A conditionally stable loop (a triple integrator with a double lead, sampled): it
    goes unstable when its gain rises by about 5.4 and when it falls by about 17."""
    s = control.tf("s")
    loop = control.c2d(control.ss(30 * (s + 3) ** 2 / (s**3 * (0.01 * s + 1) ** 2)), PERIOD)
    assert _stable(loop, 1.0)
    rise, fall = gain_margins_both_ways(_response(loop))
    want_rise = 20 * math.log10(_edge(loop, 1.0, 100.0))
    want_fall = -20 * math.log10(_edge(loop, 1.0, 1e-4))
    # Linear interpolation of Im L over a 20,000-point grid: far below 0.01 dB.
    assert rise == pytest.approx(want_rise, abs=0.01)
    assert fall == pytest.approx(want_fall, abs=0.01)


def test_a_sampled_lag_crosses_only_at_nyquist():
    """ZOH of ``2 / (s + 1)``: ``G(z) = 2 (1 - a) / (z - a)``, ``a = exp(-T)``, is real and
    negative at ``z = -1`` only; the closed-loop pole ``a - 2 k (1 - a)`` reaches -1 at
    ``k = (1 + a) / (2 (1 - a))``. No fall of the gain destabilises it."""
    s = control.tf("s")
    loop = control.c2d(control.ss(2 / (s + 1)), PERIOD)
    a = math.exp(-PERIOD)
    rise, fall = gain_margins_both_ways(_response(loop, 2000))
    assert rise == pytest.approx(20 * math.log10((1 + a) / (2 * (1 - a))), abs=1e-6)
    assert fall == math.inf


@pytest.fixture(scope="module")
def rows():
    return margin_rows(envelope_points(200, 1)[1], 1, {}, times=(1.0, 3.0))


def test_rows_of_an_envelope_point_agree_with_python_control(rows):
    """Two states, two channels; python-control's gain margin is the nearer of ours."""
    assert [(r["time"], r["channel"]) for r in rows] == [
        (1.0, "force"), (1.0, "position"), (3.0, "force"), (3.0, "position")]
    for r in rows:
        assert r["point"] == 1 and r["object.radius"] == envelope_points(200, 1)[1][
            "object.radius"]
        nearer = min(r["gain_rise_db"], r["gain_fall_db"])
        if math.isfinite(nearer):
            # python-control interpolates its FRD differently: agree to a tenth of a dB.
            assert abs(r["gain_margin_db"]) == pytest.approx(nearer, abs=0.1)
        assert r["meets"] == (r["stable"] and r["phase_margin_deg"] >= 45
                              and nearer >= 6)
    assert len(summary_lines(rows)) == 4 + min(5, sum(r["stable"] for r in rows))
    assert all(r["cause"] == "" if r["meets"] else r["cause"] in CAUSES for r in rows)


def test_a_state_without_a_linearisation_is_a_row_of_nan_margins(rows, monkeypatch):
    """A state whose Jacobians are not finite (here a NaN state; in a run, the tip leaving
    the surface, where the Hunt-Crossley force has no derivative) has no margins: margins_at
    refuses it, and the map keeps it as NaN margins, neither stable nor on target, counted
    apart in the summary."""
    from itsense_cosim.design import margin_map
    from itsense_cosim.design.loop_design import design_loop
    from itsense_cosim.design.margins import broken_loop, margins_at
    from itsense_cosim.errors import LinearisationError

    point = envelope_points(200, 1)[1]
    loop = design_loop(margin_map.BASE_SCENARIO, point)
    x = np.full(np.asarray(loop.x0).size, np.nan)
    with pytest.raises(LinearisationError, match="not finite"):
        margins_at(loop, broken_loop(loop), x)

    def refuse(*_):
        raise LinearisationError("margins: not finite")

    monkeypatch.setattr(margin_map, "margins_at", refuse)
    kept = margin_rows(point, 1, {}, times=(1.0,))
    assert [r["channel"] for r in kept] == ["force", "position"]
    assert all(not r["linearised"] and not r["stable"] and not r["meets"]
               and math.isnan(r["phase_margin_deg"]) for r in kept)
    assert all(r["linearised"] for r in rows)
    assert "1 without a linearisation" in summary_lines(rows + kept)[0]


def _meets_with(point, overrides, time) -> dict:
    """Per channel, whether the state of ``point``'s run at ``time`` meets the targets in the
    loop built from the scenario with ``overrides`` on top: the cause removed by its keys,
    not by patching the parameter vector as miss_causes does."""
    from itsense_cosim.design.loop_design import design_loop
    from itsense_cosim.design.margin_map import BASE_SCENARIO
    from itsense_cosim.design.margins import broken_loop, margins_at, run_states

    (x,) = run_states(design_loop(BASE_SCENARIO, point), [time])
    loop = design_loop(BASE_SCENARIO, {**point, **overrides})
    return {channel: (math.log(m.spectral_radius) / loop.period <= GROWTH_LIMIT
                      and m.phase_margin_deg >= PHASE_MARGIN_DEG
                      and min(m.gain_rise_db, m.gain_fall_db) >= GAIN_MARGIN_DB)
            for channel, m in margins_at(loop, broken_loop(loop), x).items()}


def test_a_miss_is_put_down_to_the_cause_whose_removal_meets_the_targets():
    """At 1 s, point 2 (compensated, creeping at 0.2 mm/s) misses in the position channel
    by eq. 5's term, and point 20 (uncompensated, sliding at 2.2 mm/s, just above the
    Stribeck speed) in both channels by the friction's fall with speed. Checked against the
    same states linearised in loops built with that cause removed by scenario keys; the
    shipped map (design/margin_map.csv) gives the same causes."""
    points = envelope_points(200, 1)
    compensated = {r["channel"]: r for r in margin_rows(points[2], 2, {}, times=(1.0,))}
    assert compensated["force"]["meets"] and compensated["force"]["cause"] == ""
    assert compensated["position"]["cause"] == "eq5"
    assert _meets_with(points[2], {"control.compensation_gain": 0.0}, 1.0)["position"]
    sliding = margin_rows(points[20], 20, {}, times=(1.0,))
    assert [r["cause"] for r in sliding] == ["stribeck", "stribeck"]
    mu_c = points[20]["plant.friction_mu_c"]
    assert all(_meets_with(points[20], {"plant.friction_mu_s": mu_c}, 1.0).values())
    assert "eq5 0, stribeck 1" in summary_lines(sliding)[1]
    shipped = pd.read_csv(Path(__file__).resolve().parents[1] / "design" / "margin_map.csv")
    for row in [*compensated.values(), *sliding]:
        (mine,) = shipped[(shipped["point"] == row["point"]) & (shipped["time"] == 1.0)
                          & (shipped["channel"] == row["channel"])].to_dict("records")
        assert (mine["cause"] if isinstance(mine["cause"], str) else "") == row["cause"]


def test_bad_point_counts_are_refused(tmp_path, capsys):
    with pytest.raises(ParameterError, match="points"):
        write_margin_map(tmp_path / "m.csv", points=0)
    assert main([str(tmp_path / "m.csv"), "--points", "500"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "points" in err
    assert not (tmp_path / "m.csv").exists()


def test_the_shipped_margin_map_is_the_present_design():
    """design/margin_map.csv against margin_rows recomputed at two of its states: a changed
    controller or plant must regenerate it. The tolerance is far above what another CPU's
    rounding moves a 1 s state by, far below what a design change moves a margin by. The
    points: a cylinder without compensation, a sphere with compensation behind 4.9 ms."""
    shipped = pd.read_csv(Path(__file__).resolve().parents[1] / "design" / "margin_map.csv")
    brokens = {}
    for index in (0, 6):
        for row in margin_rows(envelope_points(200, 1)[index], index, brokens, times=(1.0,)):
            (mine,) = shipped[(shipped["point"] == index) & (shipped["time"] == 1.0)
                              & (shipped["channel"] == row["channel"])].to_dict("records")
            assert mine["stable"] == row["stable"] and mine["meets"] == row["meets"]
            assert (mine["cause"] if isinstance(mine["cause"], str) else "") == row["cause"]
            for key in ("phase_margin_deg", "gain_rise_db", "gain_fall_db", "mode_hz"):
                assert mine[key] == pytest.approx(row[key], abs=1e-3), (index, key)
            assert mine["disk_margin"] == pytest.approx(row["disk_margin"], rel=1e-4)


def test_the_elastic_modes_cost_the_shipped_design_no_margin():
    """On design/margin_map.csv (held to the code by the test above): the stable states that
    miss the targets with a crossover above 40 Hz, where the joints' elastic modes and the
    damping's own loop sit, are at most 1 % of them, both channels counted (2 of 1532 with
    the motor drivers' damping; 196 of 1536 with all of it in the 1 kHz controller)."""
    shipped = pd.read_csv(Path(__file__).resolve().parents[1] / "design" / "margin_map.csv")
    stable = shipped[shipped["stable"]]
    high = stable[~stable["meets"] & (((stable["phase_margin_deg"] < 45)
                                       & (stable["gain_crossover_hz"] > 40))
                                      | ((stable["gain_rise_db"] < 6)
                                         & (stable["phase_crossover_hz"] > 40)))]
    assert len(stable) > 700
    assert len(high) <= 0.01 * len(stable)
