"""Running a scenario with its plant as an FMU under the co-simulation master.

``simulation.plant = "fmu"`` replaces the plant block of the compiled loop by a
Co-Simulation FMU: ``simulation.fmu``, or the scenario's plant model exported once (FMI
``simulation.fmi_version``, the scenario's scheme and plant step) into
``cache_dir()/fmus``, keyed by a digest of its equations and metadata and reused while they
are unchanged. The native sensor and controller blocks, the loop's connections and the
same noise sequence complete the loop; :class:`~itsense_cosim.cosim.master.Master` steps it
one control period per macro step (the FMU integrates the period in internal steps of its
own). The recorded signals get the loop's names and units, so the result has the same
columns, summary, plots and estimates as a native run, plus ``"plant": "fmu"``, the FMU file
and the master algorithm. With the Jacobi algorithm (the default) every unit advances on the
inputs of the same instant, as the composed loop does, so the two runs agree sample by
sample to rounding (the FMU's C code against the compiled loop's).

A run stops on the native run's checks: a penetration beyond
:data:`~itsense_cosim.scenarios.recording.MAX_PENETRATION` (checked on each period's outputs
before they are recorded) and non-finite outputs (the master's check; a state that becomes
non-finite shows in the next period's outputs, one period later than the native loop, which
checks the state itself), or a failing FMU call. The surface estimators are fed from the
recorded periods after the run, which gives what feeding them between chunks would: the
estimate does not act back on the loop.
"""

import hashlib
import time
from pathlib import Path

import numpy as np

from ..compiled.codegen import cache_dir
from ..cosim.block import Port
from ..cosim.fmu_unit import FMUUnit
from ..cosim.graph import Connection
from ..cosim.master import BlockUnit, Master, Unit
from ..errors import ParameterError, ScenarioError, SimulationError
from ..fmi.export import export_fmu
from ..fmi.plant_fmu import plant_exportable
from ..units import same_unit
from .loop import CONNECTIONS, Loop, columns_for
from .reconstruction import Reconstruction
from .recording import MAX_PENETRATION, make_result, penetration_failure, progress_bar
from .results import SimulationResult
from .stepping import sensor_noise

__all__ = ["run_cosim", "plant_fmu_path", "plant_start_values", "exported_plant_fmu"]


def exported_plant_fmu(loop: Loop, fmi_version: int = 2) -> Path:
    """The plant FMU of ``loop`` exported into ``cache_dir()/fmus``, or the cached one.

    Parameters
    ----------
    loop : Loop
        Its model, ``simulation.scheme`` and ``simulation.plant_step`` define the FMU; the
        scenario's parameter values and posture are start values set at run time, so every
        scenario with the same finger and object shares one FMU.
    fmi_version : {2, 3}
        FMI standard version.

    Returns
    -------
    Path
        ``finger_<tip>_<object>_fmi<version>_<digest>.fmu``; the digest covers the
        equations (the serialised CasADi Functions), every variable's metadata and the FMI
        version, so a changed model gets a new file.
    """
    if fmi_version not in (2, 3):
        raise ParameterError(f"fmi_version: expected 2 or 3, got {fmi_version!r}")
    sim = loop.scenario.values["simulation"]
    model = plant_exportable(loop.model, sim["scheme"], sim["plant_step"])
    digest = hashlib.sha256(f"fmi{fmi_version}".encode())
    digest.update(repr((model.name, model.step_size, model.states, model.inputs,
                        model.parameters, model.output_variables, model.description,
                        model.version)).encode())
    for fn in (model.rhs, model.outputs, model.step):
        digest.update(fn.serialize().encode())
    folder = cache_dir() / "fmus"
    path = folder / f"{model.name}_fmi{fmi_version}_{digest.hexdigest()[:16]}.fmu"
    if not path.is_file():
        folder.mkdir(exist_ok=True)
        # export_fmu writes beside the target and renames: concurrent runs never see half
        # an archive, and the last one to finish wins with identical content.
        export_fmu(model, path, fmi_version=fmi_version)
    return path


def plant_start_values(loop: Loop, p_plant, x_plant) -> dict:
    """The plant FMU's start values, by variable name: its parameters and states.

    Parameters
    ----------
    loop : Loop
        The built loop whose plant the FMU is.
    p_plant : array_like
        The plant's parameter vector, in the order of ``loop.model.parameter_names``
        (SI units).
    x_plant : array_like
        The plant block's state, its integrator's states included, in the order of the
        block's state names (SI units).
    """
    return {**dict(zip(loop.model.parameter_names, p_plant, strict=True)),
            **dict(zip(loop.blocks[0].state_names(), x_plant, strict=True))}


def plant_fmu_path(loop: Loop) -> Path:
    """The FMU ``loop`` runs its plant with: ``simulation.fmu`` or the exported one.

    Raises
    ------
    ScenarioError
        When ``simulation.fmu`` names no file, with the path as resolved.
    """
    sim = loop.scenario.values["simulation"]
    if not sim["fmu"]:
        return exported_plant_fmu(loop, sim["fmi_version"])
    path = Path(sim["fmu"])
    if not path.is_file():
        raise ScenarioError(f"{loop.scenario.source}: simulation.fmu: no such file "
                            f"{sim['fmu']!r} (resolved to {path.resolve()}; a relative path "
                            "is taken from the working folder)")
    return path


