"""Files written whole or not at all, and room for them checked before the work.

:func:`replaced` writes a file under a temporary name in its own folder and renames it over the
old one once it is complete and on disk: a failure at any point (a full disk, a signal) keeps the
old file whole and removes the temporary one. :func:`check_free_space` refuses, before anything
runs, an output larger than the free space where it goes. Nothing here imports the rest of
robocosim (FMU building, the SSP export and the output folders all use it).
"""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path

from orchestration.errors import NoRoom

__all__ = ["replaced", "write_bytes", "check_free_space", "fsync_folder"]

#: the share of a file system's free space an output may take
FREE_SPACE_SHARE = 0.95


def fsync_folder(folder: Path) -> None:
    """Flush ``folder``'s entries (a rename in it) to disk, where the platform can."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def replaced(path: str | Path, flush: bool = True):
    """``with replaced(path) as f:`` write the binary file ``f``; on leaving without an error it
    becomes ``path`` (flushed to disk, then renamed over the old file); on an error the old file is
    left as it was and the temporary file is removed. ``flush=False``: not flushed to disk (whole
    against a kill or a full disk, not against a power failure), for a file in a folder that is
    not flushed either."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.urandom(4).hex()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o644)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            if flush:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    if flush:
        fsync_folder(path.parent)


def write_bytes(path: str | Path, data: bytes, flush: bool = True) -> Path:
    """``data`` as the file ``path``, replaced whole (:func:`replaced`, ``flush`` as there)."""
    with replaced(path, flush) as f:
        f.write(data)
    return Path(path)


def _existing(path: Path) -> Path:
    """``path`` or its nearest existing parent (where the file system is asked)."""
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_free_space(path: str | Path, need: int, what: str) -> None:
    """Raise :class:`NoRoom` if ``need`` bytes (``what``, e.g. "the results") do not fit in the
    free space where ``path`` is (checked on its nearest existing folder)."""
    where = _existing(Path(path))
    try:
        free = shutil.disk_usage(where).free
    except OSError:
        return
    if need > FREE_SPACE_SHARE * free:
        raise NoRoom(
            f"{what} need about {_size(need)} in '{path}', but its file system has "
            f"{_size(free)} free; free some space or choose another place"
        )


def _size(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} TB"
