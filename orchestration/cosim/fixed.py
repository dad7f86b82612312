"""The fixed-step algorithms (see :mod:`orchestration.cosim.master` for what they compute):

* :class:`Multirate`, the general one: every instance steps at its own rate factor, any FMI type;
* :class:`SingleRate`, the fast path for the common case (every rate factor 1, every exchanged and
  recorded variable Real): a plan per instance in coupling order, one fmi2GetReal per instance and
  step, rows copied from the readers' ctypes buffers to the recording. It computes exactly what
  :class:`Multirate` computes (tests/test_master.py checks it bit for bit).

An algorithm runs on a :class:`~orchestration.cosim.session.Session` through
:func:`~orchestration.cosim.session.execute`: ``start()``, ``run()``, ``release()``,
``do_step_calls()``, ``rows()``; after each base step it calls its observers."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from operator import itemgetter
from typing import Any, Sequence

from orchestration.cosim.extrapolation import ExtrapolationPlan
from orchestration.cosim.grid import TimeGrid
from orchestration.cosim.observers import (
    BufferRecorder,
    ControlCheck,
    NonFinite,
    RowRecorder,
    StepProgress,
    observers,
)
from orchestration.cosim.recorder import Recording
from orchestration.cosim.session import Session


@dataclass
class FixedStepPlan:
    """What a fixed-step run steps: grid, coupling order, scheme, extrapolation, what it reads
    (``recorded`` and ``read_names`` per instance, the positions of Real values in each reader's
    values, None: all Real)."""

    grid: TimeGrid
    step: Fraction
    stop_time: float
    order: list[str]
    gauss_seidel: bool
    decimation: int
    rates: dict[str, int]
    record: Sequence[str] | None = None
    initial_exchange: bool = True
    extrapolation: ExtrapolationPlan = field(default_factory=ExtrapolationPlan)
    recorded: dict[str, list[str]] = field(default_factory=dict)
    read_names: dict[str, list[str]] = field(default_factory=dict)
    real_pos: dict[str, list[int] | None] = field(default_factory=dict)
    all_real: bool = True

    @property
    def single_rate(self) -> bool:
        """Whether :class:`SingleRate` applies (all Real, every rate factor 1)."""
        return self.all_real and all(r == 1 for r in self.rates.values())


class FixedStep:
    """What both fixed-step algorithms share: start-up, the loop over base steps with the
    observers, the non-finite check."""

    def __init__(
        self,
        plan: FixedStepPlan,
        session: Session,
        recording: Recording,
        progress=None,
        control=None,
    ) -> None:
        self.plan, self.session, self.recording = plan, session, recording
        self.done = 0  # complete base steps
        self.counts = {n: 0 for n in plan.rates}  # fmi2DoStep calls per instance
        steps = plan.grid.steps
        self.recorder = self.make_recorder()
        self.observers = observers(
            self.recorder,
            StepProgress(progress, steps) if progress is not None else None,
            ControlCheck(control) if control is not None else None,
        )
        self.rec_len = {n: len(plan.recorded[n]) for n in plan.read_names}

    def start(self) -> None:
        p, s = self.plan, self.session
        s.open(p.extrapolation, {n: float(p.rates[n] * p.step) for n in p.rates})
        s.initialize(p.order, p.initial_exchange)
        self.steppers = {n: inst.stepper() for n, inst in s.instances.items()}
        self.prepare({n: s.readers[n](s.start_time) for n in s.instances})
        self.recorder.first(p.grid.time(0))

    def prepare(self, raw: dict) -> None:
        """Set up the stepping from ``raw``, each reader's buffer after initialization."""
        raise NotImplementedError

    def make_recorder(self) -> RowRecorder:
        """The observer that records the rows."""
        return RowRecorder(self.write_row, self.plan.decimation, self.plan.grid.steps)

    def write_row(self, r: int, k: int, t: float) -> None:
        raise NotImplementedError

    def run(self) -> None:
        step, obs = self.do_step, self.observers
        for k in range(self.plan.grid.steps):
            t1 = step(k)
            for observe in obs:
                observe(k + 1, t1)

    def do_step(self, k: int) -> float:
        """Base step k -> k + 1; returns t_{k+1}."""
        raise NotImplementedError

    def release(self) -> None:
        """Nothing to give back before the instances close."""

    def rows(self) -> int:
        return self.recorder.rows

    def non_finite(self, n: str, vals, t: float) -> NonFinite:
        rp = self.plan.real_pos[n]
        names = self.plan.read_names[n]
        bad = [
            names[j] for j, v in enumerate(vals) if (rp is None or j in rp) and not math.isfinite(v)
        ]
        return NonFinite(n, bad, t)


def _picker(index: dict[str, int], refs):
    """f(vals_now) -> the connected values (one C itemgetter if one source)."""
    flat = [(index[s], j) for s, j in refs]
    if len({s for s, _ in flat}) == 1 and len(flat) > 1:
        s0 = flat[0][0]
        get = itemgetter(*[j for _, j in flat])
        return lambda vn: get(vn[s0])
    return lambda vn: [vn[s][j] for s, j in flat]


