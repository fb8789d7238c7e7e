"""Built structures (models, blocks, their CasADi Functions) kept on disk between processes.

A builder decorated with :func:`stored` is called once per key: its result is pickled (the
CasADi Functions and expressions in it as CasADi's serialisation) next to the compiled
libraries (:func:`~itsense_cosim.compiled.codegen.cache_dir`), and a later process loads it
instead of building it again. The key is made without building anything: the builder's
name and arguments, CasADi's and Python's versions and a digest of this package's source
files, so an edited model (any change to the code that builds it) misses the cache.

A file is written whole or not at all (:func:`~itsense_cosim.files.atomic_write`); a
file that cannot be read back (truncated, from another build of CasADi) is built anew and
replaced. The cache trusts its folder as it trusts the libraries it loads from there.
"""

import functools
import hashlib
import pickle
import sys
import warnings
from pathlib import Path

import casadi as ca

from ..files import atomic_write
from .codegen import cache_dir

__all__ = ["stored", "source_digest", "structure_key"]

_PACKAGE = Path(__file__).resolve().parent.parent


_CODE_SUFFIXES = (".py", ".c", ".h", ".urdf")
"""The package's files that make up its code: modules, C templates and the built-in fingers.
The scenarios are data a run reads, hashed where they are read (a sweep's point ids)."""


@functools.cache
def source_digest(root=None) -> str:
    """A digest of the package's code: its files of :data:`_CODE_SUFFIXES`, by path and content.

    What a structure is built from, and what computes a sweep's rows, is this code; hashing
    all of it, rather than the modules one builder happens to call today, cannot miss a
    dependency. ``root`` is a copy of the package to hash instead of this one; an installed
    wheel and an editable checkout of the same code give the same digest.
    """
    root = _PACKAGE if root is None else Path(root)
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.suffix in _CODE_SUFFIXES
                       and "__pycache__" not in p.parts and p.is_file()):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def structure_key(name: str, arguments) -> str | None:
    """The cache's key of builder ``name`` on ``arguments``, or None when there is none.

    Parameters
    ----------
    name : str
        The builder's name.
    arguments : tuple
        Its arguments; their ``repr`` is the key, so they must be values (numbers, strings,
        frozen dataclasses of them) whose ``repr`` says everything they hold.

    Returns
    -------
    str or None
        A hex digest over ``name``, ``arguments``, CasADi's and Python's versions and
        :func:`source_digest`; None when an argument's ``repr`` is an object's address,
        which would name no structure across processes.
    """
    text = repr(arguments)
    if " at 0x" in text:
        return None
    parts = (name, text, ca.__version__, sys.version, source_digest())
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()


def stored(name: str):
    """A decorator keeping the results of a builder in the cache folder across processes.

    Parameters
    ----------
    name : str
        Names the builder's files (``structure_<name>_<digest>.pkl``).

    Returns
    -------
    callable
        Taking the builder (positional arguments only, see :func:`structure_key`) and
        returning it loading its result from the cache, or building and storing it.
    """
    def decorate(build):
        @functools.wraps(build)
        def load_or_build(*arguments):
            key = structure_key(name, arguments)
            if key is None:
                return build(*arguments)
            path = cache_dir() / f"structure_{name}_{key[:24]}.pkl"
            found = _load(path)
            if found is not None:
                return found[0]
            value = build(*arguments)
            _save(path, value)
            return value

        return load_or_build

    return decorate


def _load(path: Path):
    """``(value,)`` read from ``path``, or None when it is missing or unreadable."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    try:
        with ca.global_unpickle_context():
            return (pickle.loads(data),)
    except Exception:  # noqa: BLE001 -- any damage to the file means: build it again
        return None


def _save(path: Path, value) -> None:
    """``value`` pickled to ``path`` (:func:`~itsense_cosim.files.atomic_write`); a failure
    only warns, since the value is built and the next process builds it again."""
    try:
        with ca.global_pickle_context():
            data = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
        atomic_write(path, lambda tmp: tmp.write_bytes(data))
    except Exception as exc:  # noqa: BLE001 -- pickle raises several kinds; none may stop a run
        warnings.warn(f"structure cache: {path.name} not written ({exc})", RuntimeWarning,
                      stacklevel=3)
