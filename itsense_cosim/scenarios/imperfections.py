"""The cost of model errors and sensor imperfections on a scenario's accuracy figures.

Each source is applied alone, then all of them together, as a real robot sees them.

``python -m itsense_cosim.scenarios.imperfections [scenario]`` prints, for each error
source alone (:data:`SOURCES`) and for all of them together (:data:`COMBINED`, the
controller taring the sensor), the normal-force RMS error relative to f_d, the radius error
with the circle prior and with a general conic (the scenario's method, and the
bias-compensated one) and the RMS distance of the IT contact point from the true one
(:func:`contact_point_error`).
"""

import sys

import numpy as np

from .simulation import simulate

__all__ = ["SOURCES", "COMBINED", "contact_point_error", "figures", "table"]

SOURCES = {
    "model_error.link_lengths": 0.02,
    "model_error.joint_stiffness": 0.2,
    "model_error.tip_radius": 2e-4,
    "model_error.contact_stiffness": 0.3,
    "sensor.bias_force": [0.05, -0.03, 0.02],
    "sensor.bias_torque": [1e-4, -1e-4, 5e-5],
    "sensor.scale_error": 0.01,
}
"""Each error source at the size of the issue's acceptance case."""

COMBINED = {**SOURCES, "control.tare": True}
"""Every source of :data:`SOURCES` at once, the sensor tared in free space."""


def contact_point_error(result) -> float:
    """RMS distance (m) of the sensed contact point from the true one in run ``result``.

    Over the valid contacts while exploring (phase 2 and later); NaN without any.
    """
    ts = result.timeseries
    use = ((ts["contact_valid"] > 0.5) & (ts["phase"] >= 2)).to_numpy()
    axes = [a for a in "xyz" if f"sensed_contact_point_{a}" in ts]
    err = sum((ts[f"sensed_contact_point_{a}"].to_numpy()[use]
               - ts[f"true_contact_point_{a}"].to_numpy()[use]) ** 2 for a in axes)
    return float(np.sqrt(np.mean(err))) if use.any() else float("nan")


def figures(scenario: str = "cylinder_38mm", **changes) -> dict:
    """The accuracy figures of ``scenario`` with ``changes``, with each estimator prior.

    ``changes`` are dotted scenario keys. The scenario runs twice, with the circle prior
    and with a general conic; the figures are the normal-force RMS error over f_d
    (``force_rms_rel``), the radius errors (m) of the scenario's method with each prior and
    of the bias-compensated method with the general one, the contact point error (m,
    :func:`contact_point_error`) and the failure of either run, if any.
    """
    sphere = simulate(scenario, progress=False, **{**changes, "estimator.shape": "sphere"})
    general = simulate(scenario, progress=False, **{**changes, "estimator.shape": "general"})
    s, g = sphere.summary, general.summary
    return {
        "force_rms_rel": s["normal_force_rms_error_N"] / sphere.scenario.get(
            "control.normal_force"),
        "radius_error_sphere_m": s["radius_error_m"],
        "radius_error_general_m": g["radius_error_m"],
        "radius_error_general_bias_compensated_m":
            g["radius_error_by_method_m"]["bias_compensated"],
        "contact_point_rms_m": contact_point_error(sphere),
        "failure": s.get("failure", "") or g.get("failure", ""),
    }


def table(scenario: str = "cylinder_38mm") -> list:
    """``(label, figures)`` of ``scenario`` for the perfect model, each source, and all.

    The combined sources run with the controller's tare off and on; ``figures`` is as
    :func:`figures` returns.
    """
    rows = [("none (tare on)", figures(scenario))]
    rows += [(f"{key} = {value}", figures(scenario, **{key: value}))
             for key, value in SOURCES.items()]
    rows.append(("all, tare off", figures(scenario, **{**COMBINED, "control.tare": False})))
    rows.append(("all, tare on", figures(scenario, **COMBINED)))
    return rows


def _main(argv) -> None:
    scenario = argv[0] if argv else "cylinder_38mm"
    print(f"{'error source':42s} {'F rms/fd':>8s} {'dR circle':>9s} {'dR conic':>9s} "
          f"{'dR conic bc':>11s} {'IT point':>9s}")
    for label, f in table(scenario):
        print(f"{label:42s} {f['force_rms_rel'] * 100:7.2f}% "
              f"{f['radius_error_sphere_m'] * 1e3:6.3f} mm "
              f"{f['radius_error_general_m'] * 1e3:6.3f} mm "
              f"{f['radius_error_general_bias_compensated_m'] * 1e3:8.3f} mm "
              f"{f['contact_point_rms_m'] * 1e3:6.3f} mm {f['failure']}")


if __name__ == "__main__":
    _main(sys.argv[1:])
