"""Atomic file output: a crash leaves the old file or the new one, never half of one.

Lives in the lowest layer because terrain exports need it too; `rover_sim` uses the same.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = ["atomic_path"]

#: Files are readable by everyone, as a plain ``open`` would make them under a usual umask
#: (``mkstemp`` alone would make them private).
FILE_MODE = 0o644


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], *, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; when the block succeeds it replaces ``path``.

    Write the file by name inside the block. The data are flushed to disk before the
    rename; on any error the temporary file is removed and ``path`` is untouched.
    ``suffix`` lets writers that insist on an extension (``numpy.savez``) keep theirs.
    """
    path = Path(path)
    handle, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(handle)
    temporary = Path(name)
    try:
        yield temporary
        with open(temporary, "rb+") as stream:
            os.fsync(stream.fileno())
        os.chmod(temporary, FILE_MODE)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
