"""An FMI 2.0 or 3.0 FMU as a co-simulation :class:`~itsense_cosim.cosim.master.Unit`.

Ports come from the modelDescription (read with ``fmpy.read_model_description``): every
variable of causality input or output, of any type but Binary, as a
:class:`~itsense_cosim.cosim.fmu_variables.TypedPort` with its type and unit (its own, else
its declared type's); vectors ``base[i]`` and matrices ``base[i,j]`` form one port
(:mod:`~itsense_cosim.cosim.fmu_variables`). Parameters are the variables of causality
parameter. ``start_values`` are checked against each variable's type: finite floats,
integers within their type's range, Booleans, strings, enumeration items by value or name.

A Co-Simulation FMU is advanced by ``fmi*DoStep``. It may stop before the step's end: an
FMI 2 ``fmi2Discard`` with ``fmi2Terminated`` true, or an FMI 3 ``terminateSimulation``;
the unit then records the FMU's last successful time in :attr:`FMUUnit.terminated_at` and
the master ends the run there. An FMI 3 early return without termination is stepped on to
the step's end. A Model Exchange FMU is integrated by
:class:`~itsense_cosim.cosim.fmu_events.ModelExchange`: an error-controlled Runge-Kutta
pair (``tolerance``), with time, state and step events, event iteration, and discrete
inputs set in Event Mode.

Out of scope, refused with an error naming the FMU: FMI 3 Scheduled Execution, clocks,
array variables (FMI 3 dimensions) and Binary ports.

Safety: the archive is checked before anything is extracted (a zip whose entries inflate
with the right CRC, no entry escaping the extraction folder, a modelDescription of FMI 2.0
or 3.0, a binary for this platform that loads and exports the FMI functions). It is
extracted into ``workdir`` when given, else into a temporary folder that :meth:`close` (or
the garbage collector, or a failed construction) removes. Loading a binary never leaves
the process in another working directory.
"""

import math
import os
import shutil
import tempfile
import weakref
import xml.etree.ElementTree as ET
import zipfile
import zlib
from pathlib import Path, PurePosixPath

import numpy as np

from ..errors import ParameterError, SimulationError
from .fmu_events import DEFAULT_TOLERANCE, ModelExchange
from .fmu_variables import (
    FLOATS,
    check_value,
    group_ports,
    items_of,
    parameters,
    port_dtype,
    type_of,
    unit_definitions,
)
from .master import Unit

__all__ = ["FMUUnit", "INTERFACES"]

INTERFACES = ("CoSimulation", "ModelExchange")
_DISCARD = 2  # fmi2Discard and fmi3Discard
# fmpy's get/set method suffix per type: FMI 2 has four, FMI 3 one per type.
_FMI2_ACCESS = {"Float64": "Real", "Int32": "Integer", "Enumeration": "Integer",
                "Boolean": "Boolean", "String": "String"}


def _platform_folder(fmi_version: str) -> str:
    import fmpy

    return fmpy.platform if fmi_version.startswith("2") else fmpy.platform_tuple


def _safe_members(path: Path, label: str) -> list[str]:
    if not path.is_file():
        raise ParameterError(f"{label}: no such file")
    if not zipfile.is_zipfile(path):
        raise ParameterError(f"{label}: not a zip archive (corrupt or not an FMU)")
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
            bad = archive.testzip()
    except (zipfile.BadZipFile, zlib.error, OSError, EOFError) as exc:
        raise ParameterError(f"{label}: corrupt archive ({type(exc).__name__}: {exc})") from exc
    if bad is not None:
        raise ParameterError(f"{label}: corrupt archive (bad CRC in {bad!r})")
    for name in names:
        parts = PurePosixPath(name.replace("\\", "/")).parts
        if name.startswith(("/", "\\")) or ".." in parts or (parts and ":" in parts[0]):
            raise ParameterError(f"{label}: archive entry {name!r} would be written outside "
                                 "the extraction folder; refusing to extract")
    if "modelDescription.xml" not in names:
        raise ParameterError(f"{label}: no modelDescription.xml in the archive")
    return names


def _fmi_version(path: Path, label: str) -> str | None:
    """The fmiVersion attribute, read before fmpy parses (and may choke on) the rest."""
    try:
        with zipfile.ZipFile(path) as archive:
            root = ET.fromstring(archive.read("modelDescription.xml"))
    except ET.ParseError as exc:
        raise ParameterError(f"{label}: modelDescription.xml is not valid XML ({exc})") from exc
    return root.get("fmiVersion")


