"""A URDF finger's fingertip sphere gives the plant's tip defaults.

Reference: the radius and offset written into the URDF file (and the plant's own defaults
for what the file does not give)."""

import pytest

import itsense_cosim as it
from itsense_cosim.plant import Fingertip, build_finger, chain_from_urdf, chain_to_urdf
from itsense_cosim.plant.chain import planar_two_link
from itsense_cosim.plant.contact import tip_parameters

TIP = Fingertip(radius=0.012, offset=0.009)


@pytest.fixture
def urdf(tmp_path):
    path = tmp_path / "finger.urdf"
    path.write_text(chain_to_urdf(planar_two_link(), "big_tip", TIP))
    return path


# The offset comes back through the inverse of the sensor's 4 x 4 pose, 0.09 m out: a few
# round-offs of it.
ROUND_OFF = 1e-15


def _defaults(model) -> dict:
    return {par.name: par.default for par in model.parameters if par.name.startswith("tip_")}


def test_the_collision_sphere_is_the_plants_default_tip(urdf):
    chain = chain_from_urdf(urdf, "fingertip", "sensor")
    assert chain.tip.radius == TIP.radius
    assert chain.tip.offset == pytest.approx(TIP.offset, rel=0, abs=ROUND_OFF)
    assert _defaults(build_finger(chain, tip="sphere")) == {"tip_radius": 0.012,
                                                            "tip_offset": chain.tip.offset}
    # An ellipsoidal tip takes the sphere's centre; its semi-axes stay the plant's.
    plant = {par.name: par.default for par in tip_parameters("ellipsoid")}
    assert _defaults(build_finger(chain, tip="ellipsoid")) == {**plant,
                                                               "tip_offset": chain.tip.offset}


def test_a_builtin_finger_keeps_the_plants_tip(urdf):
    plant = {par.name: par.default for par in tip_parameters("sphere")}
    assert _defaults(build_finger(planar_two_link(), tip="sphere")) == plant


@pytest.mark.parametrize("override, radius", [(None, 0.012), (0.011, 0.011)])
def test_a_scenario_on_the_urdf_takes_its_tip_unless_it_sets_one(urdf, override, radius):
    scenario = urdf.with_name("big_tip.toml")
    plant = "" if override is None else f"[plant]\ntip_radius = {override}\n"
    scenario.write_text('name = "big_tip"\nduration = 0.1\n[object]\nkind = "cylinder"\n'
                        '[finger]\nurdf = "finger.urdf"\ntip_link = "fingertip"\n'
                        'sensor_frame = "sensor"\ninitial_joint_angles = [-0.3, -1.2]\n' + plant)
    values = it.load_scenario(scenario).values["plant"]
    assert values["tip_radius"] == radius
    assert values["tip_offset"] == pytest.approx(TIP.offset, rel=0, abs=ROUND_OFF)
