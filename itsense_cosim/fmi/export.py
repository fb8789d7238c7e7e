"""Export an :class:`ExportableModel` as an FMI 2.0 or 3.0 FMU, compiled, with its C sources.

One archive holds Model Exchange and Co-Simulation, the binary for this platform and the
sources to rebuild it elsewhere.
"""

import hashlib
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from pathlib import Path

from ..errors import ITSenseError, ParameterError
from ..files import atomic_write
from ._layout import flatten
from .codegen import write_sources
from .model import ExportableModel
from .model_description import build_description, model_description

__all__ = ["FMUExportError", "export_fmu", "write_archive"]

# Folder names of the platform binary in the FMU (x86-64 Linux only, where gcc runs here).
_PLATFORM = {2: "linux64", 3: "x86_64-linux"}
_TOKEN_PLACEHOLDER = "{00000000-0000-0000-0000-000000000000}"


class FMUExportError(ITSenseError, RuntimeError):
    """The FMU could not be built (compiler missing or compilation failed)."""


def _token(flat, fmi_version: int, stop_time: float, default_step: float) -> str:
    """A GUID that changes whenever the interface or any equation changes."""
    digest = hashlib.sha256(str(fmi_version).encode())
    digest.update(model_description(flat, fmi_version, _TOKEN_PLACEHOLDER, [], stop_time,
                                    default_step).encode())
    for f in flat.functions.values():
        digest.update(f.serialize().encode())
    return "{" + str(uuid.UUID(bytes=digest.digest()[:16])) + "}"


def _compile(sources: Path, files: list[str], library: Path, compiler: str,
             flags: tuple[str, ...]) -> None:
    if shutil.which(compiler) is None:
        raise FMUExportError(f"compiler: {compiler!r} not found on PATH")
    library.parent.mkdir(parents=True)
    # No visibility flag: the sources hide everything but the fmi* functions themselves
    # (fmu_core.h, codegen.py), so this binary equals any rebuild from sources/.
    command = [compiler, "-shared", "-fPIC", "-std=c99", *flags,
               "-I", str(sources), *(str(sources / f) for f in files if f.endswith(".c")),
               "-o", str(library), "-lm"]
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise FMUExportError(
            f"compilation failed ({' '.join(command)}):\n{result.stderr.strip()}"
        )


def export_fmu(model: ExportableModel, path, *, fmi_version: int = 2, stop_time: float = 1.0,
               default_step: float | None = None, compiler: str = "gcc",
               compiler_flags: tuple[str, ...] = ("-O2",)) -> Path:
    """Build an FMU offering Model Exchange and Co-Simulation for ``model``.

    Model Exchange evaluates ``model.rhs``; Co-Simulation advances with ``model.step``,
    splitting each communication step into whole internal steps of ``model.step_size``
    (a communication step that is not a whole multiple is refused with fmi*Error). Values,
    units, ranges and start values come from the model's metadata. The FMU supports
    get/set/serialize FMU state and directional derivatives, has no event indicators, and
    carries its C sources in ``sources/`` (with ``buildDescription.xml`` for FMI 3).

    Parameters
    ----------
    model : ExportableModel
        The model; checked first.
    path : str or Path
        Target ``.fmu`` file, or an existing folder to write ``<model.name>.fmu`` into. The
        archive is written to a temporary file beside it and renamed, so the target is never
        half-written.
    fmi_version : {2, 3}
        FMI standard version.
    stop_time : float
        DefaultExperiment stop time (s), > 0.
    default_step : float, optional
        DefaultExperiment communication step (s), a whole multiple of ``model.step_size``
        (its default).
    compiler : str
        C compiler executable (gcc-compatible flags).
    compiler_flags : tuple of str
        Extra compiler flags, e.g. optimisation.

    Returns
    -------
    Path
        The written FMU.

    Raises
    ------
    ParameterError
        Bad arguments or an inconsistent model.
    FMUExportError
        The compiler is missing or the compilation failed.
    """
    if fmi_version not in (2, 3):
        raise ParameterError(f"fmi_version: expected 2 or 3, got {fmi_version!r}")
    flat = flatten(model)
    if not (isinstance(stop_time, int | float) and 0 < stop_time < float("inf")):
        raise ParameterError(f"stop_time: expected a finite value > 0 (s), got {stop_time!r}")
    step = model.step_size if default_step is None else default_step
    ratio = step / model.step_size if isinstance(step, int | float) else float("nan")
    if not (ratio >= 1 and abs(ratio - round(ratio)) <= 1e-9 * ratio):
        raise ParameterError(
            f"default_step: expected a whole multiple of step_size = {model.step_size} s, "
            f"got {default_step!r}"
        )
    target = Path(path)
    if target.is_dir():
        target = target / f"{model.name}.fmu"
    if target.suffix != ".fmu" or not target.parent.is_dir():
        raise ParameterError(
            f"path: expected an existing folder or a .fmu file in one, got {str(path)!r}"
        )

    token = _token(flat, fmi_version, stop_time, step)
    with tempfile.TemporaryDirectory(prefix="itsense-fmu-") as tmp:
        root = Path(tmp)
        sources = root / "sources"
        sources.mkdir()
        files = write_sources(flat, token, fmi_version, sources)
        if fmi_version == 3:
            (sources / "buildDescription.xml").write_text(build_description(model.name, files))
        library = root / "binaries" / _PLATFORM[fmi_version] / f"{model.name}.so"
        _compile(sources, files, library, compiler, tuple(compiler_flags))
        (root / "modelDescription.xml").write_text(
            model_description(flat, fmi_version, token, files, stop_time, step)
        )
        return write_archive(root, target)


def write_archive(root: Path, target: Path) -> Path:
    """Zip the folder ``root`` (deflated, sorted, relative paths) into ``target``, atomically.

    Parameters
    ----------
    root : pathlib.Path
        The archive's content: an FMU's or an SSP's unpacked tree.
    target : pathlib.Path
        The archive to write.

    Returns
    -------
    pathlib.Path
        ``target``.
    """
    def write(tmp):
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as archive:
            for file in sorted(root.rglob("*")):
                if file.is_file():
                    archive.write(file, file.relative_to(root).as_posix())

    return atomic_write(target, write)
