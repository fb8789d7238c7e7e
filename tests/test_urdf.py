"""Fingers from URDF files: the shipped built-in fingers read back to the built-in chains,
the same fingers written with turned frames and lumped links read to the same dynamics, the
four-joint finger against yourdfpy's own kinematics and conservation of energy, and one
clear line for each kind of bad URDF."""

import dataclasses

import casadi as ca
import numpy as np
import pytest
import yourdfpy
from scipy.spatial.transform import Rotation

from itsense_cosim.errors import ParameterError
from itsense_cosim.plant import build_finger
from itsense_cosim.plant.chain import (
    CHAINS,
    Fingertip,
    chain_expressions,
    chain_parameters,
    planar_two_link,
    spatial_three_joint,
)
from itsense_cosim.plant.integrators import fixed_step, simulate_fixed, simulate_reference
from itsense_cosim.plant.parameters import ParameterSet
from itsense_cosim.plant.urdf import (
    BUILTIN_URDFS,
    FINGERS,
    NOMINAL_Q_FOUR_JOINT,
    builtin_urdf_text,
    chain_from_urdf,
    four_joint,
    scenario_chain,
    shipped_urdf,
)

BUILTIN = {"planar_two_link": planar_two_link, "spatial_three_joint": spatial_three_joint}
DEFAULT_TIP = Fingertip(0.010, 0.008)
RNG = np.random.default_rng(24)


def _builtin_from_urdf(name, path=None):
    chain = BUILTIN[name]()
    return chain_from_urdf(path or shipped_urdf(name), "fingertip", "sensor",
                           nominal_q=chain.nominal_q, stiffness=30.0)


def _dynamics(chain):
    """``(q, dq) -> (M, bias, sensor origin, sensor rotation)`` of ``chain`` at its
    description's values, gravity along -y."""
    n = chain.n_joints
    q, dq = ca.SX.sym("q", n), ca.SX.sym("dq", n)
    pars = ParameterSet(chain_parameters(chain))
    ce = chain_expressions(chain, pars, q, dq, ca.DM([0.0, -9.81, 0.0]))
    values = ca.substitute([ce.mass_matrix, ce.bias, ce.sensor_origin, ce.sensor_rotation],
                           [pars.symbols()], [ca.DM(pars.defaults())])
    return ca.Function("dynamics", [q, dq], values)


def _compare_dynamics(a, b, n, samples=20):
    """Mass matrices, bias forces and sensor poses of chains ``a`` and ``b`` at random
    configurations and rates: largest relative difference."""
    fa, fb = _dynamics(a), _dynamics(b)
    worst = 0.0
    for _ in range(samples):
        q, dq = RNG.uniform(-np.pi, np.pi, n), RNG.uniform(-5.0, 5.0, n)
        for x, y in zip(fa(q, dq), fb(q, dq), strict=True):
            x, y = np.asarray(x), np.asarray(y)
            worst = max(worst, np.abs(x - y).max() / np.abs(y).max())
    return worst


@pytest.mark.parametrize("name", BUILTIN_URDFS)
def test_shipped_builtin_urdf_is_the_generators_output(name):
    """The committed file is what ``python -m itsense_cosim.plant.urdf`` writes now, so it
    follows any change of the built-in chain."""
    assert shipped_urdf(name).read_text() == builtin_urdf_text(name)


@pytest.mark.parametrize("name", BUILTIN_URDFS)
def test_builtin_finger_from_its_urdf_is_the_builtin(name):
    """Read back from its shipped URDF, the chain is the built-in one exactly (repr-written
    floats, no turned frames), and its tip the plant's default sphere."""
    chain = _builtin_from_urdf(name)
    assert dataclasses.replace(chain, tip=None) == BUILTIN[name]()
    assert chain.tip == DEFAULT_TIP
    assert _compare_dynamics(chain, BUILTIN[name](), chain.n_joints) == 0.0


def _pose(xyz, rot) -> str:
    rpy = Rotation.from_matrix(rot).as_euler("xyz")
    return (f'<origin xyz="{" ".join(map(repr, map(float, xyz)))}" '
            f'rpy="{" ".join(map(repr, map(float, rpy)))}"/>')


