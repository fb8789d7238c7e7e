"""The shipped sweeps that reproduce the paper's claims: the five cylinders (radius error of
each estimator) and the compensation benefit against link stiffness."""

from dataclasses import replace

import pytest

from itsense_cosim.errors import ScenarioError
from itsense_cosim.scenarios.scenario import SCENARIO_DIR
from itsense_cosim.sweep import load_sweep, run_sweep


@pytest.fixture(scope="module")
def five_cylinders(tmp_path_factory):
    return run_sweep(SCENARIO_DIR / "sweeps" / "five_cylinders.toml",
                     tmp_path_factory.mktemp("five"), executor="serial", progress=False)


def test_five_cylinders_radius_within_half_a_millimetre(five_cylinders):
    """The paper's five cylinders (40-100 mm diameter) with the Nano17 noise model in the
    closed loop: the best estimator's radius error is at most 0.5 mm on every cylinder (the
    paper reports under 5 mm), for the online least squares and the batch geometric fit."""
    rows = five_cylinders
    assert (rows["status"] == "ok").all() and len(rows) == 5
    assert rows["object.radius"].min() == 0.020 and rows["object.radius"].max() == 0.050
    for method in ("lsq", "batch_geometric"):
        assert rows[f"radius_error_by_method_m.{method}"].max() <= 5e-4


def test_the_paper_form_has_not_converged_where_least_squares_has(five_cylinders):
    """The paper's constant-gain form (eqs. 10-15) and the gradient form average no noise
    out: after one exploration their radii are still off by centimetres."""
    rows = five_cylinders
    for method in ("paper", "gradient"):
        assert (rows[f"radius_error_by_method_m.{method}"]
                > 10 * rows["radius_error_by_method_m.lsq"]).all()


def test_compensation_benefit_falls_with_link_stiffness(tmp_path):
    """Finite link stiffness keeps compensation imperfect (paper, section 2): with joints of
    100 N m/rad compensation removes most of the stick-slip, with 2 N m/rad it cannot. The shipped
    map's stiffness x compensation slice at 2 mm/s and a friction ratio of 2."""
    spec = load_sweep(SCENARIO_DIR / "sweeps" / "stick_slip_map.toml")
    grid = {key: (values if key.startswith("plant.joint") or "compensation" in key
                  else {"control.tangential_speed": (0.002,),
                        "plant.friction_mu_s": (1.0,)}[key])
            for key, values in spec.grid.items()}
    rows = run_sweep(replace(spec, grid=grid), tmp_path, progress=False)
    assert (rows["status"] == "ok").all() and len(rows) == 10
    assert (tmp_path / "plot.png").stat().st_size > 10_000
    assert (tmp_path / "map.png").stat().st_size > 10_000

    def stick(stiffness, comp):
        row = rows[(rows["plant.joint2_stiffness"] == stiffness)
                   & (rows["control.friction_compensation"] == comp)]
        return float(row["stick_fraction"].iloc[0])

    assert stick(100.0, False) >= 0.2 and stick(100.0, True) <= 0.04
    assert stick(2.0, True) >= 10 * stick(100.0, True)
    # Below 0.5 % (20 ms of the 4 s) a compensated stick fraction is a few stuck periods at
    # breakaways whose count the sensor noise decides: the floor of the ratios.
    ratios = [stick(k, False) / max(stick(k, True), 5e-3) for k in (2.0, 5.0, 10.0, 100.0)]
    # The benefit, uncompensated over compensated stick fraction, grows with the stiffness
    # up to 10 N m/rad and holds beyond it, where the compensated fraction reaches its floor.
    assert ratios[0] < ratios[1] < ratios[2]
    assert ratios[3] > 0.8 * ratios[2]


def test_linked_keys_and_plot_table_are_checked(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('scenario = "cylinder_38mm"\n[grid]\n"plant.joint1_stiffness+'
                    'plant.joint2_stiffness" = [10.0, 20.0]\n[plot]\nx = "object.radius"\n'
                    'y = "stick_fraction"\n')
    with pytest.raises(ScenarioError, match="plot.x: expected one of the varied keys"):
        load_sweep(path)
    path.write_text(path.read_text().replace('"object.radius"', '"plant.joint2_stiffness"'))
    points = load_sweep(path).plan().points
    assert [p.overrides for p in points] == [
        {"plant.joint1_stiffness": v, "plant.joint2_stiffness": v} for v in (10.0, 20.0)]
