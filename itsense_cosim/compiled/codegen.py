"""CasADi Functions as compiled C, cached by the model, called on numpy arrays directly.

A library is cached under a digest of the Function it is generated from (its CasADi
serialisation, :func:`function_key`), CasADi's version, the compiler and its flags: a
changed model, option or CasADi version gives a new library, and a second run with the same
model neither compiles nor generates C, since the digest needs no source. Without a C
compiler the Function is returned as it is (CasADi's virtual machine) with a warning.

:class:`BufferedCall` evaluates a Function straight into preallocated numpy arrays, since
for the estimators' folds over hundreds of contacts converting the DM results to numpy
rivals the computation itself.
"""

import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import ParameterError

__all__ = ["compiled", "compiled_from", "build_library", "function_key", "has_compiler",
           "cache_dir", "BufferedCall"]

# Hidden visibility lets GCC inline CasADi's small helpers (casadi_copy, casadi_sq), which
# a shared library otherwise calls through the PLT: with -O3, 14 % off the closed loop when
# it still ran as a CasADi-generated chunk (the estimator's steps use this now). The define
# makes the generated code mark its entry points visible.
_FLAGS = ("-O3", "-fPIC", "-shared", "-fvisibility=hidden", "-DGCC_HASCLASSVISIBILITY")

# One build at a time in a process: CasADi's code generation and library loading are not
# thread-safe (four threads at once corrupted the heap), and two threads building the same
# library would write the same temporary file.
_BUILDING = threading.Lock()


def cache_dir() -> Path:
    """Where compiled libraries are kept: ``$ITSENSE_CACHE`` or ``~/.cache/itsense-cosim``."""
    root = os.environ.get("ITSENSE_CACHE") or Path.home() / ".cache" / "itsense-cosim"
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


def _compiler():
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def has_compiler() -> bool:
    """Whether a C compiler is found (``$CC``, ``cc`` or ``gcc``)."""
    return _compiler() is not None


def compiled(fn: ca.Function, flags=_FLAGS) -> ca.Function:
    """``fn`` compiled to a shared library and loaded back as a CasADi external Function.

    Parameters
    ----------
    fn : casadi.Function
        An SX or MX Function with no dependency on CasADi plugins.
    flags : tuple of str
        Compiler flags.
    """
    return compiled_from(fn.name(), function_key(fn, "casadi codegen"), lambda: fn, flags)


def compiled_from(name: str, key: str, build, flags=_FLAGS) -> ca.Function:
    """As :func:`compiled` of ``build()``, building the Function only on a cache miss.

    With no C compiler, ``build()`` is returned as it is.

    Parameters
    ----------
    name : str
        The Function's name, as ``build()`` names it.
    key : str
        What the Function is made from, as :func:`function_key` of it with
        ``"casadi codegen"`` among its parts: two Functions of one key must be the same.
    build : callable
        Of no arguments, returning the Function.
    flags : tuple of str
        Compiler flags.
    """
    if not has_compiler():
        warnings.warn("no C compiler found: running CasADi's virtual machine, which is slower",
                      RuntimeWarning, stacklevel=3)
        return build()
    with _BUILDING:
        lib = _library(name, key, lambda: _casadi_source(build()), tuple(flags), ("-lm",))
        return ca.external(name, str(lib))


def _casadi_source(fn: ca.Function) -> str:
    """The C of CasADi's own code generation for ``fn``."""
    with tempfile.TemporaryDirectory(prefix="itsense-cg-") as tmp:
        src_name = f"{fn.name()}.c"
        cg = ca.CodeGenerator(src_name, {"with_header": False})
        cg.add(fn)
        cg.generate(tmp + os.sep)
        return Path(tmp, src_name).read_text()


def function_key(fn: ca.Function, *parts) -> str:
    """A digest of what C generated from ``fn`` depends on, without generating it.

    Parameters
    ----------
    fn : casadi.Function
        The Function; its serialisation holds every operation, constant, name and option.
    *parts
        Whatever else the C depends on (the generator's own version, a lane count ...),
        as their ``repr``.

    Returns
    -------
    str
        A hex digest over ``fn``, CasADi's version and ``parts``.
    """
    digest = hashlib.sha256(fn.serialize().encode())
    digest.update(repr((ca.__version__, *parts)).encode())
    return digest.hexdigest()