def _inertial(mass, com, rot, inertia) -> str:
    i = {f"i{a}{b}": repr(float(inertia[r, c])) for a, b, r, c in
         (("x", "x", 0, 0), ("x", "y", 0, 1), ("x", "z", 0, 2), ("y", "y", 1, 1),
          ("y", "z", 1, 2), ("z", "z", 2, 2))}
    attrs = " ".join(f"{k}='{v}'" for k, v in i.items())
    return (f"<inertial>{_pose(com, rot)}<mass value='{float(mass)!r}'/><inertia {attrs}/>"
            "</inertial>")


def _split(link):
    """Two parts ``(mass, com, inertia about its centre)``, chain frame, lumping to ``link``:
    60 % of the mass 2 mm proximal of its centre of mass, 40 % 3 mm distal."""
    across = np.diag([0.0, 1.0, 1.0])
    parts = ((0.6, -0.002), (0.4, 0.003))
    parallel = sum(share * link.mass * shift**2 for share, shift in parts) * across
    rest = np.array(link.inertia) - parallel
    return [(share * link.mass, link.com + shift, share * rest) for share, shift in parts]


def _joint(name, kind, parent, child, pose, axis=None) -> str:
    axis_xml = "" if axis is None else f"<axis xyz='{' '.join(map(repr, axis.tolist()))}'/>"
    return (f"<joint name='{name}' type='{kind}'><parent link='{parent}'/>"
            f"<child link='{child}'/>{pose}{axis_xml}</joint>")


def _turned_urdf(chain, tip, turns) -> str:
    """``chain`` as a URDF whose link ``k`` frame has the axes ``turns[k]`` (columns, in
    the chain frame ``k``): each joint's ``rpy`` is then ``P_{k-1} P_k^T``, its axis
    ``P_k b_k``; the last link in two parts (a fixed child link, turned again), the sensor
    and the tip on turned fixed joints."""
    xml = ["<robot name='turned'><link name='base'/>"]
    prev, length, parent = np.eye(3), 0.0, "base"
    for k, (joint, link) in enumerate(zip(chain.joints, chain.links, strict=True)):
        turn = turns[k]
        xml.append(_joint(f"j{k}", "continuous", parent, f"l{k}",
                          _pose(prev @ [length, 0, 0], prev @ turn.T), turn @ joint.axis))
        if k + 1 < chain.n_joints:
            parts = [(link.mass, link.com, np.array(link.inertia))]
        else:
            parts = _split(link)
        mass, com, inertia = parts[0]
        xml.append(f"<link name='l{k}'>{_inertial(mass, turn @ [com, 0, 0], turn, inertia)}"
                   "</link>")
        if len(parts) == 2:
            mass, com, inertia = parts[1]
            extra = Rotation.from_rotvec([0.2, -0.7, 0.4]).as_matrix()
            xml.append(_joint("ballast", "fixed", f"l{k}", "ballast",
                              _pose(turn @ [com, 0, 0], turn @ extra)))
            ballast = _inertial(mass, [0, 0, 0], np.eye(3), extra.T @ inertia @ extra)
            xml.append(f"<link name='ballast'>{ballast}</link>")
        prev, length, parent = turn, link.length, f"l{k}"
    tip_turn = Rotation.from_rotvec([0.5, 0.1, -0.3]).as_matrix()
    xml.append(_joint("sensor_joint", "fixed", parent, "sensor",
                      _pose(prev @ [length, 0, 0], prev)))
    xml.append("<link name='sensor'/>")
    xml.append(_joint("tip_joint", "fixed", "sensor", "tip", _pose([0, 0, 0], tip_turn)))
    centre = _pose(tip_turn.T @ [tip.offset, 0, 0], np.eye(3))
    xml.append(f"<link name='tip'><collision>{centre}<geometry><sphere "
               f"radius='{tip.radius!r}'/></geometry></collision></link>")
    return "".join(xml) + "</robot>"


