"""Observers of a run: called after every completed step with the number of steps done and the
time reached (libcosim's observers). The recorder writes rows, the progress observer calls the
user's callback, the run-control check stops the run once its reason is set.

An observer is a callable ``observer(done, t)``; the algorithms call them in the order given."""

from __future__ import annotations

from fractions import Fraction
from types import FunctionType
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    from orchestration.cosim.control import RunControl


class Stopped(Exception):
    """A run control asked the run to stop at ``time`` (s)."""

    def __init__(self, reason: str, t: float, signum: int | None) -> None:
        super().__init__(reason)
        self.reason, self.time, self.signum = reason, t, signum


class NonFinite(Exception):
    """An instance's Real output is not finite after a step to ``time`` (s)."""

    def __init__(self, instance: str, names: list[str], t: float) -> None:
        super().__init__(instance)
        self.instance, self.names, self.time = instance, names, t


class RowRecorder:
    """Records a row at every ``decimation``-th of ``steps`` base steps and at the last;
    ``write(r, k, t)`` (the algorithm's) writes row r, base point k at time t."""

    def __init__(self, write: Callable[[int, int, float], None], decimation: int, steps: int):
        self.write, self.decimation, self.steps = write, decimation, steps
        self.rows = 0

    def first(self, t: float) -> None:
        """The row at the start time."""
        self.write(self.rows, 0, t)
        self.rows += 1

    def __call__(self, done: int, t: float) -> None:
        if done % self.decimation == 0 or done == self.steps:
            self.write(self.rows, done, t)
            self.rows += 1


class BufferRecorder(RowRecorder):
    """A :class:`RowRecorder` copying each row buffer to buffer from ``segments`` (first column,
    end column, memoryview of doubles: the readers' ctypes buffers) into ``recording``
    (:class:`~orchestration.cosim.fixed.SingleRate` inlines it in its loop)."""

    def __init__(self, recording, segments: list, decimation: int, steps: int) -> None:
        super().__init__(self._write, decimation, steps)
        self.recording, self.segments = recording, segments

    def _write(self, r: int, k: int, t: float) -> None:
        self.recording.put_buffers(r, t, self.segments)


class StepProgress:
    """``progress(done, total)`` about a hundred times per run of ``total`` base steps."""

    def __init__(self, progress: Callable[[int, int], None], total: int) -> None:
        self.progress, self.total = progress, total
        self.every = max(1, total // 100)

    def __call__(self, done: int, t: float) -> None:
        if done % self.every == 0:
            self.progress(done, self.total)


class FractionProgress:
    """``progress(per_mille, 1000)`` of the span from ``start`` to ``stop`` (exact times)."""

    def __init__(self, progress: Callable[[int, int], None], start: Fraction, stop: Fraction):
        self.progress, self.start, self.total = progress, start, stop - start

    def __call__(self, done: int, t: Fraction) -> None:
        self.progress(int(1000 * (t - self.start) / self.total), 1000)


class ControlCheck:
    """Raises :class:`Stopped` once the run control's ``reason`` is set."""

    def __init__(self, control: "RunControl") -> None:
        self.control = control

    def __call__(self, done: int, t) -> None:
        if self.control.reason is not None:
            raise Stopped(self.control.reason, float(t), self.control.signum)


def observers(*candidates) -> list:
    """The observers given (None: left out), in order."""
    return [o for o in candidates if o is not None]


def as_functions(observers: list) -> list:
    """The observers as the functions a loop calls: the bound ``__call__`` of an instance of a
    class that defines one (a step cheaper to call than the instance), the others as they are."""
    return [
        o.__call__ if isinstance(getattr(type(o), "__call__", None), FunctionType) else o
        for o in observers
    ]
