"""SSP export of a scenario's closed loop (:mod:`itsense_cosim.fmi.ssp`).

References: the SSP 1.0 XML schemas (the Modelica Association's normative XSDs, which fmpy
ships); two independent masters, libcosim (libcosimpy) and ecos (ecospy), running the
archive; the native blocks under :class:`~itsense_cosim.cosim.master.Master`, whose
``"jacobi"`` run equals the composed native loop sample by sample
(``tests/test_cosim_scenario.py``).
"""

import subprocess
import sys
import warnings
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from itsense_cosim.cosim.master import BlockUnit, Master
from itsense_cosim.errors import ParameterError
from itsense_cosim.fmi.ssp import SSD_NAME, export_ssp, ssv_name
from itsense_cosim.fmi.units import base_unit_attributes
from itsense_cosim.scenarios.loop import CONNECTIONS, build_loop
from itsense_cosim.scenarios.scenario import builtin_scenario, load_scenario

# The ideal sensor (no noise, no quantisation) makes the archive, whose noise inputs stay
# at 0, the scenario itself; 0.5 s covers the first contact (about 67 ms) and its settling.
OVERRIDES = ("sensor.noise=false", "duration=0.5")
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
COMPONENTS = ("plant", "sensor", "controller")


@pytest.fixture(scope="module")
def scenario():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_scenario(builtin_scenario("cylinder_38mm"), OVERRIDES)


@pytest.fixture(scope="module")
def loop(scenario):
    return build_loop(scenario)


@pytest.fixture(scope="module")
def archive(scenario, tmp_path_factory):
    return export_ssp(scenario, tmp_path_factory.mktemp("ssp"))


@pytest.fixture(scope="module")
def unpacked(archive, tmp_path_factory):
    folder = tmp_path_factory.mktemp("ssp_unpacked")
    with zipfile.ZipFile(archive) as z:
        z.extractall(folder)
    return folder


def _master_force(loop, algorithm: str) -> np.ndarray:
    """Normal force (N) of the native blocks under the master, at t_1 .. t_n."""
    split_p = np.cumsum([b.n_params for b in loop.blocks])[:-1]
    split_x = np.cumsum([b.nx for b in loop.blocks])[:-1]
    units = [BlockUnit(b, loop.period, p=p, x0=x) for b, p, x in
             zip(loop.blocks, np.split(loop.p, split_p), np.split(loop.x0, split_x),
                 strict=True)]
    n = int(round(loop.scenario.values["duration"] / loop.period))
    frame = Master(units, CONNECTIONS, loop.period, algorithm=algorithm,
                   external={"sensor.noise": np.zeros(6)}).run(
        n + 1, record=["plant.normal_force"])
    return frame["plant_normal_force"].to_numpy()[1:]


@pytest.fixture(scope="module")
def lagged(loop):
    return _master_force(loop, "jacobi-lagged")


@pytest.fixture(scope="module")
def resolved(loop):
    return _master_force(loop, "jacobi")


def _schema(name: str):
    etree = pytest.importorskip("lxml.etree")
    fmpy = pytest.importorskip("fmpy")
    return etree.XMLSchema(etree.parse(str(Path(fmpy.__file__).parent / "ssp" / "schema"
                                           / name)))


def test_ssd_and_ssv_are_valid_against_the_ssp_1_0_schemas(unpacked):
    from lxml import etree

    ssd = _schema("SystemStructureDescription.xsd")
    ssd.assertValid(etree.parse(str(unpacked / SSD_NAME)))
    ssv = _schema("SystemStructureParameterValues.xsd")
    for comp in COMPONENTS:
        ssv.assertValid(etree.parse(str(unpacked / ssv_name(comp))))


def test_fmpy_validates_every_fmu_of_the_archive(unpacked):
    from fmpy.validation import validate_fmu

    for comp in COMPONENTS:
        assert validate_fmu(str(unpacked / "resources" / f"{comp}.fmu")) == [], comp


def test_connections_join_an_output_to_an_input_of_one_declared_unit(unpacked):
    root = ET.parse(unpacked / SSD_NAME).getroot()
    units = {u.get("name"): u.find("ssc:BaseUnit", NS).attrib
             for u in root.findall("ssd:Units/ssc:Unit", NS)}
    connectors = {}
    for comp in root.findall("ssd:System/ssd:Elements/ssd:Component", NS):
        assert (unpacked / comp.get("source")).is_file()
        for c in comp.findall("ssd:Connectors/ssd:Connector", NS):
            connectors[(comp.get("name"), c.get("name"))] = (
                c.get("kind"), c.find("ssc:Real", NS).get("unit"))
    assert {name for name, _ in connectors} == set(COMPONENTS)
    connections = root.findall("ssd:System/ssd:Connections/ssd:Connection", NS)
    # 3 + 3 wrench components twice, 2 actuator angles, 2 torques.
    assert len(connections) == 16
    for c in connections:
        start = connectors[(c.get("startElement"), c.get("startConnector"))]
        end = connectors[(c.get("endElement"), c.get("endConnector"))]
        assert (start[0], end[0]) == ("output", "input")
        assert start[1] == end[1] and start[1] is not None
        assert units[start[1]] == base_unit_attributes(start[1])


