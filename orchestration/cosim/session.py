"""The instances of one run, opened, connected and initialized: shared by the fixed-step and the
adaptive algorithms; and :func:`execute`, which runs an algorithm on a session and turns what
ends it early into the run's error text.

Initialization. All instances enter initialization mode; connected values are exchanged in the
coupling order until they no longer change (at most 10 passes), so the first step of every
instance sees consistent inputs; then all exit initialization mode."""

from __future__ import annotations

import time
from typing import Callable

from orchestration.cosim.extrapolation import ExtrapolationPlan, InputExtrapolation
from orchestration.cosim.observers import NonFinite, Stopped
from orchestration.cosim.result import RunMetadata, RunStats
from orchestration.cosim.slave import Slave
from orchestration.errors import FmuCallError
from orchestration.fmi.instance import open_instance
from orchestration.system.model import ResolvedSystem

#: passes of the exchange of connected values in initialization mode, at most
INIT_PASSES = 10


class Session:
    """Every instance of ``resolved``, with a reader per instance (of ``read_names[n]``) and a
    writer per receiver. ``typed``: the readers and writers handle every FMI type (lists of Python
    values); otherwise Real only (ctypes buffers). Use :meth:`open`, :meth:`initialize`, and
    :meth:`close` (always; it closes what was opened).

    ``gathers[n]`` is (writer, [(source instance, index in the source's reader), ...]); a writer
    of extrapolated inputs is an :class:`InputExtrapolation` manipulator."""

    def __init__(
        self,
        resolved: ResolvedSystem,
        read_names: dict[str, list[str]],
        start_time: float,
        stop_time: float,
        typed: bool = False,
    ) -> None:
        self.resolved, self.read_names, self.typed = resolved, read_names, typed
        self.start_time, self.stop_time = start_time, stop_time
        self.instances: dict[str, Slave] = {}
        self.readers: dict[str, Callable] = {}
        self.gathers: dict[str, tuple] = {}

    def unzip_dirs(self) -> list[str]:
        """The instances' unzip folders (for a watchdog that must remove them)."""
        return [i.unzip_dir for i in list(self.instances.values()) if i.unzip_dir]

    def open(
        self,
        extrapolation: ExtrapolationPlan | None = None,
        receiver_step: dict[str, float] | None = None,
    ) -> None:
        """Instantiate every instance, build its reader and, for a receiver, its writer (its
        inputs' extrapolation over ``receiver_step[n]`` from ``extrapolation``)."""
        for n, info in self.resolved.infos.items():
            # a model given in Python (cosim.slave.FakeModel) makes its own instance
            make = getattr(info.instance.fmu, "instantiate", None) or open_instance
            inst = make(info, self.start_time, self.stop_time)
            self.instances[n] = inst
            inst.__enter__()
        for n, inst in self.instances.items():
            read = inst.typed_reader if self.typed else inst.real_reader
            self.readers[n] = read(self.read_names[n])
        self._pos = {n: {v: k for k, v in enumerate(self.read_names[n])} for n in self.instances}
        plan = extrapolation or ExtrapolationPlan()
        for n in self.instances:
            gather = self._gather(n, plan, receiver_step or {})
            if gather is not None:
                self.gathers[n] = gather

    def _gather(self, n: str, plan: ExtrapolationPlan, receiver_step: dict[str, float]):
        ins = [
            (tv, si, self._pos[si][sv]) for si, sv, ti, tv in self.resolved.connections if ti == n
        ]
        if not ins:
            return None
        ext = [(j, plan.order(n, tv)) for j, (tv, _, _) in enumerate(ins) if plan.order(n, tv) > 0]
        names = [tv for tv, _, _ in ins] + [p for tv, _, _ in ins for p in plan.ports(n, tv)]
        inst = self.instances[n]
        writer = (inst.typed_writer if self.typed else inst.real_writer)(names)
        if ext:
            writer = InputExtrapolation(writer, ext, receiver_step[n])
        return writer, [(si, k) for _, si, k in ins]

    def initialize(self, order: list[str], exchange: bool = True) -> None:
        """Initialization mode, with the exchange of connected values in ``order`` (if
        ``exchange``); extrapolation histories are forgotten afterwards."""
        for inst in self.instances.values():
            inst.enter_initialization()
        t = self.start_time
        cur = {n: self.readers[n](t)[:] for n in self.instances}
        for _ in range(INIT_PASSES if exchange else 0):
            if not self._exchange(order, cur, t):
                break
        for inst in self.instances.values():
            inst.exit_initialization()
        for writer, _ in self.gathers.values():
            if isinstance(writer, InputExtrapolation):
                writer.reset()

    def _exchange(self, order: list[str], cur: dict, t: float) -> bool:
        """One pass of the exchange; whether any value changed."""
        changed = False
        for n in order:
            if n in self.gathers:
                writer, refs = self.gathers[n]
                writer([cur[s][k] for s, k in refs], t)
            new = self.readers[n](t)[:]
            if new != cur[n]:
                changed = True
                cur[n] = new
        return changed

    def close(self) -> None:
        for inst in self.instances.values():
            inst.close()


def error_text(exc: Exception, session: Session, meta: RunMetadata) -> str:
    """The one message of what ended the run early (``meta.interrupted`` for a stop request)."""
    if isinstance(exc, Stopped):
        meta.interrupted = {"reason": exc.reason, "time_s": exc.time, "signal": exc.signum}
        return f"{exc.reason} at t = {exc.time!r} s"
    if isinstance(exc, FmuCallError):
        log = "\n".join(exc.log[-20:])
        return f"{exc}" + (f"\nFMU log of '{exc.instance}':\n{log}" if log else "")
    if isinstance(exc, NonFinite):
        inst = session.instances.get(exc.instance)
        log = "\n".join(inst.log[-20:]) if inst is not None else ""
        return (
            f"instance '{exc.instance}': non-finite output {', '.join(exc.names)} after "
            f"fmi2DoStep to t = {exc.time!r} s" + (f"\nFMU log:\n{log}" if log else "")
        )
    return str(exc)


class RunStop(Exception):
    """The run cannot go on (the message says why)."""


def execute(session: Session, meta: RunMetadata, algorithm) -> str | None:
    """Run ``algorithm`` on ``session``: ``algorithm.start()`` (open, initialize, first row),
    ``algorithm.run()`` (the stepping), ``algorithm.release()`` (always, before the instances are
    closed), then ``meta.stats`` from ``algorithm.do_step_calls()`` and ``algorithm.rows()``.
    Returns the error text of what ended the run early, None if it reached the stop time."""
    wall = time.perf_counter()
    loop_start: float | None = None
    loop_end = 0.0
    error: str | None = None
    try:
        try:
            algorithm.start()
            loop_start = time.perf_counter()
            algorithm.run()
        except (Stopped, FmuCallError, NonFinite, RunStop) as exc:
            error = error_text(exc, session, meta)
        finally:
            # the stepping ends with the loop: freeing the instances and their folders is not
            # stepping (the whole run's wall time has it)
            loop_end = time.perf_counter()
            algorithm.release()
    finally:
        meta.compiled = {n: inst.compiled for n, inst in session.instances.items()}
        session.close()
    end = time.perf_counter()
    wall = end - wall
    span = meta.stop_time_s - meta.start_time_s
    meta.stats = RunStats(
        wall_time_s=wall,
        stepping_wall_time_s=loop_end - loop_start if loop_start is not None else 0.0,
        do_step_calls=algorithm.do_step_calls(),
        rows=algorithm.rows(),
        real_time_factor=span / wall if wall > 0 and not error else None,
        error=error,
    )
    return error