class SingleRate(FixedStep):
    """Every instance steps every base step; all Real (the fast path: the loop keeps everything
    in local variables, rows are copied from the readers' buffers)."""

    recorder: BufferRecorder
    #: per instance: name, column, step, read, and writer and pick (both None: no inputs)
    steps_plan: list[tuple[str, int, Any, Any, Any, Any]]

    def make_recorder(self) -> BufferRecorder:
        return BufferRecorder(self.recording, [], self.plan.decimation, self.plan.grid.steps)

    def prepare(self, raw: dict) -> None:
        s, order = self.session, self.plan.order
        index = {n: i for i, n in enumerate(order)}
        self.vals_now = [raw[n][:] for n in order]
        self.steps_plan = [
            (
                n,
                index[n],
                self.steppers[n],
                s.readers[n],
                s.gathers[n][0] if n in s.gathers else None,
                _picker(index, s.gathers[n][1]) if n in s.gathers else None,
            )
            for n in order
        ]
        col = 1  # the recorded part of each reader's buffer, in column order
        for n in s.instances:
            m = self.rec_len[n]
            self.recorder.segments.append(
                (col, col + m, memoryview(raw[n]).cast("B").cast("d")[:m])
            )
            col += m

    def run(self) -> None:
        (self._run_gauss_seidel if self.plan.gauss_seidel else self._run_jacobi)()

    def _run_gauss_seidel(self) -> None:
        grid, plan, vals_now, obs = self.plan.grid, self.steps_plan, self.vals_now, self.observers
        A, P, D, send0, isfinite = grid.a, grid.p, grid.d, self.plan.initial_exchange, math.isfinite
        t1 = A / D
        for k in range(grid.steps):
            t = t1  # (A + k P) / D, computed at the previous step
            t1 = (A + (k + 1) * P) / D
            h = t1 - t
            for n, i, step, read, writer, pick in plan:
                if writer is not None and (k or send0):
                    writer(pick(vals_now), t)
                step(t, h)
                vals = read(t1)[:]
                if not isfinite(sum(vals)):
                    raise self.non_finite(n, vals, t1)
                vals_now[i] = vals
            self.done = k + 1
            for observe in obs:
                observe(k + 1, t1)

    def _run_jacobi(self) -> None:
        grid, plan, vals_now, obs = self.plan.grid, self.steps_plan, self.vals_now, self.observers
        A, P, D, send0, isfinite = grid.a, grid.p, grid.d, self.plan.initial_exchange, math.isfinite
        t1 = A / D
        for k in range(grid.steps):
            t = t1
            t1 = (A + (k + 1) * P) / D
            h = t1 - t
            for n, i, step, read, writer, pick in plan:
                if writer is not None and (k or send0):
                    writer(pick(vals_now), t)
            for n, i, step, read, writer, pick in plan:
                step(t, h)
                vals = read(t1)[:]
                if not isfinite(sum(vals)):
                    raise self.non_finite(n, vals, t1)
                vals_now[i] = vals
            self.done = k + 1
            for observe in obs:
                observe(k + 1, t1)

    def do_step_calls(self) -> dict[str, int]:
        """Complete base steps (each instance steps once per base step)."""
        return {n: self.done for n in self.plan.rates}


class Multirate(FixedStep):
    """Every instance steps at its rate factor; any FMI type. A receiver's inputs are the newest
    source values of time at most the start (Jacobi) or the end (Gauss-Seidel) of its step."""

    def prepare(self, raw: dict) -> None:
        self.cur = {n: raw[n][:] for n in raw}
        self.cur_idx = {n: 0 for n in raw}  # base index of the time of cur[n]
        self.prev = dict(self.cur)  # the values before (always at most the current time)
        self.due_lists: dict[tuple, list[str]] = {}

    def write_row(self, r: int, k: int, t: float) -> None:
        vals = [t]
        for n, m in self.rec_len.items():
            src = self.cur[n] if self.cur_idx[n] <= k else self.prev[n]
            vals.extend(src[:m])
        self.recording.put(r, vals)

    def _due(self, k: int) -> list[str]:
        rates, order = self.plan.rates, self.plan.order
        key = tuple(k % rates[n] == 0 for n in order)
        due = self.due_lists.get(key)
        if due is None:
            due = self.due_lists[key] = [n for n in order if k % rates[n] == 0]
        return due

    def do_step(self, k: int) -> float:
        due, t_k = self._due(k), self.plan.grid.time(k)
        send, rates, gathers = (
            k or self.plan.initial_exchange,
            self.plan.rates,
            self.session.gathers,
        )
        if self.plan.gauss_seidel:
            for n in due:
                if n in gathers and send:
                    self._feed(n, k + rates[n], t_k)
                self._advance(n, k, t_k)
        else:
            for n in due:
                if n in gathers and send:
                    self._feed(n, k, t_k)
            for n in due:
                self._advance(n, k, t_k)
        return self.plan.grid.time(k + 1)

    def _feed(self, n: str, limit: int, t: float) -> None:
        """Set n's connected inputs from the newest source values of time <= limit."""
        writer, refs = self.session.gathers[n]
        cur, prev, idx = self.cur, self.prev, self.cur_idx
        writer([(cur[s] if idx[s] <= limit else prev[s])[j] for s, j in refs], t)

    def _advance(self, n: str, k: int, t_k: float) -> None:
        end = k + self.plan.rates[n]
        t_end = self.plan.grid.time(end)
        self.steppers[n](t_k, t_end - t_k)
        vals = self.session.readers[n](t_end)[:]
        rp = self.plan.real_pos[n]
        if not math.isfinite(sum(vals) if rp is None else sum([vals[j] for j in rp])):
            raise self.non_finite(n, vals, t_end)
        self.prev[n] = self.cur[n]
        self.cur[n], self.cur_idx[n] = vals, end
        self.counts[n] += 1

    def do_step_calls(self) -> dict[str, int]:
        return dict(self.counts)