def test_parameter_sets_hold_the_scenario_values(unpacked, loop):
    split = np.cumsum([b.n_params for b in loop.blocks])[:-1]
    for comp, block, values in zip(COMPONENTS, loop.blocks, np.split(loop.p, split),
                                   strict=True):
        root = ET.parse(unpacked / ssv_name(comp)).getroot()
        got = {p.get("name"): float(p.find("ssv:Real", NS).get("value"))
               for p in root.findall("ssv:Parameters/ssv:Parameter", NS)}
        assert got == dict(zip((p.name for p in block.parameters), values.tolist(),
                               strict=True))


def _libcosim_force(archive: Path, folder: Path, n: int) -> np.ndarray:
    pytest.importorskip("libcosimpy")
    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    execution = CosimExecution.from_ssp_file(str(archive), step_size=round(1e-3 * 1e9))  # ns
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer=observer)
    index = execution.slave_index_from_instance_name("plant")
    md = read_model_description(str(folder / "resources" / "plant.fmu"))
    vr = next(v.valueReference for v in md.modelVariables if v.name == "normal_force")
    force = []
    for _ in range(n):
        execution.step()
        force.append(observer.last_real_values(slave_index=index, variable_references=[vr])[0])
    return np.array(force)


def test_libcosim_runs_the_archive_as_the_lagged_master(archive, unpacked, lagged):
    """libcosim's fixed-step algorithm is ``"jacobi-lagged"``: the same CasADi Functions,
    in C here and in CasADi's virtual machine there, agree to rounding (measured: bit for
    bit); the tolerance, 1e-6 of the force's range, is the issue's."""
    got = _libcosim_force(archive, unpacked, lagged.size)
    assert np.ptp(lagged) > 1.0
    assert np.max(np.abs(got - lagged)) < 1e-6 * np.ptp(lagged)


def test_ecos_runs_the_archive_as_the_lagged_master(archive, lagged, scenario):
    """ecos applies SSV parameter sets only when ``init`` names them (the scenario's name)."""
    try:
        import ecospy
    except (ImportError, OSError) as exc:  # OSError: Debian's libtbb12 is missing
        pytest.skip(f"ecospy unavailable: {exc}")
    with ecospy.EcosSimulation(ssp_path=str(archive), step_size=1e-3) as sim:
        sim.init(parameter_set=scenario.values["name"])
        assert sim.get_real("controller::tangential_speed") == 0.002
        got = []
        for _ in range(lagged.size):
            sim.step(1)
            got.append(sim.get_real("plant::normal_force"))
    assert np.max(np.abs(np.array(got) - lagged)) < 1e-6 * np.ptp(lagged)


def test_the_lag_of_other_masters_against_the_native_loop(lagged, resolved, loop):
    """Both the sensor and the controller feed through, so a master without feedthrough
    resolution delays the wrench by two control periods and the actuator angles by one.
    That moves the first impact (2.06 N apart there, measured); once pressed (from 0.3 s)
    the two stay within 2 % of the 1 N set point (0.009 N measured), the envelope's bound
    on the force's ringing (``itsense_cosim.design.envelope``): the lag must not cost more
    than the loop is allowed to ring."""
    settled = slice(int(round(0.3 / loop.period)), None)
    assert np.max(np.abs(lagged[settled] - resolved[settled])) < 0.02
    assert np.max(np.abs(lagged - resolved)) > 0.1  # the lag is real, not a no-op


def test_bad_targets_are_refused(scenario, tmp_path):
    with pytest.raises(ParameterError, match="out: expected an existing folder or a .ssp"):
        export_ssp(scenario, tmp_path / "missing" / "system.ssp")
    with pytest.raises(ParameterError, match="out: expected an existing folder or a .ssp"):
        export_ssp(scenario, tmp_path / "system.zip")
    with pytest.raises(ParameterError, match="fmi_version"):
        export_ssp(scenario, tmp_path, fmi_version=4)


def test_the_command_line_reports_a_bad_scenario_in_one_line(tmp_path):
    """Through a subprocess, as a user runs it: exit 2 and one line naming the scenario."""
    done = subprocess.run([sys.executable, "-m", "itsense_cosim", "export-ssp", "no_such",
                           "--out", str(tmp_path)], capture_output=True, text=True,
                          check=False)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [done.stderr.strip()]
    assert "no built-in scenario 'no_such'" in done.stderr
