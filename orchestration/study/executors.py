"""Where a study's runs execute: :class:`LocalExecutor` (worker processes on this machine) and
:class:`DaskExecutor` (a Dask cluster), both with the limit of :class:`AutoTimeout` for runs
without a ``timeout``."""

from __future__ import annotations

import concurrent.futures as cf
import math
import queue
import select
import threading
import time
from collections import deque

from orchestration.errors import WorkerDied
from orchestration.study.execute import (
    Task,
    WorkerProcess,
    died_result,
    failed_result,
    timeout_reason,
)

#: without a configured timeout: the limit of a run before any run of its kind has finished (s),
#: the factor on the projected wall time, and the smallest limit (s); see :class:`AutoTimeout`
AUTO_TIMEOUT_FIRST = 3600.0
AUTO_TIMEOUT_FACTOR = 10.0
AUTO_TIMEOUT_MIN = 60.0


class AutoTimeout:
    """The per-run wall-time limit of a study without ``timeout``: AUTO_TIMEOUT_FACTOR (10) times
    the projected wall time of the run, at least AUTO_TIMEOUT_MIN (60 s); before any run of the
    same kind (co-simulation or monolithic) has finished, AUTO_TIMEOUT_FIRST (1 h).

    The projection is the longest wall time of a finished run, scaled up by the ratio of
    communication steps when the run has more of them (a coarser step is assumed to cost no
    more). Limits are evaluated while a run is going, so a run that hangs from the start is ended
    as soon as other runs have shown what a run costs.
    """

    def __init__(self, fixed: float | None = None) -> None:
        self.fixed = fixed
        self._seen: dict[str, list[tuple[float, float]]] = {}
        self._lock = threading.Lock()

    def record(self, task: Task, result: dict) -> None:
        """Learn from a finished (not failed by its process) run's own wall time."""
        if result.get("transient"):
            return
        row = result.get("row") or {}
        wall = row.get("wall_time_s") if row else (result.get("info") or {}).get("wall_time_s")
        if wall is None or not (isinstance(wall, (int, float)) and math.isfinite(wall)):
            return
        with self._lock:
            self._seen.setdefault(task.kind, []).append((task.steps(), float(wall)))

    def limit(self, task: Task) -> float:
        if self.fixed is not None:
            return self.fixed
        with self._lock:
            seen = list(self._seen.get(task.kind, ()))
        if not seen:
            return AUTO_TIMEOUT_FIRST
        n = task.steps()
        projected = max(wall * max(1.0, n / m) for m, wall in seen)
        return max(AUTO_TIMEOUT_MIN, AUTO_TIMEOUT_FACTOR * projected)


