"""Files written whole or not at all: every file the package writes goes through here.

A reader (a user's script, a sweep's next worker, a later process loading the cache) never
sees half of a file: it is written under a temporary name in its own folder and renamed.
"""

import os
import tempfile
from pathlib import Path

__all__ = ["atomic_write"]


def _umask() -> int:
    mask = os.umask(0o22)
    os.umask(mask)
    return mask


_UMASK = _umask()


def atomic_write(path, write) -> Path:
    """Call ``write(tmp_path)`` and rename the file to ``path`` once it is complete.

    The temporary file lies in ``path``'s folder (made when missing), so the rename is
    atomic; it is removed if ``write`` raises. The file gets the permissions a plain
    ``open`` would give it (the umask's), not the temporary file's owner-only ones.

    Parameters
    ----------
    path : path-like
        The file to write.
    write : callable
        Called with the temporary file's path (a :class:`pathlib.Path`); writes the whole
        file there.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
