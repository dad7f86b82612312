"""What robocosim owns on disk, and how it puts its outputs there.

A folder is robocosim's only if it carries the marker :data:`MARKER`, a JSON file that records
the kind of output (``run``, ``adaptive``, ``reference``, ``study``, ``fmus``) and the files and
folders robocosim wrote into it (its manifest). Ownership is never inferred from file names: a
folder without the marker, or with an entry its manifest does not list, is refused in one line
naming what is there, before any work; an empty folder may be used.

:class:`OutputFolder` is taken before a run starts (use ``with``):

* the target is checked: not the current folder, one of its parents or ``/``; a symbolic link
  is written through to the folder it points to (the link stays as it is);
* it is locked by ``.<name>.lock`` beside it (an ``fcntl`` lock, opened without following a
  symbolic link, holding the owner's process id): a second writer is refused naming the first;
* under the lock, what dead processes left beside it is recovered, each in one line on stderr:
  complete results of a run that ended between the two renames of its commit are put back when
  the target is missing, unfinished folders are removed;
* the files go into a private folder beside the target (``.<name>.<random>``, with the marker and
  the owner's process id and start time); :meth:`OutputFolder.commit` lists them in the marker,
  checks the target again and swaps the two folders in one step (Linux ``renameat2`` with
  ``RENAME_EXCHANGE``; elsewhere two renames), then removes the files the old manifest lists. If
  something foreign appeared at the target meanwhile, the results stay in a sibling folder
  (:class:`orchestration.errors.OutputMoved` names it) and the target is left as it is.

A study's folder is updated in place (it holds the cache a study resumes from): ``in_place=True``
takes the same checks and lock, and :meth:`OutputFolder.record` lists what was written.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import os
import shutil
import sys
from pathlib import Path

from orchestration.durable import write_bytes
from orchestration.errors import OutputError, OutputMoved

__all__ = [
    "MARKER",
    "OutputFolder",
    "precheck",
    "check_output_path",
    "foreign_entries",
    "read_marker",
]

#: the file that marks a folder as robocosim's output and lists what robocosim wrote into it
MARKER = ".robocosim.json"
#: the marker of robocosim versions that did not list their files
LEGACY_MARKER = ".robocosim-run"
#: the kinds of one run's results: a run's folder may take the place of another's
RESULTS = {"run", "adaptive", "reference"}
#: how many foreign entries a message names
SHOWN = 3


def _note(text: str) -> None:
    print(f"robocosim: note: {text}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------- the marker
def read_marker(folder: Path) -> dict | None:
    """The marker of ``folder`` (a dict with at least ``kind``), None if it has none (or one that
    is not robocosim's: not a regular file, not JSON, no kind)."""
    path = Path(folder) / MARKER
    try:
        if not path.is_file() or path.is_symlink():
            return None
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("kind"), str) else None


def _marker_bytes(data: dict) -> bytes:
    return (json.dumps(data, indent=1, sort_keys=True) + "\n").encode()


def _write_marker(folder: Path, data: dict, flush: bool = True) -> None:
    write_bytes(folder / MARKER, _marker_bytes(data), flush)


