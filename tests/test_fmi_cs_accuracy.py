"""Co-Simulation of the default finger FMU against converged Model Exchange (issue 21).

The case: the default FMU pressing open loop, ``tau[1]`` lowered by 30 mN m from its start
value for 2 s; the output compared is the normal force. Model Exchange is fmpy's CVODE at
rtol 1e-9, converged to 4.5e-5 N (against rtol 1e-11) on a 2.27 N range.
"""

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.util import validate_result

from itsense_cosim.fmi import export_fmu
from itsense_cosim.fmi.plant_fmu import plant_exportable
from itsense_cosim.plant import build_finger

PRESS = -0.03  # N m, the change of tau[1] from its start value
STOP = 2.0  # s
STIFF = {"contact_stiffness": 1e8, "friction_sigma0": 1e6}  # 100 and 220 times the defaults
DRIVERLESS = {"actuator1_damping": 0.0, "actuator2_damping": 0.0}

pytestmark = pytest.mark.slow


def _build(folder, version: int, **options):
    """The finger FMU as export_plant_fmu builds it, compiled at -O0: half the build time
    of -O2, for equations that round alike."""
    model = plant_exportable(build_finger(), **options)
    return export_fmu(model, folder / "finger.fmu", fmi_version=version,
                      compiler_flags=("-O0",))


def _pressing(fmu) -> dict:
    """The press, on the finger of the issue: actuators without the drivers' damping."""
    md = read_model_description(str(fmu))
    start = next(float(v.start) for v in md.modelVariables if v.name == "tau[1]")
    return {"tau[1]": start + PRESS, **DRIVERLESS}


def _run(fmu, fmi_type: str, stop_time: float = STOP, extra=None, **options):
    return simulate_fmu(str(fmu), fmi_type=fmi_type, stop_time=stop_time, output_interval=1e-3,
                        start_values=_pressing(fmu) | (extra or {}), output=["normal_force"],
                        **options)


@pytest.fixture(scope="module", params=[2, 3], ids=["fmi2", "fmi3"])
def runs(request, tmp_path_factory):
    """The default FMU of one FMI version, its CS run and its converged ME run."""
    fmu = _build(tmp_path_factory.mktemp("cs_accuracy"), request.param)
    me = _run(fmu, "ModelExchange", solver="CVode", relative_tolerance=1e-9)
    return {"version": request.param, "fmu": fmu, "cs": _run(fmu, "CoSimulation"), "me": me}


@pytest.fixture(scope="module")
def ros2(runs, tmp_path_factory):
    """The former default, ROS2 at 1e-4 s, as an FMU of the same FMI version."""
    return _build(tmp_path_factory.mktemp("ros2"), runs["version"], scheme="ros2", step=1e-4)


def _deviation(result, reference) -> float:
    """Largest normal-force difference as a fraction of the reference's range."""
    force = reference["normal_force"]
    return float(np.abs(result["normal_force"] - force).max() / np.ptp(force))


def test_co_simulation_agrees_with_converged_model_exchange(runs):
    """The default CS (DOPRI5, error-controlled, 1e-4 s) stays within 2 % of the normal
    force's range of converged ME all along the 2 s press (measured: 0.04 %)."""
    assert np.ptp(runs["me"]["normal_force"]) > 2.0  # the case of the issue: 2.27 N
    assert _deviation(runs["cs"], runs["me"]) < 0.02


def test_fmpy_validates_model_exchange_against_a_co_simulation_reference(runs):
    """fmpy's validate_result finds no sample of the ME run outside the band around CS."""
    assert validate_result(runs["me"], runs["cs"]) == 0


def test_ros2_co_simulation_is_the_discrepancy_of_the_issue(runs, ros2):
    """The former default, ROS2 at 1e-4 s, damps the contact chatter: 1.16 N off (51 % of
    the range), and fmpy's validation rejects ME against it; the test above would see it."""
    cs = _run(ros2, "CoSimulation")
    assert _deviation(cs, runs["me"]) > 0.3
    assert validate_result(runs["me"], cs) > 0


def test_default_co_simulation_survives_a_stiff_contact(runs, ros2):
    """With the contact 100 and the bristles 220 times stiffer, DOPRI5 bisects its way through
    the onset and the press stays finite and near 1 N, where ROS2 at 1e-4 s diverges."""
    cs = _run(runs["fmu"], "CoSimulation", stop_time=0.2, extra=STIFF)
    assert np.all(np.isfinite(cs["normal_force"]))
    assert 0.5 < cs["normal_force"][-1] < 2.0
    with pytest.raises(FMICallException):
        _run(ros2, "CoSimulation", stop_time=0.2, extra=STIFF)