def _interface(md, interface: str | None, label: str) -> str:
    """The interface to use; ParameterError when it is not offered or out of scope."""
    offered = {"CoSimulation": md.coSimulation, "ModelExchange": md.modelExchange}
    if interface is not None and interface not in INTERFACES:
        raise ParameterError(f"interface: expected one of {INTERFACES}, got {interface!r}")
    if not any(offered.values()):
        kind = ("only Scheduled Execution, which is out of scope here"
                if getattr(md, "scheduledExecution", None) is not None else "no interface")
        raise ParameterError(f"{label}: offers {kind}; this master runs Co-Simulation and "
                             "Model Exchange FMUs")
    if interface is None:
        return "CoSimulation" if md.coSimulation is not None else "ModelExchange"
    if offered[interface] is None:
        other = [k for k, v in offered.items() if v is not None]
        raise ParameterError(f"{label}: does not offer {interface} (it offers "
                             f"{', '.join(other)})")
    return interface


def _check_scope(md, label: str) -> None:
    """Refuse the variables this importer does not handle, naming the first one."""
    for v in md.modelVariables:
        if getattr(v, "dimensions", None):
            raise ParameterError(f"{label}: array variable {v.name!r} (FMI 3 dimensions) "
                                 "is not supported; use scalar variables")
        if v.type == "Clock" or getattr(v, "clocks", None):
            raise ParameterError(f"{label}: variable {v.name!r} is a clock or clocked; "
                                 "clocks are out of scope here")
        if v.type == "Binary" and v.causality in ("input", "output"):
            raise ParameterError(f"{label}: Binary {v.causality} {v.name!r} is not "
                                 "supported as a port")


def _binary(md, names: list, identifier: str, label: str) -> str:
    folder = _platform_folder(md.fmiVersion)
    binary = f"binaries/{folder}/{identifier}{'.dll' if folder.startswith('win') else '.so'}"
    if binary not in names:
        have = sorted({n.split("/")[1] for n in names
                       if n.startswith("binaries/") and n.count("/") >= 2})
        raise ParameterError(f"{label}: no binary for this platform ({binary}); it has "
                             f"binaries for: {', '.join(have) or 'none'}"
                             + ("; it carries sources/: rebuild it, e.g. with "
                                "`fmpy compile`" if any(n.startswith("sources/")
                                                        for n in names) else ""))
    return binary