def _write_claim(folder: Path, data: dict) -> None:
    """The first marker of the new, empty private ``folder``, written in place and not flushed
    to disk: nobody else reads the folder before :meth:`OutputFolder.commit`, which replaces the
    marker whole (flushed); a process killed while writing it leaves a marker that does not read
    as robocosim's, as a temporary file would."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    fd = os.open(folder / MARKER, flags, 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(_marker_bytes(data))


def _entries(folder: Path) -> tuple[list[str], list[str]]:
    """(files, folders) under ``folder``, relative, '/'-separated, links not followed; the
    marker left out."""
    files, folders = [], []
    for root, dirs, names in os.walk(folder):
        rel = Path(root).relative_to(folder)
        for d in list(dirs):
            if os.path.islink(os.path.join(root, d)):  # a link is an entry, never walked into
                dirs.remove(d)
                names.append(d)
            else:
                folders.append((rel / d).as_posix())
        files += [(rel / n).as_posix() for n in names if (rel / n).as_posix() != MARKER]
    return sorted(files), sorted(folders)


def _manifest(folder: Path, trees: tuple[str, ...] = ()) -> dict:
    """What ``folder`` holds, as its marker lists it (``trees``: folders owned as a whole)."""
    files, folders = _entries(folder)
    inside = [f"{t}/" for t in trees]
    return {
        "files": [f for f in files if not f.startswith(tuple(inside))],
        "folders": [d for d in folders if d not in trees and not d.startswith(tuple(inside))],
        "trees": list(trees),
    }


def foreign_entries(folder: Path, kind: str, shown: Path | None = None) -> list[str]:
    """The entries of the existing folder ``folder`` that robocosim did not write as output of
    ``kind`` (relative names; an empty list: the folder is empty or robocosim's own). A marker
    of another kind raises :class:`OutputError`."""
    files, folders = _entries(folder)
    marker = read_marker(folder)
    if marker is None:
        files += [MARKER] if os.path.lexists(folder / MARKER) else []
        return _shown_entries(files, folders)
    if not _same_kind(marker["kind"], kind):
        raise OutputError(
            f"'{shown or folder}' is robocosim's {marker['kind']} output, not {kind} output; "
            f"choose another folder"
        )
    return _unlisted(marker, files, folders)


def _same_kind(a: str, b: str) -> bool:
    """Output of kind ``a`` may take the place of output of kind ``b`` (one run's results)."""
    return a == b or {a, b} <= RESULTS


def _unlisted(marker: dict, files: list[str], folders: list[str]) -> list[str]:
    """The ``files`` and ``folders`` that ``marker`` does not list, for a message."""
    trees = tuple(marker.get("trees") or ())
    inside = tuple(f"{t}/" for t in trees)
    owned_files, owned_folders = set(marker.get("files") or ()), set(marker.get("folders") or ())
    kept_folders = [d for d in folders if d not in trees and not d.startswith(inside)]
    return _shown_entries(
        [f for f in files if f not in owned_files and not f.startswith(inside)],
        [d for d in kept_folders if d not in owned_folders],
    )


def _shown_entries(files: list[str], folders: list[str]) -> list[str]:
    """Foreign files, and foreign folders that hold none of them (an empty one, say)."""
    return sorted(files) + sorted(
        f"{d}/" for d in folders if not any(f.startswith(f"{d}/") for f in files)
    )


def _top(entries: list[str]) -> str:
    """The first :data:`SHOWN` entries, for a message."""
    shown = ", ".join(entries[:SHOWN])
    return shown + (f" and {len(entries) - SHOWN} more" if len(entries) > SHOWN else "")


def check_usable(folder: Path, kind: str, shown: Path, flag: str) -> None:
    """Refuse (:class:`OutputError`) an existing ``folder`` that is not robocosim's ``kind``
    output: a file, a folder without the marker, or one with entries its manifest does not
    list; ``shown`` is the path as the user gave it."""
    if not os.path.lexists(folder):
        return
    if not folder.is_dir():
        raise OutputError(f"{flag} '{shown}' is a file, not a folder")
    foreign = foreign_entries(folder, kind, shown)
    if not foreign:
        return
    if LEGACY_MARKER in foreign:
        raise OutputError(
            f"{flag} '{shown}' was written by an earlier robocosim that did not record its "
            f"files; remove it or choose another {flag}"
        )
    raise OutputError(
        f"{flag} '{shown}' holds {_top(foreign)}, which robocosim did not write; "
        f"choose another {flag} (or empty it)"
    )


def precheck(path: str | Path, kind: str, flag: str = "--output") -> None:
    """Refuse now, before any work, an output ``path`` that :class:`OutputFolder` would refuse
    (checked again, under its lock, when it is taken)."""
    check_usable(check_output_path(path, flag), kind, Path(path), flag)


def check_output_path(path: str | Path, flag: str = "--output") -> Path:
    """The real path of the output ``path`` (symbolic links resolved); refuses the current folder,
    one of its parents and ``/``, whose replacement would take the shell's working directory."""
    real = Path(os.path.realpath(Path(path)))
    cwd = Path(os.path.realpath(Path.cwd()))
    if real == cwd or real in cwd.parents or real == Path(real.anchor):
        raise OutputError(
            f"{flag} '{path}' is the current folder, one of its parents or /; give a folder "
            f"of its own, e.g. {flag} results"
        )
    return real


# ---------------------------------------------------------------------- processes
def _start_time(pid: int) -> str | None:
    """When process ``pid`` started (Linux: clock ticks since boot), None if unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rpartition(")")[2].split()[19]


#: this process's start time, by its id (a forked child is another process)
_OWN_START: dict[int, str | None] = {}


def _own_start_time(pid: int) -> str | None:
    """:func:`_start_time` of this process ``pid``, read once."""
    if pid not in _OWN_START:
        _OWN_START[pid] = _start_time(pid)
    return _OWN_START[pid]


def _alive(marker: dict) -> bool:
    """The process that wrote ``marker`` (its ``pid`` and ``started``) is still running."""
    pid = marker.get("pid")
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    started = marker.get("started")
    return started is None or _start_time(pid) in (None, started)


# ---------------------------------------------------------------------- renames
_AT_FDCWD = -100
_RENAME_NOREPLACE, _RENAME_EXCHANGE = 1, 2


def _renameat2():
    """libc's ``renameat2`` (Linux, glibc 2.28 or later), None where there is none."""
    if not sys.platform.startswith("linux"):
        return None
    try:  # glibc's name first: find_library runs ldconfig in a child process at every start
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
    except OSError:
        from ctypes.util import find_library

        try:
            libc = ctypes.CDLL(find_library("c") or "libc.so.6", use_errno=True)
        except OSError:
            return None
    try:
        f = libc.renameat2
    except AttributeError:
        return None
    f.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    f.restype = ctypes.c_int
    return f


_RENAMEAT2 = _renameat2()


def _rename2(src: Path, dst: Path, flags: int) -> bool:
    """``renameat2(src, dst, flags)``; False where the platform or file system has no such
    rename (then the caller does what it can), an OSError for any other failure."""
    if _RENAMEAT2 is None:
        return False
    if _RENAMEAT2(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(dst))


def _free_name(path: Path, tag: str) -> Path:
    """A sibling of ``path`` named ``<name>.<tag>`` (with a number if that exists)."""
    candidate, n = path.with_name(f"{path.name}.{tag}"), 1
    while os.path.lexists(candidate):
        n += 1
        candidate = path.with_name(f"{path.name}.{tag}-{n}")
    return candidate


def _inside(names) -> list[str]:
    """The relative names of a marker's list that stay inside its folder (no '..', not absolute)."""
    return [
        n
        for n in names or ()
        if isinstance(n, str) and n and not Path(n).is_absolute() and ".." not in Path(n).parts
    ]


def remove_owned(folder: Path, shown: Path) -> None:
    """Remove what ``folder``'s marker lists, the marker, and the folder if then empty. If
    something else is left (written by someone else), the folder is renamed to a visible
    sibling of ``shown`` and a note names it."""
    marker = read_marker(folder) or {}
    for name in _inside(marker.get("files")):
        with contextlib.suppress(OSError):
            (folder / name).unlink()
    for name in _inside(marker.get("trees")):
        shutil.rmtree(folder / name, ignore_errors=True)
    for name in sorted(_inside(marker.get("folders")), key=lambda d: -d.count("/")):
        with contextlib.suppress(OSError):
            (folder / name).rmdir()
    with contextlib.suppress(OSError):
        (folder / MARKER).unlink()
    try:
        folder.rmdir()
    except OSError:
        left = sorted(set(_entries(folder)[0] + _entries(folder)[1]))
        kept = _free_name(folder.parent / shown.name, "kept")
        os.rename(folder, kept)
        _note(
            f"'{shown}' also held {_top(left)}, which robocosim did not write: "
            f"kept in {kept.parent / kept.name}/"
        )


# ---------------------------------------------------------------------- the folder
class OutputFolder:
    """The output folder ``target`` of one run or study (use ``with``).

    Parameters
    ----------
    target : str or Path
        The folder as the user gave it.
    kind : str
        What it holds: ``run``, ``adaptive``, ``reference``, ``study``, ...
    flag : str
        The flag that named it, for messages (default ``--output``).
    in_place : bool
        Write into the target itself (a study, which resumes from its folder) instead of a
        private folder put in place by :meth:`commit`.
    trees : tuple of str
        Folders inside owned as a whole (a study's ``cache``).
    """

    def __init__(
        self,
        target: str | Path,
        kind: str,
        flag: str = "--output",
        in_place: bool = False,
        trees: tuple[str, ...] = (),
    ) -> None:
        self.shown = Path(target)
        self.kind, self.flag, self.in_place, self.trees = kind, flag, in_place, trees
        self.target = self.shown  # the real path, once checked
        self.path: Path | None = None  # where to write
        self._lock_fd: int | None = None

    @property
    def _lock_path(self) -> Path:
        return self.target.parent / f".{self.target.name}.lock"

    def __enter__(self) -> "OutputFolder":
        self.target = check_output_path(self.shown, self.flag)
        try:
            self.target.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(
                f"{self.flag} '{self.shown}' cannot be created: {exc.strerror}"
            ) from None
        self._lock()
        try:
            self._recover()
            check_usable(self.target, self.kind, self.shown, self.flag)
            self.path = self._open_in_place() if self.in_place else self._private()
        except OSError as exc:
            self._unlock()
            raise OutputError(
                f"{self.flag} '{self.shown}' cannot be written: {exc.strerror}"
            ) from None
        except BaseException:
            self._unlock()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def _owner(self, state: str) -> dict:
        from orchestration import __version__

        pid = os.getpid()
        return {
            "kind": self.kind,
            "robocosim": __version__,
            "pid": pid,
            "started": _own_start_time(pid),
            "state": state,
        }

    def _private(self) -> Path:
        """A new private folder beside the target, with the marker of its owner (a failure to
        write it removes the folder)."""
        while True:
            path = self.target.parent / f".{self.target.name}.{os.urandom(4).hex()}"
            try:
                path.mkdir()
                break
            except FileExistsError:
                continue
        try:
            _write_claim(path, dict(self._owner("writing"), files=[], folders=[]))
        except BaseException:
            shutil.rmtree(path, ignore_errors=True)
            raise
        return path

    def _open_in_place(self) -> Path:
        """The target itself, created if missing, with its marker (the manifest so far)."""
        self.target.mkdir(exist_ok=True)
        old = read_marker(self.target) or {}
        _write_marker(self.target, dict(old, **self._owner("complete"), **self._listed()))
        return self.target

    def _listed(self) -> dict:
        return _manifest(self.target, self.trees)

    def record(self) -> None:
        """List in the marker of an in-place folder everything it now holds (called by the one
        writer that holds the lock, after its files are written)."""
        _write_marker(self.target, dict(self._owner("complete"), **self._listed()))

    # ------------------------------------------------------------------ commit
    def commit(self) -> Path:
        """Put the private folder in the target's place; the old results (the files their
        manifest lists) are removed. Raises :class:`OutputMoved` if the target got foreign
        entries meanwhile (the new results are then in the sibling folder it names)."""
        if self.in_place:
            self.record()
            return self.target
        new, self.path = self.path, None
        if new is None:
            raise RuntimeError(f"the output folder {self.target} was committed already")
        # whole against a kill, not flushed to disk: as the results it lists
        _write_marker(new, dict(self._owner("complete"), **_manifest(new, self.trees)), False)
        while True:
            self._check_again(new)
            if not os.path.lexists(self.target):
                if self._put_new(new):
                    break
                continue  # the target appeared meanwhile: check it again
            self._swap(new)
            break
        return self.target

    def _check_again(self, new: Path) -> None:
        """Something foreign at the target now: the new results go to a visible sibling."""
        try:
            check_usable(self.target, self.kind, self.shown, self.flag)
            return
        except OutputError as exc:
            why = str(exc)
        kept = _free_name(self.target, f"robocosim-{os.getpid()}")
        os.rename(new, kept)
        shown = self.shown.parent / kept.name
        raise OutputMoved(
            f"the results are complete but were kept in {shown}/, because {why.split('; ')[0]} "
            f"(it appeared while robocosim ran)",
            shown,
        )

    def _put_new(self, new: Path) -> bool:
        """Rename ``new`` to the missing target; False if the target appeared meanwhile."""
        try:
            if _rename2(new, self.target, _RENAME_NOREPLACE):
                return True
        except FileExistsError:
            return False
        try:
            os.rename(new, self.target)  # replaces an empty folder that appeared: nothing lost
        except OSError as exc:
            if exc.errno in (errno.ENOTEMPTY, errno.EEXIST):
                return False
            raise
        return True

    def _swap(self, new: Path) -> None:
        """Exchange ``new`` and the target; then remove the old results (now at ``new``)."""
        if _rename2(new, self.target, _RENAME_EXCHANGE):
            old = new
        else:  # two renames: a kill between them is repaired by the next run (_recover)
            old = self.target.with_name(f".{self.target.name}.old-{os.getpid()}")
            os.rename(self.target, old)
            os.rename(new, self.target)
        if read_marker(old) is None:  # an empty folder the user made
            with contextlib.suppress(OSError):
                old.rmdir()
            return
        remove_owned(old, self.shown)

    # ------------------------------------------------------------------ leftovers
    def _leftovers(self) -> list[tuple[Path, dict]]:
        """Hidden folders beside the target (``.<name>.*``) with robocosim's marker, written by
        processes that are no longer running."""
        prefix = f".{self.target.name}."
        found = []
        for p in sorted(self.target.parent.iterdir()):
            if not p.name.startswith(prefix) or p.is_symlink() or not p.is_dir():
                continue
            marker = read_marker(p)
            if marker is not None and _same_kind(marker["kind"], self.kind) and not _alive(marker):
                found.append((p, marker))
        return found

    def _recover(self) -> None:
        """What dead processes left beside the target: complete results put back when the target
        is missing, the rest removed; one note each."""
        for p, marker in self._leftovers():
            who = f"process {marker.get('pid')}, which is not running"
            if marker.get("state") == "complete" and not os.path.lexists(self.target):
                os.rename(p, self.target)
                _note(f"restored {self.shown}/ from {p.name}/ (left by {who})")
            elif marker.get("state") == "complete":
                remove_owned(p, self.shown)
                _note(f"removed {p.name}/, earlier results left by {who}")
            else:
                shutil.rmtree(p, ignore_errors=True)
                _note(f"removed {p.name}/, the unfinished output of {who}")

    # ------------------------------------------------------------------ release
    def release(self) -> None:
        """Remove the private folder if it was not committed, and unlock the target."""
        if self.path is not None and not self.in_place:
            shutil.rmtree(self.path, ignore_errors=True)
        self.path = None
        self._unlock()

    # ------------------------------------------------------------------ lock
    def _open_lock(self) -> int:
        """The lock file, opened without following a symbolic link; only a plain file of one
        name is taken (never a link to another file)."""
        flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
        try:
            fd = os.open(self._lock_path, flags, 0o644)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise OutputError(
                    f"lock file '{self._lock_path}' is a symbolic link; robocosim does not "
                    f"follow it: remove it"
                ) from None
            raise OutputError(
                f"{self.flag} '{self.shown}' cannot be written: {exc.strerror}"
            ) from None
        st = os.fstat(fd)
        import stat

        if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
            os.close(fd)
            raise OutputError(
                f"lock file '{self._lock_path}' is not a plain file of its own (a link to "
                f"another file?); robocosim does not use it: remove it"
            )
        return fd

    def _lock(self) -> None:
        import fcntl

        while True:
            fd = self._open_lock()
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                owner = os.read(fd, 64).decode(errors="replace").strip() or "another process"
                os.close(fd)
                if exc.errno in (errno.EAGAIN, errno.EACCES):
                    raise OutputError(
                        f"{self.flag} '{self.shown}' is being written by process {owner}; "
                        f"wait for it or choose another {self.flag}"
                    ) from None
                raise
            # the lock file may have been removed by its last holder after we opened it
            try:
                same = os.fstat(fd).st_ino == os.stat(self._lock_path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        stale = os.read(fd, 64).decode(errors="replace").strip()
        if stale:
            _note(
                f"took over {self._lock_path.name}, left by process {stale}, which is not running"
            )
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._lock_fd = fd

    def _unlock(self) -> None:
        if self._lock_fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(self._lock_path)
            os.close(self._lock_fd)
            self._lock_fd = None