@pytest.fixture(scope="module")
def turned(tmp_path_factory):
    """The built-in fingers from URDFs with turned frames and lumped links."""
    out = {}
    for name, factory in BUILTIN.items():
        chain = factory()
        turns = Rotation.random(chain.n_joints, random_state=7).as_matrix()
        path = tmp_path_factory.mktemp("urdf") / f"{name}.urdf"
        path.write_text(_turned_urdf(chain, DEFAULT_TIP, turns))
        out[name] = chain_from_urdf(path, "tip", "sensor_joint", nominal_q=chain.nominal_q,
                                    stiffness=30.0)
    return out


@pytest.mark.parametrize("name", BUILTIN_URDFS)
def test_turned_frames_give_the_builtin_dynamics(turned, name):
    """Frames turned by random rotations, the distal link in two turned parts: mass
    matrix, bias forces and sensor pose equal the built-in's to round-off (1e-13
    relative) at 20 random configurations and rates; the axes stay exact, so the planar
    finger stays planar."""
    chain = turned[name]
    builtin = BUILTIN[name]()
    assert chain.is_planar == builtin.is_planar
    assert [j.axis for j in chain.joints] == [j.axis for j in builtin.joints]
    assert chain.tip.offset == pytest.approx(DEFAULT_TIP.offset, abs=1e-15)
    assert _compare_dynamics(chain, builtin, chain.n_joints) < 1e-13


def _trajectory(chain, tip):
    """1 s of the finger pushed onto the default cylinder from its nominal posture (RK4,
    1e-4 s): actuator torques holding it plus ``J^T f`` of a 1 N downward force at the tip
    centre and a 2 Hz sideways one of 0.5 N (0.2 N along z), so that it lands, bounces,
    presses and rocks on the bristles; link angles (rad) and penetrations (m) every step."""
    model = build_finger(chain, tip=tip, obj="cylinder")
    p = model.p_default()
    x0 = model.initial_state(None, p)
    centre = [p[model.parameter_set.index("tip_offset")], 0.0, 0.0]
    jac = np.asarray(model.point_jacobian(chain.nominal_q, centre, p)[1])
    side = np.sin(2 * np.pi * 2.0 * np.arange(10000) * 1e-4)
    force = np.stack([0.5 * side, -np.ones_like(side), 0.2 * side], axis=1)
    u = model.holding_torque(chain.nominal_q, p) + force @ jac
    xs = simulate_fixed(fixed_step(model, "rk4", 1e-4), x0, u, p, 10000)
    pen = np.asarray(model.penetration(xs[:, :chain.n_joints].T, p)).ravel()
    return xs[:, :chain.n_joints], pen


@pytest.mark.slow
@pytest.mark.parametrize("name, tip", [("planar_two_link", "sphere"),
                                       ("spatial_three_joint", "ellipsoid")])
