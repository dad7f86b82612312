"""The folders FMUs are unzipped into, owned by the process that made them.

Each FMU instance gets a new folder ``robocosim_fmu_*`` in the temporary folder (``mkdtemp``: mode
0700, an unpredictable name) holding :data:`MARKER`, which records robocosim and the owning
process (its id, start time and PID namespace), and the FMU unpacked into ``fmu/``. The owner
removes the folder when the instance closes; a folder whose owner was killed (``kill -9``) is
removed by the next instantiation, which names it in one line on stderr. Only folders that carry
the marker, of this user, are ever removed: a folder's name alone says nothing about who made it.

Members are checked by their declared sizes and names before anything is unpacked
(:func:`orchestration.fmi.inspect.check_members`) and unpacked in streaming reads.

A folder may be unpacked ahead (:func:`offer`: the command line unpacks each paper FMU in a
thread from its start): the instance takes it if the FMU file is still the one unpacked (same device, inode,
size, modification and change time), else unpacks the file itself; :func:`discard_offers`
removes what no instance took.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import Callable

from orchestration.errors import FmuFileError
from orchestration.fmi.inspect import _check_members

__all__ = [
    "unzip_fmu",
    "remove_stale",
    "new_folder",
    "unpack",
    "identity",
    "offer",
    "discard_offers",
    "MARKER",
    "PREFIX",
]

#: the name prefix of an unzip folder, and the marker file in it
PREFIX = "robocosim_fmu_"
MARKER = "robocosim-unzip.json"
_TAG = "robocosim FMU unzip folder"


def _started(pid: int) -> int | None:
    """The start time of process ``pid`` (clock ticks after boot; Linux), None if unknown."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            fields = f.read().rpartition(b")")[2].split()
        return int(fields[19])  # field 22 of stat, the 20th after the command name
    except (OSError, ValueError, IndexError):
        return None


def _namespace() -> str | None:
    """This process's PID namespace (Linux; None if unknown): a process id means something only
    within it (a container sharing the temporary folder has its own)."""
    try:
        return os.readlink("/proc/self/ns/pid")
    except OSError:
        return None


#: this process's (start time, PID namespace), by its id (a forked child is another process)
_OWN: dict[int, tuple[int | None, str | None]] = {}


def _ended(pid: int, started: int | None) -> bool:
    """Whether the process ``pid`` that started at ``started`` has ended (its id may be reused)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # a process of another user: alive
        pass
    now = _started(pid)
    return started is not None and now is not None and now != started


def unzip_fmu(fmu: str | Path, label: str) -> tuple[str, str]:
    """A new marked folder with the FMU ``fmu`` unpacked (errors name ``label``); returns (the
    folder, to remove when done; the FMU's unzip directory in it). A folder unpacked ahead for
    it (:func:`offer`) is taken if it holds the file as it is now."""
    remove_stale()
    ahead = _take(fmu)
    if ahead is not None:
        return ahead
    top, inner = new_folder()
    try:
        unpack(fmu, inner, label)
    except BaseException:
        shutil.rmtree(top, ignore_errors=True)
        raise
    return top, inner


def new_folder() -> tuple[str, str]:
    """A new folder in the temporary folder with this process's marker: (the folder, the path
    of its ``fmu/`` where an FMU is to be unpacked)."""
    top = tempfile.mkdtemp(prefix=PREFIX)
    try:
        pid = os.getpid()
        if pid not in _OWN:  # this process's start time and namespace, read once
            _OWN[pid] = (_started(pid), _namespace())
        started, ns = _OWN[pid]
        marker = {"owner": _TAG, "pid": pid, "started": started, "ns": ns}
        with open(os.path.join(top, MARKER), "x") as f:
            json.dump(marker, f)
    except BaseException:
        shutil.rmtree(top, ignore_errors=True)
        raise
    return top, os.path.join(top, "fmu")


def identity(path: str | Path) -> tuple[int, ...] | None:
    """(device, inode, size, modification and change time) of the file ``path``; None if there
    is none."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


