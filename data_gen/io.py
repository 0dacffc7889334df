"""Atomic file writing, shared by the dataset builder and coalesce_lite's outputs."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["atomic_write"]


def atomic_write(path, write) -> Path:
    """Write a file so that readers see either the old file or the whole new one.

    ``write(fileobj)`` fills a temporary file in the same folder, which is then
    flushed to disk and moved onto ``path`` with :func:`os.replace`. On any
    exception, ``KeyboardInterrupt`` included, the temporary file is removed and
    ``path`` is left as it was.

    Parameters
    ----------
    path : str or Path
        Destination; its folder must exist.
    write : callable
        ``write(fileobj)`` with a binary file object.

    Returns
    -------
    Path

    Examples
    --------
    >>> atomic_write("/tmp/hello.txt", lambda f: f.write(b"hello"))  # doctest: +SKIP
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0o022)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600 files; use the usual mode
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
