"""Radius of curvature from noisy arcs, as in the paper's cylinder experiments (sect. 4):
arcs of 60 and 90 degrees of circles of 20-50 mm radius, 2000 samples, contact points with
0.1 mm and normals with 0.5 degree of Gaussian noise (the upper end of a Nano17's). The
estimate is compared with the true radius at the arc's middle. Run with ``-s`` to see the
table of every method."""

import numpy as np
import pytest

from itsense_cosim.estimation import QuadricEstimator, fit_quadric

RADII = (0.02, 0.035, 0.05)
SPANS = (60.0, 90.0)
N_SAMPLES = 2000
POINT_NOISE = 1e-4  # m, per axis
NORMAL_NOISE = np.deg2rad(0.5)


def _arc(radius, span_deg, rng):
    centre = np.array([0.1, 0.05])
    t = np.pi / 2 + np.linspace(-0.5, 0.5, N_SAMPLES) * np.deg2rad(span_deg)
    pts = centre + radius * np.c_[np.cos(t), np.sin(t)]
    pts += rng.normal(scale=POINT_NOISE, size=pts.shape)
    t_meas = t + rng.normal(scale=NORMAL_NOISE, size=t.shape)
    return pts, np.c_[np.cos(t_meas), np.sin(t_meas)], centre + [0.0, radius]


def _radius_errors():
    """Worst absolute radius error (m) over the arcs, per (method, shape)."""
    rng = np.random.default_rng(2024)
    noise = {"point_noise": POINT_NOISE, "normal_noise": NORMAL_NOISE}
    worst = {}
    for radius in RADII:
        for span in SPANS:
            pts, nrm, middle = _arc(radius, span, rng)
            for shape in ("general", "sphere"):
                for method in ("lsq", "geometric"):
                    est = fit_quadric(pts, nrm, method, shape=shape, **noise)
                    key = (f"batch {method}", shape)
                    err = abs(est.equivalent_radius(middle) - radius)
                    worst[key] = max(worst.get(key, 0.0), err)
                for method in ("lsq", "rls", "gradient", "paper"):
                    online = QuadricEstimator(2, method, shape=shape, **noise)
                    online.update_many(pts, nrm)
                    key = (f"online {method}", shape)
                    err = abs(online.equivalent_radius(middle) - radius)
                    worst[key] = max(worst.get(key, 0.0), err)
    return worst


@pytest.fixture(scope="module")
def radius_errors():
    worst = _radius_errors()
    print("\nworst radius error (mm) over R = 20, 35, 50 mm and 60, 90 degree arcs:")
    for (method, shape), err in worst.items():
        print(f"  {method:16s} {shape:8s} {err * 1e3:8.3f}")
    return worst


@pytest.mark.parametrize("key", [("batch geometric", "general"),
                                 ("batch geometric", "sphere"),
                                 ("batch lsq", "sphere"),
                                 ("online lsq", "sphere"),
                                 ("online rls", "sphere")])
def test_best_methods_reach_half_a_millimetre(radius_errors, key):
    """The issue's target for the paper's cylinders: radius error <= 0.5 mm."""
    assert radius_errors[key] <= 0.5e-3


def test_constant_gain_forms_do_not_average_noise(radius_errors):
    """The paper's form and the gradient form have a constant normalised gain: after one
    pass of 2000 samples they are far from the least-squares accuracy (the reason the
    least-squares forms are preferred online)."""
    best = radius_errors[("online lsq", "sphere")]
    for method in ("online paper", "online gradient"):
        assert radius_errors[(method, "general")] > 3 * best