class _Guard(Unit):
    """A unit that checks the plant's penetration in each period and ticks the progress bar.

    It checks before the master records the period; without outputs it changes nothing in
    the loop.

    Parameters
    ----------
    period : float
        Control period (s), its step.

    Attributes
    ----------
    bar : tqdm or None
        Progress bar advanced once per period.
    """

    name = "guard"
    feedthrough = False

    def __init__(self, period: float):
        self.inputs = (Port("penetration", 1, "m"),)
        self.step_size = period
        self.bar = None
        self.steps = 0

    def setup(self, start_time: float) -> None:
        self.steps = 0

    def set_input(self, name: str, value) -> None:
        depth = float(np.asarray(value).reshape(-1)[0])
        if depth > MAX_PENETRATION:
            raise SimulationError(penetration_failure(depth), time=self.steps * self.step_size)

    def get_output(self, name: str) -> np.ndarray:
        """The guard has no outputs: a ParameterError naming ``name``."""
        raise ParameterError(f"unit {self.name!r} has no output {name!r} (it has: none)")

    def do_step(self, time: float, step: float) -> None:
        self.steps += 1
        if self.bar is not None:
            self.bar.update(1)


def _recorded_ports(loop: Loop, plant: FMUUnit) -> list:
    """The loop's recorded output ports, checked against the FMU's outputs."""
    ports = [p for p in loop.block.outputs if columns_for([p])]
    have = {q.name: q for q in plant.outputs}
    for p in ports:
        owner, _, name = p.name.partition("_")
        if owner != "plant":
            continue
        if name not in have:
            raise ParameterError(f"{plant.label}: no output {name!r}, which the scenario "
                                 f"records (outputs: {', '.join(have) or 'none'})")
        if have[name].size != p.size or not same_unit(have[name].unit, p.unit):
            raise ParameterError(f"{plant.label}: output {name!r} has {have[name].size} "
                                 f"values in {have[name].unit!r}; the scenario expects "
                                 f"{p.size} in {p.unit!r}")
    return ports


def run_cosim(loop: Loop, progress: bool | None = None) -> SimulationResult:
    """Run ``loop``'s scenario with the plant as an FMU under the co-simulation master.

    Parameters
    ----------
    loop : Loop
        The scenario's loop (:func:`~itsense_cosim.scenarios.loop.build_loop`): its
        sensor and controller blocks, parameters, initial state and recorded columns.
    progress : bool, optional
        A progress bar (True), nothing (False), or by default a bar on a terminal, else
        progress lines (:class:`~itsense_cosim.scenarios.progress.ProgressLines`).

    Returns
    -------
    SimulationResult
        As :func:`~itsense_cosim.scenarios.runner.run_loop` gives, its summary also
        holding ``plant`` (``"fmu"``), ``fmu`` (the file), ``fmi_version`` and
        ``algorithm``.

    Raises
    ------
    ScenarioError
        When ``simulation.fmu`` names no file, or the scenario steers its exploration
        (``control.strategy`` other than ``"fixed"``).
    ParameterError
        For an FMU that cannot be used (corrupt, no binary for this platform, missing
        parameters, states or outputs).
    SimulationError
        When the run stops early; its ``partial`` holds the SimulationResult so far.
    """
    sc = loop.scenario
    sim = sc.values["simulation"]
    if sc.values["control"]["strategy"] != "fixed":
        raise ScenarioError(f"{sc.source}: control.strategy: the plant as an FMU runs the "
                            f"'fixed' exploration only, got {sc.values['control']['strategy']!r}")
    n_periods = int(round(sc.values["duration"] / loop.period))
    path = plant_fmu_path(loop)
    plant_block, *others = loop.blocks
    split_p = np.cumsum([b.n_params for b in loop.blocks])[:-1]
    split_x = np.cumsum([b.nx for b in loop.blocks])[:-1]
    p_parts, x_parts = np.split(loop.p, split_p), np.split(loop.x0, split_x)
    natives = [BlockUnit(b, loop.period, p=p, x0=x)
               for b, p, x in zip(others, p_parts[1:], x_parts[1:], strict=True)]
    start = plant_start_values(loop, p_parts[0], x_parts[0])
    noise = sensor_noise(loop, n_periods)
    guard = _Guard(loop.period)
    with FMUUnit(path, name=plant_block.name, start_values=start) as plant:
        ports = _recorded_ports(loop, plant)
        columns = columns_for(ports)
        order = [c[1] for c in columns]
        # The guard goes first: under Gauss-Seidel it then reads the penetration before
        # the plant steps, at the instant being recorded.
        master = Master([guard, plant, *natives],
                        [*CONNECTIONS, Connection("plant.penetration", "guard.penetration")],
                        loop.period, algorithm=sim["algorithm"],
                        external={"sensor.noise": lambda t: noise[int(round(t / loop.period))]})
        failure, stop = "", None
        guard.bar = progress_bar(loop, n_periods, progress)
        started = time.perf_counter()
        try:
            frame = master.run(n_periods, record=[p.name.replace("_", ".", 1) for p in ports])
        except SimulationError as exc:
            frame, stop = exc.partial, exc
            failure = str(exc)
        finally:
            if guard.bar is not None:
                guard.bar.close()
        wall = time.perf_counter() - started
        fmi_version = plant.fmi_version
    data = frame.to_numpy()[:, 1:][:, order]
    tracker = Reconstruction.for_loop(loop)
    tracker.update(data, loop.columns, frame["time"].to_numpy())
    result = make_result(loop, data, wall, tracker, failure, plant="fmu", fmu=str(path),
                         fmi_version=fmi_version, algorithm=sim["algorithm"])
    if stop is not None:
        raise SimulationError(stop.reason, time=stop.time, partial=result) from stop
    if result.failure:
        raise SimulationError(result.failure, time=float(frame["time"].iloc[-1]),
                              partial=result)
    return result