class LocalExecutor:
    """Runs tasks in ``workers`` worker processes on this machine.

    A worker that crashes or exceeds ``timeout`` (s; None: an :class:`AutoTimeout`) fails only
    its task and is replaced; one that reports stale FMU content is replaced and the task is given
    to the new one. ``submit`` returns a :class:`concurrent.futures.Future` of the task's result
    (never an exception).
    """

    def __init__(
        self, workers: int, fmus: dict[str, tuple[str, bytes]], timeout: float | None = None
    ) -> None:
        self.n, self.fmus, self.timeout = workers, fmus, timeout
        self.limits = AutoTimeout(timeout)
        self._inbox: queue.Queue = queue.Queue()
        self._closed = False
        self._all: list[WorkerProcess] = []
        self._thread = threading.Thread(target=self._loop, daemon=True, name="study-executor")
        self._thread.start()

    def submit(self, task: Task) -> cf.Future:
        fut: cf.Future = cf.Future()
        self._inbox.put((task, fut))
        return fut

    def _loop(self) -> None:
        pending: deque = deque()
        idle: list[WorkerProcess] = [self._new() for _ in range(self.n)]  # start-up in parallel
        busy: dict[WorkerProcess, tuple[Task, cf.Future]] = {}
        while True:
            self._take(pending, busy)
            if self._closed and not pending and not busy:
                break
            while pending and len(busy) < self.n:
                task, fut = pending.popleft()
                w = idle.pop() if idle else self._new()
                w.send(task, self.fmus)
                busy[w] = (task, fut)
            if busy:
                self._collect(pending, idle, busy)
                self._end_overdue(busy)
        for w in idle:
            w.close()

    def _take(self, pending: deque, busy: dict) -> None:
        """Move what was submitted into ``pending`` (waiting for it while nothing runs)."""
        try:
            while True:
                item = self._inbox.get(block=not (pending or busy), timeout=None)
                if item is None:
                    self._closed = True
                else:
                    pending.append(item)
                if self._inbox.empty():
                    break
        except queue.Empty:
            pass

    def _collect(self, pending: deque, idle: list, busy: dict) -> None:
        """Answers of the busy workers ready within 0.2 s."""
        for w in select.select(list(busy), [], [], 0.2)[0]:
            task, fut = busy.pop(w)
            try:
                kind, payload = w.receive()
            except WorkerDied as exc:
                fut.set_result(died_result(task, exc))
                continue
            if kind == "done":
                self.limits.record(task, payload)
                fut.set_result(payload)
                idle.append(w)
            elif kind == "stale":
                pending.appendleft((task, fut))  # again, in a fresh process
            else:
                fut.set_result(failed_result(task, payload.splitlines()[0], transient=True))
                idle.append(w)

    def _end_overdue(self, busy: dict) -> None:
        """Kill the workers whose run exceeds its limit; their tasks fail with "timeout"."""
        now = time.perf_counter()
        for w in list(busy):
            limit = self.limits.limit(busy[w][0])
            if now - w.task_started > limit:
                task, fut = busy.pop(w)
                w.kill()
                fut.set_result(failed_result(task, timeout_reason(limit), transient=True))

    def _new(self) -> WorkerProcess:
        w = WorkerProcess()
        self._all.append(w)
        return w

    def shutdown(self, kill: bool = False) -> None:
        """Finish (or, with ``kill``, kill the workers at once) and wait."""
        if kill:
            for w in self._all:
                w.kill()
        self._inbox.put(None)
        self._thread.join(timeout=None if not kill else 10)


class DaskExecutor:
    """Runs tasks on a Dask cluster (``scheduler`` address): the FMU bytes are scattered to every
    worker once and each task runs in a worker process of that Dask worker
    (:func:`orchestration.study.execute.run_on_dask_worker`)."""

    def __init__(
        self, scheduler: str, fmus: dict[str, tuple[str, bytes]], timeout: float | None = None
    ) -> None:
        try:
            from distributed import Client
        except ImportError:
            from orchestration.errors import UsageError

            raise UsageError(
                "--scheduler needs the optional Dask extra: pip install 'robocosim[dask]'"
            ) from None
        try:
            self.client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise OSError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
        self.timeout = timeout
        self.limits = AutoTimeout(timeout)
        self._fmus = self.client.scatter([fmus], broadcast=True)[0]
        self._keep: list = []

    def submit(self, task: Task) -> cf.Future:
        from orchestration.study.execute import run_on_dask_worker

        out: cf.Future = cf.Future()
        dfut = self.client.submit(
            run_on_dask_worker, task, self._fmus, self.limits.limit(task), pure=False
        )
        self._keep.append(dfut)

        def done(f) -> None:
            try:
                result = f.result()
                self.limits.record(task, result)
                out.set_result(result)
            except Exception as exc:  # KilledWorker, cancelled, lost connection
                out.set_result(
                    failed_result(
                        task, f"dask: {type(exc).__name__}: {exc}".splitlines()[0], transient=True
                    )
                )

        dfut.add_done_callback(done)
        return out

    def shutdown(self, kill: bool = False) -> None:
        if kill:
            self.client.cancel(self._keep)
        self.client.close()
