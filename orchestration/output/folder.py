"""A run's output folder, written as a whole or not at all.

:class:`RunFolder` is taken before the run starts, so an output path that cannot be written is
found before the first step:

* it locks the target (an ``fcntl`` lock on ``.<name>.lock`` beside it, holding the owner's process
  id): a second run aimed at a folder that a running process holds is refused with one line naming
  that process;
* the files go into a new hidden folder beside the target (``.<name>.<random>``), which replaces
  the target when complete (:meth:`RunFolder.commit`): the target holds exactly one run's files,
  never a mixture, and never the stale files of an earlier run;
* an existing target is replaced only if it is empty or an earlier run's folder (it has the marker
  file :data:`MARKER`); any other folder, or a file, is refused;
* if the run ends without a commit the new folder is removed and the target is left as it was.
"""

from __future__ import annotations

import errno
import json
import os
import secrets
import shutil
from pathlib import Path

from orchestration.errors import OutputError

#: the file that marks a folder as a robocosim run's output
MARKER = ".robocosim-run"


def _new_folder(target: Path) -> Path:
    """A new hidden folder beside ``target``, with the permissions the umask gives."""
    while True:
        path = target.parent / f".{target.name}.{secrets.token_hex(4)}"
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue


def _is_run_folder(path: Path) -> bool:
    """A folder written by a run: with the marker, or the files of a run before the marker."""
    return (path / MARKER).is_file() or {p.name for p in path.iterdir()} <= {
        "results.csv",
        "results.npz",
        "results.parquet",
        "metadata.json",
        "figures",
        "adaptive_steps.csv",
    }


class RunFolder:
    """Output folder ``target`` for one run (use ``with``); write into :attr:`path`, then
    :meth:`commit`."""

    def __init__(self, target: str | Path) -> None:
        self.target = Path(target)
        self.path: Path | None = None
        self._lock_fd: int | None = None
        self._lock_path = self.target.parent / f".{self.target.name}.lock"

    def __enter__(self) -> "RunFolder":
        t = self.target
        if t.exists() and not t.is_dir():
            raise OutputError(f"output '{t}' is a file, not a folder")
        if t.is_dir() and any(t.iterdir()) and not _is_run_folder(t):
            raise OutputError(
                f"output folder '{t}' holds files of something else than a robocosim "
                f"run; choose another --output"
            )
        try:
            t.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"output folder '{t}' cannot be created: {exc.strerror}") from None
        self._lock()
        try:
            self.path = _new_folder(t)
            (self.path / MARKER).write_text(json.dumps({"pid": os.getpid()}) + "\n")
        except OSError as exc:
            self._unlock()
            raise OutputError(f"output folder '{t}' cannot be written: {exc.strerror}") from None
        return self

    def commit(self) -> Path:
        """Put the new folder in the target's place (the earlier run's folder is removed)."""
        old = None
        if self.target.exists():
            old = self.target.with_name(f".{self.target.name}.old-{os.getpid()}")
            os.replace(self.target, old)
        os.replace(self.path, self.target)
        self.path = None
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return self.target

    def __exit__(self, *exc) -> None:
        self.release()

    def release(self) -> None:
        """Remove the new folder if it was not committed, and unlock the target."""
        if self.path is not None:
            shutil.rmtree(self.path, ignore_errors=True)
            self.path = None
        self._unlock()

    # ------------------------------------------------------------------ lock
    def _lock(self) -> None:
        import fcntl

        while True:
            try:
                fd = os.open(self._lock_path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise OutputError(
                    f"output folder '{self.target}' cannot be written: {exc.strerror}"
                ) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                owner = os.read(fd, 64).decode(errors="replace").strip() or "another process"
                os.close(fd)
                if exc.errno in (errno.EAGAIN, errno.EACCES):
                    raise OutputError(
                        f"output folder '{self.target}' is being written by "
                        f"process {owner}; wait for it or choose another --output"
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
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._lock_fd = fd

    def _unlock(self) -> None:
        if self._lock_fd is not None:
            try:
                os.unlink(self._lock_path)
            except OSError:
                pass
            os.close(self._lock_fd)
            self._lock_fd = None