def test_turned_finger_trajectory_equals_the_builtin(turned, name, tip):
    """The plant built from the turned URDF follows the built-in's 1 s trajectory in
    contact (more than 90 % of it, up to 0.2 mm deep, the angles moving by 9-10 mrad) to
    1e-12 rad: measured 2e-14 (planar) and 7e-14 rad (spatial), the round-off of the turned
    inertias."""
    q_urdf, pen = _trajectory(turned[name], tip)
    q_builtin, _ = _trajectory(BUILTIN[name](), tip)
    assert (pen > 0).mean() > 0.9 and pen.max() > 1e-4  # it pressed on the object
    assert np.ptp(q_builtin, axis=0).max() > 0.005
    np.testing.assert_allclose(q_urdf, q_builtin, rtol=0, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("scenario, which", [("cylinder_38mm", "shipped"),
                                             ("sphere_3d", "turned")])
def test_compiled_loop_from_urdf_equals_the_builtin(turned, monkeypatch, scenario, which):
    """A scenario naming the URDF finger (registered in FINGERS for the test) runs the same
    compiled closed loop for 1 s as with the built-in: the planar finger from its shipped
    file to the last bit (the Nano17 noise on), the spatial one from the turned file to
    1e-9 in the link angles (rad) and the normal force (N), on an ideal sensor, whose
    readings round-off cannot flip."""
    from itsense_cosim import simulate

    if which == "shipped":
        chain, keys = _builtin_from_urdf("planar_two_link"), {}
    else:
        chain, keys = turned["spatial_three_joint"], {"sensor.noise": False}
    monkeypatch.setitem(FINGERS, "from_urdf", lambda: chain)
    builtin = simulate(scenario, duration=1.0, **keys).timeseries
    urdf = simulate(scenario, duration=1.0, **keys, **{"finger.chain": "from_urdf"}).timeseries
    columns = [c for c in builtin.columns if c.startswith("q_") or c == "true_normal_force"]
    assert len(columns) == chain.n_joints + 1
    assert builtin["true_normal_force"].max() > 0.5  # the loop pressed on the object
    difference = np.abs(urdf[columns].to_numpy() - builtin[columns].to_numpy()).max()
    assert difference == 0.0 if which == "shipped" else difference < 1e-9


@pytest.fixture(scope="module")
def four():
    return four_joint()


def test_four_joint_finger_from_its_urdf(four):
    """The shipped four-joint finger: abduction about the base y axis (its turned frame
    absorbed), three parallel flexions, the sensor and the fingertip shell lumped into the
    distal phalanx (10 + 9.4 + 2 g), URDF limits, the collision sphere as its tip; it is
    registered in FINGERS for scenarios, and chain.py's CHAINS (which urdf.py imports)
    is left as it is."""
    assert FINGERS["four_joint"] is four_joint
    assert "four_joint" not in CHAINS and FINGERS.keys() >= CHAINS.keys()
    assert [j.axis for j in four.joints] == [(0.0, 1.0, 0.0)] + [(0.0, 0.0, 1.0)] * 3
    assert [link.length for link in four.links] == pytest.approx([0.0, 0.045, 0.030, 0.025])
    assert four.links[3].mass == pytest.approx(0.0214)
    assert four.links[3].com == pytest.approx((0.010 * 0.012 + 0.0094 * 0.01775
                                               + 0.002 * 0.033) / 0.0214)
    assert four.joints[2].limits == pytest.approx((-np.radians(100), 0.0))
    assert four.tip == Fingertip(0.010, 0.008)
    assert four.nominal_q == NOMINAL_Q_FOUR_JOINT and not four.is_planar


def _urdf_kinematics(path, base):
    """World poses (4 x 4) of every link with an inertia, by yourdfpy's own kinematics."""
    urdf = yourdfpy.URDF.load(str(path), load_meshes=False)
    links = [link for link in urdf.robot.links if link.inertial is not None]

    def poses(q):
        urdf.update_cfg(np.asarray(q, dtype=float))
        return [urdf.get_transform(link.name, base) @ link.inertial.origin for link in links]

    return urdf, links, poses


def _urdf_mass_matrix(links, poses, q, h=1e-6):
    """``sum m J_v^T J_v + J_w^T I J_w`` over the links, the Jacobians by central
    differences of yourdfpy's poses (``omega = vee(dR R^T)``)."""
    n = len(q)
    plus = [poses(q + h * e) for e in np.eye(n)]
    minus = [poses(q - h * e) for e in np.eye(n)]
    centre = poses(q)
    matrix = np.zeros((n, n))
    for i, link in enumerate(links):
        jv = np.stack([(p[i][:3, 3] - m[i][:3, 3]) / (2 * h) for p, m in
                       zip(plus, minus, strict=True)], axis=1)
        rot = centre[i][:3, :3]
        skews = [(p[i][:3, :3] - m[i][:3, :3]) / (2 * h) @ rot.T for p, m in
                 zip(plus, minus, strict=True)]
        jw = np.stack([[s[2, 1], s[0, 2], s[1, 0]] for s in skews], axis=1)
        inertia = rot @ np.asarray(link.inertial.inertia) @ rot.T
        matrix += link.inertial.mass * jv.T @ jv + jw.T @ inertia @ jw
    return matrix


def test_four_joint_against_yourdfpy_kinematics(four):
    """Compared with yourdfpy's forward kinematics of the same file (every link kept
    apart, nothing lumped or turned): the sensor pose to 1e-15 and the mass matrix (by
    central differences, 1e-6 rad) to 1e-8 relative, at 10 random postures within the
    limits."""
    urdf, links, poses = _urdf_kinematics(shipped_urdf("four_joint"), "palm")
    assert list(urdf.actuated_joint_names) == ["abduction", "mcp", "pip", "dip"]
    dynamics = _dynamics(four)
    low, high = np.array([j.limits for j in four.joints]).T
    for _ in range(10):
        q = RNG.uniform(low, high)
        mass, _, origin, rot = (np.asarray(v) for v in dynamics(q, np.zeros(4)))
        urdf.update_cfg(q)
        sensor = urdf.get_transform("nano17", "palm")
        np.testing.assert_allclose(origin.ravel(), sensor[:3, 3], atol=1e-15)
        np.testing.assert_allclose(rot, sensor[:3, :3], atol=1e-15)
        reference = _urdf_mass_matrix(links, poses, q)
        assert np.abs(mass - reference).max() < 1e-8 * np.abs(reference).max()


def test_four_joint_gravity_is_the_potential_gradient(four):
    """The bias at rest is dV/dq of the links' potential ``-sum m g . c`` with the centres
    of mass from yourdfpy (central differences), 1e-9 relative."""
    _, links, poses = _urdf_kinematics(shipped_urdf("four_joint"), "palm")
    gravity = np.array([0.0, -9.81, 0.0])

    def potential(q):
        return -sum(link.inertial.mass * gravity @ pose[:3, 3]
                    for link, pose in zip(links, poses(q), strict=True))

    q, h = np.array([0.2, -0.4, -0.9, -0.5]), 1e-6
    gradient = [(potential(q + h * e) - potential(q - h * e)) / (2 * h) for e in np.eye(4)]
    bias = np.asarray(_dynamics(four)(q, np.zeros(4))[1]).ravel()
    np.testing.assert_allclose(bias, gradient, rtol=1e-7, atol=1e-9 * np.abs(bias).max())


def test_four_joint_conserves_energy_without_damping(four):
    """Joint and driver damping zero, out of contact, soft joints: a 0.3 s 3-D swing of all four
    joints keeps the plant's energy output constant to the CVODES tolerance."""
    model = build_finger(four, tip="sphere", obj="cylinder")
    p = model.param_vector(object_y=-1.0, **{f"{kind}{i}_damping": 0.0 for i in range(1, 5)
                                             for kind in ("joint", "actuator")},
                           **{f"joint{i}_stiffness": 3.0 for i in range(1, 5)})
    x0 = model.initial_state((0.2, 0.1, -0.6, -0.4), p)
    x0[8:12] += (0.1, 0.05, -0.08, 0.06)
    t = np.linspace(0.0, 0.3, 31)
    xs = simulate_reference(model, x0, np.zeros(4), p, t, rtol=1e-12, atol=1e-14)
    out = model.outputs(xs.T, np.zeros((4, t.size)), p)
    energy = np.asarray(out[model.output_names.index("energy")]).ravel()
    assert np.ptp(xs[:, :4], axis=0).min() > 0.02
    assert np.ptp(energy) < 1e-9


_GOOD = """<robot name="small">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="l1"><inertial><origin xyz="0.02 0 0"/><mass value="0.03"/>
    <inertia ixx="1e-6" ixy="0" ixz="0" iyy="6e-6" iyz="0" izz="6e-6"/></inertial></link>
  <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.05 0 0"/><axis xyz="0 0 1"/></joint>
  <link name="l2"><inertial><origin xyz="0.02 0 0"/><mass value="0.02"/>
    <inertia ixx="1e-6" ixy="0" ixz="0" iyy="4e-6" iyz="0" izz="4e-6"/></inertial></link>
  <joint name="mount" type="fixed"><parent link="l2"/><child link="tip"/>
    <origin xyz="0.04 0 0"/></joint>
  <link name="tip"><collision><origin xyz="0.008 0 0"/>
    <geometry><sphere radius="0.01"/></geometry></collision></link>
</robot>"""

_BRANCH = """<joint name="j3" type="revolute"><parent link="l1"/><child link="thumb"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="thumb"/></robot>"""


def test_a_good_small_urdf_reads(tmp_path):
    path = tmp_path / "small.urdf"
    path.write_text(_GOOD)
    chain = chain_from_urdf(path, "tip", "mount", stiffness=(20.0, 10.0))
    assert [j.stiffness for j in chain.joints] == [20.0, 10.0]
    assert chain.joints[0].limits == (-1.0, 1.0) and chain.joints[1].limits is None
    assert [link.length for link in chain.links] == [0.05, 0.04]
    assert chain.tip == Fingertip(0.01, 0.008)


@pytest.mark.parametrize("change, args, expected", [
    (("<child link=\"l2\"/>", "<child link=\"ghost\"/>"), {},
     "joint 'j2': child link 'ghost' is not in the file"),
    (None, {"tip_link": "nail"}, "tip link 'nail': no such link"),
    (None, {"base_link": "l2", "tip_link": "l1"}, "tip link 'l1' is not below base link "
     "'l2'"),
    (None, {"base_link": "l2"}, "no revolute joint between base link 'l2' and tip link"),
    (("</robot>", _BRANCH), {}, "link 'l1': joint 'j3' (revolute) branches off the chain"),
    (("type=\"continuous\"", "type=\"prismatic\""), {},
     "joint 'j2': type 'prismatic' is not handled; expected revolute, continuous or fixed"),
    (("<mass value=\"0.02\"/>", "<mass value=\"0\"/>"), {},
     "link 'l2': no <inertial> on it or on links fixed to it; expected a mass > 0"),
    (("iyy=\"4e-6\"", "iyy=\"-4e-6\""), {}, "link 'l2': inertia: expected a positive definite"),
    (("<origin xyz=\"0.05 0 0\"/>", "<origin xyz=\"0.05 0.01 0\"/>"), {},
     "joint 'j2': expected it on the +x axis of the chain frame"),
    (("<origin xyz=\"0.04 0 0\"/>", "<origin xyz=\"0.04 0 0\" rpy=\"0 0 0.1\"/>"), {},
     "sensor frame: expected its axes parallel to the base link's"),
    (None, {"sensor_frame": "j2"}, "sensor frame 'j2': a continuous joint; expected a link "
     "or a fixed joint"),
    (None, {"sensor_frame": "l1"}, "sensor frame 'l1': expected it fixed to link 'l2'"),
    (("<sphere radius=\"0.01\"/>", "<box size=\"0.01 0.01 0.01\"/>"), {},
     "tip link 'tip': collision geometry ['box'] is not handled; expected a <sphere>"),
    (("<limit lower=\"-1\" upper=\"1\" effort=\"1\" velocity=\"1\"/>", ""), {},
     "joint 'j1': a revolute joint without <limit lower upper>"),
    (None, {"nominal_q": (2.0, 0.0)}, "nominal_q: joint 1 at 2 rad, expected within its "
     "limits [-1.0, 1.0] rad"),
    (None, {"stiffness": (1.0, 2.0, 3.0)}, "stiffness: expected one value or 2 (one per "
     "joint), got 3"),
])
def test_bad_urdf_gets_one_clear_line(tmp_path, change, args, expected):
    """Each mistake: a ParameterError of one line naming the file and what was expected."""
    text = _GOOD if change is None else _GOOD.replace(*change)
    assert text != _GOOD or change is None
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    call = {"tip_link": "tip", "sensor_frame": "mount", **args}
    with pytest.raises(ParameterError) as err:
        chain_from_urdf(path, **call)
    message = str(err.value)
    assert "\n" not in message and message.startswith(f"{path}: ")
    assert expected in message


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(ParameterError, match="no such URDF file"):
        chain_from_urdf(tmp_path / "none.urdf", "tip")
    with pytest.raises(ParameterError, match="no shipped finger 'hand'"):
        shipped_urdf("hand")
    path = tmp_path / "broken.urdf"
    path.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(ParameterError) as err:
        chain_from_urdf(path, "a")
    assert str(err.value).startswith(f"{path}: not a readable URDF (mismatched tag")
    assert "\n" not in str(err.value)


@pytest.mark.slow
def test_four_joint_finger_exports_as_an_fmu(four, tmp_path):
    """The URDF finger goes through the built-in fingers' FMU pipeline (FMI 3, compiled at
    -O0 for time): fmpy validates it, and 30 ms of Co-Simulation pressing 1 N down onto the
    cylinder from the nominal posture match the FMU's CasADi step (DOPRI5, 1e-4 s) iterated
    in Python to 1e-9 relative."""
    from fmpy import simulate_fmu
    from fmpy.validation import validate_fmu

    from itsense_cosim.fmi.export import export_fmu
    from itsense_cosim.fmi.plant_fmu import CS_SCHEME, plant_exportable
    from itsense_cosim.plant.integrators import integrator_states

    model = build_finger(four, tip="sphere", obj="cylinder")
    exportable = plant_exportable(model)
    fmu = export_fmu(exportable, tmp_path / "four_joint.fmu", fmi_version=3,
                     compiler_flags=("-O0",))
    assert validate_fmu(str(fmu)) == []
    p = model.p_default()
    x = model.initial_state(None, p)
    centre = [p[model.parameter_set.index("tip_offset")], 0.0, 0.0]
    jac = np.asarray(model.point_jacobian(NOMINAL_Q_FOUR_JOINT, centre, p)[1])
    push = model.holding_torque(NOMINAL_Q_FOUR_JOINT, p) + jac.T @ [0.0, -1.0, 0.0]
    result = simulate_fmu(str(fmu), fmi_type="CoSimulation", stop_time=0.03,
                          output_interval=1e-3, output=list(model.state_names),
                          start_values={f"tau[{i + 1}]": v for i, v in enumerate(push)})
    # The FMU's step carries the integrator's own state (DOPRI5's step) after the plant's.
    state = np.concatenate([x, [s.start for s in integrator_states(CS_SCHEME)]])
    expected = [x]
    for k in range(1, 301):
        state = np.asarray(exportable.step(state, push, p)).ravel()
        if k % 10 == 0:
            expected.append(state[:model.nx])
    x = expected[-1]
    got = np.column_stack([result[n] for n in model.state_names])
    scale = np.abs(np.array(expected)).max(axis=0) + 1e-30
    assert model.output_dict(x, push, p)["in_contact"] == 1.0
    assert np.max(np.abs(got - np.array(expected)) / scale) < 1e-9


@pytest.mark.slow
def test_four_joint_finger_runs_a_spatial_scenario():
    """``finger.chain = "four_joint"`` in the spatial sphere_3d scenario (raster, Nano17
    noise): the same controller and estimators run 3 s with its four joints, holding the
    1 N normal force to the acceptance's 5 % RMS (measured 0.032 N; the built-in
    three-joint finger 0.038 N over the whole 10 s)."""
    from itsense_cosim import simulate

    result = simulate("sphere_3d", duration=3.0, **{
        "finger.chain": "four_joint", "finger.initial_joint_angles": NOMINAL_Q_FOUR_JOINT})
    summary = result.summary
    assert summary["completed"] and summary["finger_joints"] == 4
    assert summary["normal_force_rms_error_N"] < 0.05
    assert {"q_4", "theta_4"} <= set(result.timeseries.columns)


def test_scenario_chain_reads_a_finger_table(tmp_path):
    """The hook a scenario's [finger] table goes through: ``urdf`` relative to the
    scenario's folder with ``tip_link`` and ``sensor_frame``, its start posture the chain's
    home (checked against the limits); or a FINGERS name; a missing tip link or an unknown
    name gets one line naming the key."""
    (tmp_path / "fingers").mkdir()
    (tmp_path / "fingers" / "index.urdf").write_text(shipped_urdf("four_joint").read_text())
    table = {"urdf": "fingers/index.urdf", "tip_link": "fingertip",
             "sensor_frame": "sensor_mount", "initial_joint_angles": [0.1, -0.2, -1.0, -0.3]}
    chain = scenario_chain(table, tmp_path)
    assert chain.nominal_q == (0.1, -0.2, -1.0, -0.3)
    assert dataclasses.replace(chain, nominal_q=None) == dataclasses.replace(
        four_joint(), nominal_q=None, joints=tuple(dataclasses.replace(j, stiffness=5.0)
                                                   for j in four_joint().joints))
    assert scenario_chain({"chain": "four_joint"}) is four_joint()
    assert scenario_chain({}) == planar_two_link()
    with pytest.raises(ParameterError, match="finger.tip_link: expected the fingertip"):
        scenario_chain({"urdf": "fingers/index.urdf"}, tmp_path)
    with pytest.raises(ParameterError, match=r"joint 1 at 0.5 rad, expected within"):
        scenario_chain({**table, "initial_joint_angles": [0.5, 0.0, 0.0, 0.0]}, tmp_path)
    with pytest.raises(ParameterError, match="finger.chain: expected one of"):
        scenario_chain({"chain": "hand"})


def test_a_loop_of_joints_is_refused(tmp_path):
    """Two links each other's child: refused with or without a base link, never looping."""
    path = tmp_path / "ring.urdf"
    path.write_text("<robot name='ring'><link name='base'/><link name='a'/><link name='b'/>"
                    "<joint name='ab' type='fixed'><parent link='a'/><child link='b'/></joint>"
                    "<joint name='ba' type='fixed'><parent link='b'/><child link='a'/></joint>"
                    "</robot>")
    with pytest.raises(ParameterError, match="link 'a' is its own ancestor; expected a tree"):
        chain_from_urdf(path, "a")
    with pytest.raises(ParameterError, match="tip link 'a' is not below base link 'base'"):
        chain_from_urdf(path, "a", base_link="base")


def _scenario(folder, urdf="my_finger.urdf", tip_link="fingertip"):
    """A spatial scenario of the shipped four-joint finger, copied as a user's own URDF."""
    (folder / "my_finger.urdf").write_text(shipped_urdf("four_joint").read_text())
    path = folder / "mine.toml"
    path.write_text(f'''name = "mine"
duration = 1.0
[finger]
urdf = "{urdf}"
tip_link = "{tip_link}"
sensor_frame = "sensor_mount"
initial_joint_angles = [0.0, -0.024, -1.252, -0.376]
[object]
kind = "sphere"
radius = 0.025
placement = "below_fingertip"
[control]
strategy = "fixed"
''')
    return path


def test_a_scenario_runs_a_urdf_finger_of_its_own(tmp_path):
    """finger.urdf, relative to the scenario file, builds the plant and the controller's
    model of four joints; the run presses and completes."""
    from itsense_cosim import load_scenario, simulate

    scenario = load_scenario(_scenario(tmp_path))
    result = simulate(scenario)
    assert scenario.values["finger"]["urdf"] == "my_finger.urdf"
    assert {"q_4", "tau_4"} <= set(result.timeseries.columns)
    assert result.summary["completed"] and result.summary["normal_force_rms_error_N"] < 0.2


@pytest.mark.parametrize("urdf, tip_link, words", [
    ("missing.urdf", "fingertip", "no such URDF file"),
    ("my_finger.urdf", "nope", "tip link 'nope': no such link")])
def test_a_bad_urdf_finger_is_one_line_naming_the_key(tmp_path, urdf, tip_link, words):
    from itsense_cosim import load_scenario
    from itsense_cosim.errors import ScenarioError

    path = _scenario(tmp_path, urdf, tip_link)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert str(err.value).startswith(f"{path}: finger.urdf: ") and words in str(err.value)
    assert "\n" not in str(err.value)
