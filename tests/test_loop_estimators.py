"""The online estimators inside the compiled period function
(:mod:`itsense_cosim.scenarios.loop_estimators`).

Each is checked against the path that does not use the loop's states: the same recorded
rows fed to fresh estimators after each chunk, which prepare the contacts with numpy and
fold them with their own compiled fold.
"""

import numpy as np
import pytest

from itsense_cosim.benchmarks.loop import fused_run
from itsense_cosim.cosim.block import output_rows
from itsense_cosim.scenarios import load_scenario
from itsense_cosim.scenarios.reconstruction import Reconstruction
from itsense_cosim.scenarios.runner import _Run, build_loop, run_loop


def _refed(loop, result):
    """A fresh reconstruction fed the run's recorded rows chunk by chunk, as the run was
    chunked, folding them itself."""
    tracker = Reconstruction.for_loop(loop)
    rows = result.timeseries[[name for name, _, _ in loop.columns]].to_numpy()
    times = result.timeseries["time"].to_numpy()
    chunk = _Run(loop, False, loop.x0).periods
    for start in range(0, len(rows), chunk):
        tracker.update(rows[start:start + chunk], loop.columns, times[start:start + chunk])
    return tracker


@pytest.mark.parametrize("name, changes", [
    ("cylinder_38mm", {}),  # five methods, the pad's penetration corrected
    ("cylinder_38mm", {"estimator.average": 4, "estimator.record_every": 37,
                       "estimator.penetration_correction": False}),
    ("sphere_3d", {"estimator.compare": True}),  # spatial: tangent planes, all methods
    ("ellipsoid_3d", {"estimator.average": 3, "estimator.method": "lsq"}),
])
def test_a_run_estimates_as_its_contacts_fed_after_each_chunk(name, changes):
    loop = build_loop(load_scenario(name, {"duration": 3.0, **changes}))
    result = run_loop(loop, progress=False)
    refed = _refed(loop, result)
    history = refed.history()
    assert len(history) > 10 and result.estimates["step"].equals(history["step"])
    assert result.estimates["method"].equals(history["method"])
    assert result.estimates["time"].equals(history["time"])
    got, want = result.estimates["radius"].to_numpy(), history["radius"].to_numpy()
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    # The spatial "rls" starts from nearly singular normal equations: its first records
    # move by up to 3e-3 when the same contacts are only chunked otherwise (every 77
    # periods), by round-off; the loop's order of operations moves them by 5e-5.
    loose = (history["method"] == "rls").to_numpy() & (loop.stage.dim == 3)
    for rtol, pick in ((1e-9, ~loose), (1e-3, loose)):
        pick &= np.isfinite(want)
        np.testing.assert_allclose(got[pick], want[pick], rtol=rtol, atol=0)
    for method, radius in refed.summary()["radius_by_method_m"].items():
        rtol = 1e-3 if method == "rls" and loop.stage.dim == 3 else 1e-12
        assert result.summary["radius_by_method_m"][method] == pytest.approx(
            radius, rel=rtol, nan_ok=True), method
    assert result.summary["contacts_used"] == refed.fed


def test_the_stage_passes_over_bad_contacts_as_the_estimators_do():
    """Valid contacts with a non-finite point, a NaN normal and a zero normal in the second
    chunk: the stage's states, read by the estimators, leave them as their own fold does
    (statuses, sums, parameters, records)."""
    loop = build_loop(load_scenario("cylinder_38mm", {}))
    _, ys = fused_run(loop, 2.0, states=False)
    stage, where = loop.stage, {name: row for name, row, _ in loop.columns}
    times = np.arange(len(ys)) * loop.period
    contacts = np.flatnonzero((ys[:, where["contact_valid"]] > 0.5)
                              & (ys[:, where["phase"]] >= 1))
    bad = contacts[contacts >= 1000][[3, 50, 400]]
    point = output_rows(loop.block, "controller_sensed_contact_point")
    normal = output_rows(loop.block, "controller_sensed_normal")
    ys[bad[0], point.start] = np.inf
    ys[bad[1], normal.start] = np.nan
    ys[bad[2], normal] = 0.0
    rows = ys[:, [row for _, row, _ in loop.columns]]
    inside, alone = Reconstruction.for_loop(loop), Reconstruction.for_loop(loop)
    for tracker in (inside, alone):
        tracker.update(rows[:1000], loop.columns, times[:1000])
    # They read the stage's states, not their own fold ("rls" may not have started).
    assert all(est.loop_start()[1] for m, est in inside.estimators.items() if m != "rls")
    s, c = stage.seed(inside)
    states = np.array(stage.step.mapaccum(1000)(s, ys[1000:].T, c)).T
    inside.update(rows[1000:], loop.columns, times[1000:],
                  stage.states(np.hstack([ys[1000:], states])))
    alone.update(rows[1000:], loop.columns, times[1000:])
    for method, est in alone.estimators.items():
        other = inside.estimators[method]
        assert other.counts == est.counts and other.n_samples == est.n_samples, method
        assert est.counts[next(s for s in est.counts if s.value == "not_finite")] == 2
        np.testing.assert_allclose(other._sums, est._sums, rtol=1e-13, atol=0)
        np.testing.assert_allclose(other._theta, est._theta, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(other.recorded_radii(), est.recorded_radii(), rtol=1e-10)


def test_a_run_folds_only_where_the_loop_has_nothing_to_continue_from(monkeypatch):
    """The estimators fold a chunk themselves only before their frame is set (the chunk of
    the first contact) and, for "rls", until its start; the loop's states serve the rest."""
    from itsense_cosim.estimation import QuadricEstimator

    folded = []
    fold = QuadricEstimator._fold

    def counted(self, *args, **kwargs):
        folded.append(self.method)
        return fold(self, *args, **kwargs)

    monkeypatch.setattr(QuadricEstimator, "_fold", counted)
    loop = build_loop(load_scenario("cylinder_38mm", {"duration": 5.0}))
    result = run_loop(loop, progress=False)
    assert result.summary["contacts_used"] > 3000  # contacts in four chunks at least
    for method in ("paper", "gradient", "lsq", "bias_compensated"):
        assert folded.count(method) == 1, (method, folded)
    assert 1 <= folded.count("rls") <= 3  # its start folds the chunk again from there