def build_library(name: str, source, flags, libraries=("-lm",), key: str | None = None) -> Path:
    """The shared library of C ``source``, compiled into the cache unless there already.

    Parameters
    ----------
    name : str
        Base name of the library file, as of the C source's entry points.
    source : str or callable
        The C source, or a function of no arguments returning it, called only when the
        cache does not hold the library yet.
    flags : iterable of str
        Compiler flags.
    libraries : iterable of str
        Linker arguments after the source, ``("-lm",)`` by default.
    key : str, optional
        What ``source`` is made from, the cache's key with the compiler and its arguments:
        two sources of one key must be the same C (:func:`function_key`). The source
        itself by default.

    Returns
    -------
    pathlib.Path
        The cached shared library.

    Raises
    ------
    RuntimeError
        When there is no C compiler or it fails (with its messages).
    """
    if not has_compiler():
        raise RuntimeError(f"compiling {name}: no C compiler found (set CC)")
    if key is None:
        key = source() if callable(source) else source
    with _BUILDING:
        return _library(name, key, source, tuple(flags), tuple(libraries))


def _library(name, key: str, source, flags, libraries) -> Path:
    cc = _compiler()
    digest = hashlib.sha256("\0".join((key, *flags, *libraries, cc)).encode()).hexdigest()
    lib = cache_dir() / f"{name}_{digest[:20]}.so"
    if not lib.exists():
        text = source() if callable(source) else source
        with tempfile.TemporaryDirectory(prefix="itsense-cc-") as tmp:
            src = Path(tmp, f"{name}.c")
            src.write_text(text)
            partial = lib.with_suffix(f".{os.getpid()}.tmp")
            proc = subprocess.run([cc, *flags, str(src), "-o", str(partial), *libraries],
                                  capture_output=True, text=True)
        if proc.returncode != 0:
            partial.unlink(missing_ok=True)
            raise RuntimeError(f"compiling {name} failed:\n{proc.stderr[-2000:]}")
        os.replace(partial, lib)
    return lib


class BufferedCall:
    """``fn`` bound to numpy arrays it reads and writes in place.

    Parameters
    ----------
    fn : casadi.Function
        With dense inputs and outputs.

    Notes
    -----
    Calling it copies the arguments into the input arrays, evaluates ``fn`` and returns the
    output arrays (shaped as ``fn``'s outputs). They are overwritten by the next call in the
    same thread: copy what must outlive it. Each thread has arrays of its own, since a
    process shares one instance per compiled structure and a Dask worker may run several
    points at once in threads.
    """

    def __init__(self, fn: ca.Function):
        for i in range(fn.n_in()):
            if not fn.sparsity_in(i).is_dense():
                raise ParameterError(f"fn: input {fn.name_in(i)!r} of {fn.name()} is sparse; "
                                     "expected dense inputs and outputs")
        for i in range(fn.n_out()):
            if not fn.sparsity_out(i).is_dense():
                raise ParameterError(f"fn: output {fn.name_out(i)!r} of {fn.name()} is "
                                     "sparse; expected dense inputs and outputs")
        self.function = fn
        self._local = threading.local()

    def _arrays(self):
        """This thread's ``(inputs, outputs, trigger)``, made on its first call."""
        local = self._local
        if not hasattr(local, "trigger"):
            fn = self.function
            local.buffer, local.trigger = fn.buffer()
            # Column-major, as CasADi stores a dense matrix: the flat views share the memory.
            local.inputs = [np.zeros(fn.size_in(i), order="F") for i in range(fn.n_in())]
            local.outputs = [np.zeros(fn.size_out(i), order="F") for i in range(fn.n_out())]
            for i, arr in enumerate(local.inputs):
                local.buffer.set_arg(i, arr.reshape(-1, order="F"))
            for i, arr in enumerate(local.outputs):
                local.buffer.set_res(i, arr.reshape(-1, order="F"))
        return local.inputs, local.outputs, local.trigger

    def __call__(self, *args):
        """Evaluate on ``args`` (broadcast to the input shapes: a vector fills a column)."""
        inputs, outputs, trigger = self._arrays()
        if len(args) != len(inputs):
            raise ParameterError(f"{self.function.name()}: expected {len(inputs)} "
                                 f"arguments, got {len(args)}")
        for dst, src, i in zip(inputs, args, range(len(args)), strict=True):
            src = np.asarray(src, dtype=float)
            try:
                dst[...] = src.reshape(dst.shape) if src.size == dst.size else src
            except ValueError:
                raise ParameterError(
                    f"{self.function.name()}: argument {self.function.name_in(i)!r} has "
                    f"shape {src.shape}, expected {dst.shape}") from None
        trigger()
        return tuple(outputs)
