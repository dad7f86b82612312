"""What may end a run before its stop time: a signal or a wall-clock limit.

:class:`RunControl` is a context manager. While it is active:

* SIGINT, SIGTERM and SIGHUP only set :attr:`RunControl.reason`; the master checks it after every
  communication step, stops stepping, and keeps the rows so far. A signal is never an exception
  inside an FMU (the FMUs of this project run in the same interpreter).
* ``timeout`` (seconds of wall-clock time from entering) sets the reason the same way.
* A watchdog thread sees a signal at once, also while the main thread is inside an FMU call that
  does not return (a hung FMU, where Python's signal handlers never get to run). If the run has
  not stopped ``grace`` seconds after a stop was requested, or at a second signal, the watchdog
  calls ``on_hang`` (which writes what was recorded) and ends the process with the exit status.

Exit status: 128 + the signal number (130 SIGINT, 143 SIGTERM, 129 SIGHUP), 1 for the timeout.
"""

from __future__ import annotations

import os
import select
import signal
import threading
import time
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    import numpy as np

    from orchestration.cosim.result import CoSimResult

__all__ = ["RunControl"]

SIGNALS = tuple(
    s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None
)


class RunControl:
    """Signals and a wall-clock limit for one run (use ``with``).

    Parameters
    ----------
    timeout : float, optional
        Wall-clock limit, s (default: none).
    grace : float
        How long the run may take to stop after a request before the watchdog ends it, s
        (default 5).
    on_hang : callable, optional
        Called by the watchdog (from its thread) before it ends the process; gets this object.
    """

    def __init__(
        self,
        timeout: float | None = None,
        grace: float = 5.0,
        on_hang: Callable[["RunControl"], None] | None = None,
    ) -> None:
        self.timeout, self.grace, self.on_hang = timeout, grace, on_hang
        self.reason: str | None = None  # why the run is to stop (None: go on)
        self.signum: int | None = None
        self.stopped = threading.Event()  # the run has stopped (set by __exit__)
        self.partial: Callable[[], CoSimResult | None] | None = (
            None  # set by the master: rows so far
        )
        # set by a master whose rows so far are a view in memory (cheap to take at any step):
        # the structured array of them, for writing them out while the run goes on
        self.rows: Callable[[], np.ndarray] | None = None
        self.unzip_dirs: Callable[[], list[str]] = list  # set by the master: its FMU folders
        # set by the caller: ``check_output(rows, columns)`` raises if the results of that size
        # cannot be written (called by the master before the first step)
        self.check_output: Callable[[int, int], None] | None = None
        self._old: dict = {}
        self._pipe: tuple[int, int] | None = None
        self._old_fd = -1
        self._requested_at: float | None = None

    @property
    def exit_status(self) -> int:
        return 128 + self.signum if self.signum is not None else 1

    def request(self, reason: str, signum: int | None = None) -> None:
        """Ask the run to stop (the first reason counts)."""
        if self.reason is None:
            self.reason, self.signum = reason, signum
            self._requested_at = time.monotonic()

    def _handler(self, signum, frame) -> None:
        self.request(f"interrupted by {signal.Signals(signum).name}", signum)

    def __enter__(self) -> "RunControl":
        self._start = time.monotonic()
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                self._old[s] = signal.signal(s, self._handler)
            r, w = os.pipe()
            os.set_blocking(w, False)
            self._pipe = (r, w)
            self._old_fd = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        self._watchdog = threading.Thread(
            target=self._watch, name="robocosim-watchdog", daemon=True
        )
        self._watchdog.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stopped.set()
        if self._pipe is not None:
            signal.set_wakeup_fd(self._old_fd)
            os.write(self._pipe[1], b"\0")  # wake the watchdog up to end
        self._watchdog.join(timeout=2.0)
        for s, old in self._old.items():
            signal.signal(s, old)
        if self._pipe is not None:
            for fd in self._pipe:
                os.close(fd)
            self._pipe = None

    def _watch(self) -> None:
        seen = 0  # signals the watchdog has seen
        while not self.stopped.is_set():
            data = self._wait(self._next_wait())
            if self.stopped.is_set():
                return
            for b in data:
                if b:  # a signal number (0 is __exit__'s wake-up)
                    seen += 1
                    self.request(f"interrupted by {signal.Signals(b).name}", b)
            if self._timed_out():
                self.request(f"stopped by --timeout {self.timeout:g} s")
            late = (
                self._requested_at is not None
                and time.monotonic() - self._requested_at >= self.grace
            )
            if (late or seen > 1) and not self.stopped.is_set():
                self._hard_stop()

    def _next_wait(self) -> float:
        """Seconds until the watchdog must look again (at most 0.5 s)."""
        now = time.monotonic()
        waits = [0.5]
        if self.timeout is not None and self.reason is None:
            waits.append(self._start + self.timeout - now)
        if self._requested_at is not None:
            waits.append(self._requested_at + self.grace - now)
        return max(0.0, min(waits))

    def _wait(self, wait: float) -> bytes:
        """Wait up to ``wait`` s for the wake-up pipe; the signal numbers (bytes) it brought."""
        if self._pipe is None:
            time.sleep(wait)
            return b""
        ready = select.select([self._pipe[0]], [], [], wait)[0]
        return os.read(self._pipe[0], 64) if ready else b""

    def _timed_out(self) -> bool:
        return (
            self.timeout is not None
            and self.reason is None
            and time.monotonic() - self._start >= self.timeout
        )

    def _hard_stop(self) -> None:
        """The run does not stop (an FMU call that does not return): save what there is, end."""
        try:
            if self.on_hang is not None:
                self.on_hang(self)
        finally:
            os._exit(self.exit_status)
