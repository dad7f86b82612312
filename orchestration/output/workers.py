"""Processes forked ahead of the work they will do (Linux).

A run's outputs cost matplotlib's import and warm-up, laying out the figures and formatting the
CSV. A :class:`Worker` forked before the run does what it can of that on the idle core while the
run steps, then is handed its job: a module-level function and its arguments, pickled through a
pipe; a streaming job also gets the messages the parent sends while the run goes on (the rows
recorded so far).

A worker runs at a lower priority (:data:`NICE`), so the run keeps its core. It ignores SIGINT,
SIGTERM and SIGHUP: the run answers them and still wants its outputs. It leaves when its job is
done or its pipe is closed, and so also when its parent dies. A worker gone before or during its
job (killed, crashed) is reported by :meth:`Worker.wait` as ``None``, and the caller does the job
itself; a job that raised is reported with its exception's text.
"""

from __future__ import annotations

import os
import pickle
import signal
import struct
import sys
from typing import Callable

try:
    import fcntl
except ImportError:  # not on Windows, where no worker is forked
    fcntl = None  # type: ignore[assignment]  # absent module, tested before each use

__all__ = ["Worker", "forking"]

_HEADER = struct.Struct("<Q")  # a message's length in bytes (a job is the first message)

#: a worker's niceness, added to its parent's
NICE = 10

#: the parent's ends of the pipes of its live workers: a worker forked later closes them, or a
#: worker would not see the end of its messages while a later one lives
_PARENT_ENDS: set[int] = set()


def forking() -> bool:
    """Whether workers can be forked here (Linux: fork is safe with matplotlib's Agg)."""
    return sys.platform.startswith("linux")


def _read(fd: int, n: int) -> bytes | None:
    """Exactly ``n`` bytes from ``fd``; None at end of file before them."""
    parts, got = [], 0
    while got < n:
        chunk = os.read(fd, min(n - got, 1 << 22))
        if not chunk:
            return None
        parts.append(chunk)
        got += len(chunk)
    return b"".join(parts)


def _message(fd: int) -> bytes | None:
    """The next length-prefixed message from ``fd``; None at its end."""
    header = _read(fd, _HEADER.size)
    return None if header is None else _read(fd, _HEADER.unpack(header)[0])


def _messages(fd: int):
    """The messages that follow a streaming job, until the parent's end of the pipe closes."""
    while (message := _message(fd)) is not None:
        yield message


def _serve(jobs: int, done: int, warm: Callable[[], object] | None, job) -> int:
    """The worker's life: warm up, wait for one job (or run ``job``, given at the fork), run it,
    report; its exit status."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    try:  # the run that steps meanwhile keeps its core; a waiting parent leaves its core free
        os.nice(NICE)
    except OSError:
        pass
    try:
        if warm is not None:
            warm()
    except Exception:  # noqa: BLE001 - the job itself will meet the cause again
        pass
    payload = None if job is not None else _message(jobs)
    if job is None and payload is None:  # closed without a job: not needed
        return 0
    try:
        if job is not None:
            job()
        elif payload is not None:
            fn, args, stream = pickle.loads(payload)
            if stream:
                fn(*args, _messages(jobs))
            else:
                fn(*args)
    except BaseException as exc:  # noqa: BLE001 - reported to the parent
        os.write(done, f"{type(exc).__name__}: {exc}".encode()[:4000] or b"failed")
        return 1
    os.write(done, b"ok")
    return 0


class Worker:
    """One process forked now; ``warm()`` (optional) runs in it at once.

    Give it one job with :meth:`submit`, then :meth:`wait` for it; or :meth:`close` it unused.
    A ``job`` given here is the worker's job at once: it runs on the memory forked (nothing is
    pickled, e.g. a memory-mapped result); then only :meth:`wait` for it.
    """

    def __init__(
        self, warm: Callable[[], object] | None = None, job: Callable[[], object] | None = None
    ) -> None:
        jobs_r, jobs_w = os.pipe()
        # a job's data in fewer, larger writes
        if fcntl is not None and hasattr(fcntl, "F_SETPIPE_SZ"):
            try:
                fcntl.fcntl(jobs_w, fcntl.F_SETPIPE_SZ, 1 << 20)
            except OSError:  # above the system's limit: the default size
                pass
        self._jobs: int | None = jobs_w
        self._done, done_w = os.pipe()
        for stream in (sys.stdout, sys.stderr):  # nothing buffered is written twice
            stream.flush()
        pid = os.fork()
        if pid == 0:  # the worker: never returns, never runs the parent's clean-up
            status = 1
            try:
                for fd in _PARENT_ENDS | {jobs_w, self._done}:
                    os.close(fd)
                quiet = os.open(os.devnull, os.O_WRONLY)  # nothing of a worker goes to stdout
                os.dup2(quiet, 1)
                os.close(quiet)
                status = _serve(jobs_r, done_w, warm, job)
            finally:
                os._exit(status)
        os.close(jobs_r)
        os.close(done_w)
        _PARENT_ENDS.update((jobs_w, self._done))
        self.pid: int | None = pid
        self.submitted = False
        if job is not None:
            self.submitted = True
            self._end_messages()

    def submit(self, fn: Callable[..., object], *args, stream: bool = False) -> bool:
        """Hand the worker ``fn(*args)`` (``fn`` importable by name, ``args`` picklable); False
        if the worker is gone (the caller does the job itself). With ``stream``, the job is
        ``fn(*args, messages)``: ``messages`` yields what :meth:`send` sends, until
        :meth:`wait`."""
        if self.pid is None or self.submitted:
            raise RuntimeError("a worker takes one job")
        self.submitted = True
        payload = pickle.dumps((fn, args, stream), protocol=pickle.HIGHEST_PROTOCOL)
        if not self.send(payload):
            return False
        if not stream:
            self._end_messages()
        return True

    def send(self, message: bytes) -> bool:
        """One more message to a streaming job; False if the worker is gone."""
        if self._jobs is None:
            return False
        try:
            os.write(self._jobs, _HEADER.pack(len(message)))
            view, sent = memoryview(message), 0
            while sent < len(message):
                sent += os.write(self._jobs, view[sent : sent + (1 << 22)])
        except BrokenPipeError:
            self._end_messages()
            return False
        return True

    def _end_messages(self) -> None:
        if self._jobs is not None:
            _PARENT_ENDS.discard(self._jobs)
            os.close(self._jobs)
            self._jobs = None

    def wait(self) -> str | None:
        """Wait for the job: ``""`` done, the exception's text if it raised, None if the worker
        ended without reporting (killed or crashed: the job may not be done)."""
        if self.pid is None:
            raise RuntimeError("the worker was already waited for")
        self._end_messages()
        _PARENT_ENDS.discard(self._done)
        with os.fdopen(self._done, "rb") as f:
            report = f.read().decode(errors="replace")
        os.waitpid(self.pid, 0)
        self.pid = None
        if report == "ok":
            return ""
        return report or None

    def kill(self) -> None:
        """End the worker now, from any thread, without reaping it (the process is ending)."""
        pid = self.pid
        if pid is not None:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def close(self) -> None:
        """End a worker that got no job (or whose job is not wanted any more) and reap it."""
        if self.pid is None:
            return
        self.submitted = True
        self._end_messages()
        _PARENT_ENDS.discard(self._done)
        os.close(self._done)
        try:
            os.kill(self.pid, signal.SIGKILL)  # it may still be warming up
        except ProcessLookupError:
            pass
        os.waitpid(self.pid, 0)
        self.pid = None