def unpack(
    fmu: str | Path, inner: str, label: str, expected: tuple[int, ...] | None = None
) -> None:
    """Unpack the FMU ``fmu`` into the new folder ``inner``, its members checked first (errors
    name ``label``); ``expected``: the :func:`identity` the file must have."""
    try:
        with open(fmu, "rb") as f:
            if expected is not None and _fd_identity(f.fileno()) != expected:
                raise FmuFileError(f"'{label}' changed while it was being unpacked")
            with zipfile.ZipFile(f) as z:
                _check_members(z, label)
                z.extractall(inner)  # member by member, in streaming reads
    except (zipfile.BadZipFile, EOFError) as exc:
        raise FmuFileError(f"'{label}' is not a readable FMU: {exc}") from None


def _fd_identity(fd: int) -> tuple[int, ...]:
    st = os.fstat(fd)
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


# ------------------------------------------------------------------ unpacked ahead
#: FMU (absolute path) -> (folder, its fmu/, the file's identity, ``ready()``, ``cancel()``)
_AHEAD: dict[str, tuple[str, str, tuple[int, ...], Callable[[], bool], Callable[[], None]]] = {}


def offer(
    fmu: str | Path,
    top: str,
    inner: str,
    ident: tuple[int, ...],
    ready: Callable[[], bool],
    cancel: Callable[[], None],
) -> None:
    """Have the next :func:`unzip_fmu` of ``fmu`` take the folder ``top`` (from
    :func:`new_folder`), into whose ``inner`` someone else (a thread started ahead) unpacks the
    FMU file of identity ``ident``: ``ready()`` waits for that and says whether it succeeded,
    ``cancel()`` stops it. A folder not taken is removed by :func:`discard_offers`."""
    old = _AHEAD.pop(os.path.abspath(fmu), None)
    if old is not None:
        _discard(old)
    _AHEAD[os.path.abspath(fmu)] = (top, inner, ident, ready, cancel)


def _take(fmu: str | Path) -> tuple[str, str] | None:
    """The folder unpacked ahead for ``fmu``, if it was unpacked whole from the file that is
    there now (else it is removed: None)."""
    entry = _AHEAD.pop(os.path.abspath(fmu), None)
    if entry is None:
        return None
    top, inner, ident, ready, _ = entry
    if ready() and identity(fmu) == ident:
        return top, inner
    shutil.rmtree(top, ignore_errors=True)
    return None


def _discard(entry) -> None:
    top, _, _, _, cancel = entry
    cancel()
    shutil.rmtree(top, ignore_errors=True)


def discard_offers() -> None:
    """Stop the unpacking ahead that no instance took, and remove its folders."""
    while _AHEAD:
        _discard(_AHEAD.popitem()[1])


def _owner(folder: Path) -> dict | None:
    """The marker of ``folder`` if it is a robocosim unzip folder of this user (None if not)."""
    try:
        st = folder.lstat()
        if not folder.is_dir() or folder.is_symlink() or st.st_uid != os.getuid():
            return None
        m = folder / MARKER
        if m.is_symlink() or not m.is_file() or m.stat().st_size > 4096:
            return None
        data = json.loads(m.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    ok = isinstance(data, dict) and data.get("owner") == _TAG
    return data if ok and isinstance(data.get("pid"), int) else None


def remove_stale(root: str | Path | None = None) -> list[Path]:
    """Remove the unzip folders in ``root`` (default: the temporary folder) whose owning process
    has ended, each named in one line on stderr; the folders removed."""
    root = Path(root or tempfile.gettempdir())
    removed: list[Path] = []
    try:
        entries = [e for e in os.scandir(root) if e.name.startswith(PREFIX)]
    except OSError:
        return removed
    for entry in entries:
        folder = Path(entry.path)
        data = _owner(folder)
        if data is None or data.get("ns") != _namespace():  # not ours, or not ours to judge
            continue
        started = data.get("started") if isinstance(data.get("started"), int) else None
        if not _ended(data["pid"], started):
            continue
        shutil.rmtree(folder, ignore_errors=True)
        if not folder.exists():
            removed.append(folder)
            print(
                f"robocosim: removed {folder}, the FMU folder of process {data['pid']}, "
                f"which has ended",
                file=sys.stderr,
                flush=True,
            )
    return removed