class FMUUnit(Unit):
    """An FMU as a unit of :class:`~itsense_cosim.cosim.master.Master`.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` archive.
    name : str, optional
        Unit name (the model identifier if None).
    interface : {"CoSimulation", "ModelExchange"}, optional
        Which interface to use; Co-Simulation when the FMU offers it, if None.
    step_size : float, optional
        Communication step (s) per ``do_step``: the master's step if None (Co-Simulation),
        the DefaultExperiment step size if None (Model Exchange, where it also bounds the
        integration step).
    start_values : dict, optional
        ``{variable name: value}`` set before initialization: parameters, inputs and
        variables with an exact or approximate start (e.g. states), of the variable's type.
    workdir : str or Path, optional
        Existing folder to extract into (a subfolder named after the unit); a temporary
        folder removed by :meth:`close` if None.
    tolerance : float, optional
        Relative tolerance of the Model Exchange integration, the absolute one being it
        times each state's nominal: the DefaultExperiment tolerance if None, else
        :data:`~itsense_cosim.cosim.fmu_events.DEFAULT_TOLERANCE`.

    Raises
    ------
    ParameterError
        Naming the FMU: missing file, corrupt archive, unsafe entry, unsupported FMI version,
        interface or variables out of scope, missing or unloadable binary, unknown variable
        names or start values of the wrong type.
    """

    def __init__(self, path, name: str | None = None, interface: str | None = None,
                 step_size: float | None = None, start_values=None, workdir=None,
                 tolerance: float | None = None):
        from fmpy import read_model_description

        self.path = Path(path)
        label = f"FMU {str(path)!r}"
        names = _safe_members(self.path, label)
        version = _fmi_version(self.path, label)
        if version not in ("2.0", "3.0"):
            raise ParameterError(f"{label}: unsupported FMI version {version!r}; "
                                 "expected 2.0 or 3.0")
        try:
            md = read_model_description(str(self.path), validate=False)
        except Exception as exc:
            raise ParameterError(f"{label}: cannot read modelDescription.xml ({exc})") from exc
        self.interface = _interface(md, interface, label)
        self.model_description, self.label = md, label
        offered = md.coSimulation if self.interface == "CoSimulation" else md.modelExchange
        self.model_identifier = offered.modelIdentifier
        _binary(md, names, self.model_identifier, label)
        _check_scope(md, label)
        self.name = name or self.model_identifier
        self.fmi_version = int(md.fmiVersion[0])
        self._vars = {v.name: v for v in md.modelVariables}
        units = unit_definitions(md)
        self.inputs, self._input_vars = group_ports(md.modelVariables, "input", units)
        self.outputs, self._output_vars = group_ports(md.modelVariables, "output", units)
        self.parameters = parameters(md.modelVariables, label, units)
        self.feedthrough = _has_feedthrough(md)
        self.start_values = self._check_start_values(dict(start_values or {}), label)
        self.n_states = md.numberOfContinuousStates
        self.step_size = self._step_size(step_size)
        self.tolerance = self._tolerance(tolerance)
        self.terminated_at = None
        self._fmu = self._me = None
        self._extract(workdir)
        try:
            self._load().freeLibrary()
        except BaseException:
            self.close()
            raise

    def _step_size(self, step_size) -> float | None:
        """The checked step (s): Model Exchange falls back on the DefaultExperiment's."""
        md = self.model_description
        if self.interface == "ModelExchange" and step_size is None:
            # fmpy keeps the attribute's text.
            default = md.defaultExperiment.stepSize if md.defaultExperiment else None
            step_size = None if default is None else float(default)
            if step_size is None:
                raise ParameterError(f"{self.label}: step_size: needed for Model Exchange "
                                     "(no DefaultExperiment stepSize)")
        if step_size is not None and not (math.isfinite(step_size) and step_size > 0):
            raise ParameterError(f"step_size: expected a step > 0 s, got {step_size!r}")
        return None if step_size is None else float(step_size)

    def _extract(self, workdir) -> None:
        """Extract the archive, closing the unit if that fails.

        Into ``workdir``'s subfolder named after the unit, or into a temporary folder that
        :meth:`close` removes if ``workdir`` is None.
        """
        if workdir is None:
            self._folder = Path(tempfile.mkdtemp(prefix="itsense-fmu-unit-"))
            self._cleanup = weakref.finalize(self, shutil.rmtree, self._folder, True)
        else:
            base = Path(workdir)
            if not base.is_dir():
                raise ParameterError(f"workdir: expected an existing folder, got {str(workdir)!r}")
            self._folder = base / self.name
            if self._folder.exists():
                shutil.rmtree(self._folder)
            self._folder.mkdir()
            self._cleanup = None
        try:
            with zipfile.ZipFile(self.path) as archive:
                archive.extractall(self._folder)
        except (zipfile.BadZipFile, zlib.error, OSError) as exc:
            self.close()
            raise ParameterError(f"{self.label}: cannot extract ({type(exc).__name__}: "
                                 f"{exc})") from exc
        except BaseException:
            self.close()
            raise

    def _load(self):
        """A new fmpy instance of the binary; ParameterError if it does not load.

        fmpy changes into the binary's folder to load it and does not change back when
        loading fails: the working directory is restored here either way.
        """
        from fmpy import fmi2, fmi3

        cs = self.interface == "CoSimulation"
        cls = {(2, True): fmi2.FMU2Slave, (2, False): fmi2.FMU2Model,
               (3, True): fmi3.FMU3Slave, (3, False): fmi3.FMU3Model}[(self.fmi_version, cs)]
        cwd = os.getcwd()
        try:
            return cls(guid=self.model_description.guid, unzipDirectory=str(self._folder),
                       modelIdentifier=self.model_identifier, instanceName=self.name)
        except Exception as exc:
            raise ParameterError(f"{self.label}: cannot load its binary for "
                                 f"{_platform_folder(self.model_description.fmiVersion)} "
                                 f"({type(exc).__name__}: {exc})") from exc
        finally:
            os.chdir(cwd)

    def _check_start_values(self, values: dict, label: str) -> dict:
        checked = {}
        for key, value in values.items():
            var = self._vars.get(key)
            if var is None:
                close = [n for n in self._vars if key.split("[")[0] in n][:8]
                raise ParameterError(f"{label}: start_values: unknown variable {key!r}"
                                     + (f" (similar: {', '.join(close)})" if close else ""))
            settable = (var.causality in ("parameter", "input")
                        or var.initial in ("exact", "approx"))
            if var.variability == "constant" or not settable:
                raise ParameterError(f"{label}: start_values: {key!r} ({var.causality}, "
                                     f"initial {var.initial}) cannot be set")
            kind = type_of(var)
            if kind in ("Binary", "Clock"):
                raise ParameterError(f"{label}: start_values: {key!r} is a {kind}; "
                                     "not supported")
            checked[key] = check_value(kind, value, f"{label}: start_values: {key!r}",
                                       items_of(var))
        return checked

    # --- FMI calls -------------------------------------------------------------------------

    def _call(self, what: str, fn, *args):
        try:
            return fn(*args)
        except SimulationError:
            raise
        except Exception as exc:
            raise SimulationError(f"unit {self.name!r} ({self.label}): {what} failed: {exc}",
                                  time=getattr(self, "time", math.nan)) from exc

    def _access(self, op: str, kind: str):
        """fmpy's bound get or set method for values of FMI type ``kind``."""
        if self.fmi_version == 2:
            return getattr(self._fmu, op + _FMI2_ACCESS[kind])
        return getattr(self._fmu, op + ("Int64" if kind == "Enumeration" else kind))

    def _set_values(self, variables, values) -> None:
        """Set ``values`` of ``variables`` (one FMI call per type)."""
        by_kind: dict[str, tuple[list, list]] = {}
        for v, value in zip(variables, values, strict=True):
            vrs, vals = by_kind.setdefault(type_of(v), ([], []))
            vrs.append(v.valueReference)
            vals.append(value)
        for kind, (vrs, vals) in by_kind.items():
            self._access("set", kind)(vrs, vals)

    def _tolerance(self, tolerance) -> float:
        """The checked relative tolerance of Model Exchange."""
        if tolerance is None:
            default = self.model_description.defaultExperiment
            tolerance = getattr(default, "tolerance", None) or DEFAULT_TOLERANCE
            tolerance = float(tolerance)  # fmpy keeps the attribute's text
        if not (isinstance(tolerance, int | float) and 0 < tolerance < 1):
            raise ParameterError(f"tolerance: expected a relative tolerance in (0, 1), got "
                                 f"{tolerance!r}")
        return float(tolerance)

    def _nominals(self) -> list[float]:
        """Each continuous state's nominal magnitude, in state order (1 if not given)."""
        states = [d.variable.derivative for d in self.model_description.derivatives]
        return [abs(float(getattr(v, "nominal", None) or 1.0)) for v in states]

    def setup(self, start_time: float) -> None:
        self._free()
        md, cs = self.model_description, self.interface == "CoSimulation"
        self.time, self.terminated_at = float(start_time), None
        fmu = self._call("loading the binary", self._load)
        if self.fmi_version == 3 and cs:
            self._call("instantiate", lambda: fmu.instantiate(earlyReturnAllowed=True))
        else:
            self._call("instantiate", fmu.instantiate)
        self._fmu, self._held = fmu, {}
        if self.fmi_version == 2:
            self._call("setupExperiment", lambda: fmu.setupExperiment(startTime=start_time))
        if self.start_values:
            self._call("setting start values", self._set_values,
                       [self._vars[k] for k in self.start_values],
                       list(self.start_values.values()))
        if self.fmi_version == 2:
            self._call("enterInitializationMode", fmu.enterInitializationMode)
        else:
            self._call("enterInitializationMode",
                       lambda: fmu.enterInitializationMode(startTime=start_time))
        self._call("exitInitializationMode", fmu.exitInitializationMode)
        if not cs:
            self._me = ModelExchange(
                fmu, self.fmi_version, self.n_states, md.numberOfEventIndicators,
                self.step_size, getattr(md.modelExchange, "needsCompletedIntegratorStep",
                                        False), self._call, self.time,
                f"unit {self.name!r} ({self.label})", self.tolerance, self._nominals())
            if self._me.terminated:
                self.terminated_at = self.time

    def set_input(self, name: str, value) -> None:
        port = self.port(name, output=False)
        variables = self._input_vars[name]
        what = f"unit {self.name!r}: input {name}"
        if port.type in FLOATS:
            values = np.asarray(value, dtype=float).reshape(-1).tolist()
        else:
            values = [check_value(port.type, v, what, port.items)
                      for v in np.asarray(value, dtype=object).reshape(-1)]
        if len(values) != port.size:
            raise ParameterError(f"{what}: expected {port.size} values, got {len(values)}")
        discrete = port.type not in FLOATS or variables[0].variability == "discrete"
        if self._me is not None and discrete:
            # Discrete inputs change only in Event Mode: an input event when they change.
            if self._held.get(name) != values:
                self._held[name] = values
                self._me.input_event(lambda: self._call(f"setting input {name}",
                                                        self._set_values, variables, values))
            return
        self._call(f"setting input {name}", self._set_values, variables, values)

    def get_output(self, name: str) -> np.ndarray:
        port = self.port(name)
        vrs = [v.valueReference for v in self._output_vars[name]]
        values = self._call(f"getting output {name}", self._access("get", port.type), vrs)
        if port.type == "String":
            values = [v.decode("utf-8") if isinstance(v, bytes) else v for v in values]
        out = np.empty(len(values), dtype=port_dtype(port))
        out[:] = values
        return out

    def do_step(self, time: float, step: float) -> None:
        if self.terminated_at is not None:
            raise SimulationError(f"unit {self.name!r} ({self.label}): stepped after it "
                                  f"terminated at t = {self.terminated_at:.9g} s", time=time)
        if self._me is not None:
            self._me.advance(time + step)
            self.time = self._me.time
            if self._me.terminated:
                self.terminated_at = self.time
        elif self.fmi_version == 2:
            self._step_fmi2(time, step)
        else:
            self._step_fmi3(time, step)

    def _step_fmi2(self, time: float, step: float) -> None:
        from fmpy.fmi1 import FMICallException
        from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2Terminated

        what = f"doStep(t = {time:.9g} s, h = {step:.9g} s)"
        try:
            self._fmu.doStep(time, step)
        except FMICallException as exc:
            if exc.status != _DISCARD:
                raise SimulationError(f"unit {self.name!r} ({self.label}): {what} failed: "
                                      f"{exc}", time=time) from exc
            # Discard: the FMU stopped inside the step; it is done if it says terminated.
            if not self._call("fmi2GetBooleanStatus(fmi2Terminated)",
                              self._fmu.getBooleanStatus, fmi2Terminated):
                raise self._discarded(what, time) from exc
            self.time = self._call("fmi2GetRealStatus(fmi2LastSuccessfulTime)",
                                   self._fmu.getRealStatus, fmi2LastSuccessfulTime)
            self.terminated_at = self.time
            return
        self.time = time + step

    def _discarded(self, what: str, time: float) -> SimulationError:
        return SimulationError(f"unit {self.name!r} ({self.label}): {what} was discarded "
                               "without termination; this master does not retry steps",
                               time=time)

    def _step_fmi3(self, time: float, step: float) -> None:
        from fmpy.fmi1 import FMICallException

        end, t = time + step, time
        while True:
            what = f"doStep(t = {t:.9g} s, h = {end - t:.9g} s)"
            try:
                _, terminate, early, last = self._fmu.doStep(t, end - t)
            except FMICallException as exc:
                if exc.status != _DISCARD:
                    raise SimulationError(f"unit {self.name!r} ({self.label}): {what} "
                                          f"failed: {exc}", time=t) from exc
                # FMI 3 asks to stop by terminateSimulation, not by a Discard.
                raise self._discarded(what, t) from exc
            if terminate:
                self.time = self.terminated_at = last if early else end
                return
            if not early or last >= end:
                break
            if last <= t:
                raise SimulationError(f"unit {self.name!r} ({self.label}): doStep returned "
                                      f"early at t = {last:.9g} s without progress",
                                      time=t)
            t = last  # an early return (an internal event): step on to the step's end
        self.time = end

    def _free(self) -> None:
        self._me = None
        if self._fmu is not None:
            fmu, self._fmu = self._fmu, None
            try:
                fmu.terminate()
            except Exception:  # noqa: S110 - an instance that never initialized still frees
                pass
            fmu.freeInstance()

    def close(self) -> None:
        """Free the instance and remove the extracted files if they were temporary."""
        try:
            self._free()
        finally:
            if self._cleanup is not None:
                self._cleanup()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _has_feedthrough(md) -> bool:
    """Whether some output depends on an input (assumed when dependencies are not given)."""
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    if not inputs:
        return False
    for unknown in md.outputs:
        if unknown.dependencies is None:
            return True
        if any(d.name in inputs for d in unknown.dependencies):
            return True
    return not md.outputs and any(v.causality == "output" for v in md.modelVariables)
