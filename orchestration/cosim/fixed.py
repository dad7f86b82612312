"""The fixed-step algorithms (see :mod:`orchestration.cosim.master` for what they compute):

* :class:`Multirate`, the general one: every instance steps at its own rate factor, any FMI type;
* :class:`SingleRate`, the fast path for the common case (every rate factor 1, every exchanged and
  recorded variable Real): the loop makes the instances' bare FMI calls itself, one fmi2GetReal per
  instance and step, inputs and rows copied from the readers' ctypes buffers. It computes exactly
  what :class:`Multirate` computes (tests/test_cosim_paths.py checks it bit for bit).

An algorithm runs on a :class:`~orchestration.cosim.session.Session` through
:func:`~orchestration.cosim.session.execute`: ``start()``, ``run()``, ``release()``,
``do_step_calls()``, ``rows()``; after each base step it calls its observers."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Sequence

from orchestration.cosim.extrapolation import ExtrapolationPlan, InputExtrapolation
from orchestration.cosim.grid import TimeGrid
from orchestration.cosim.observers import (
    BufferRecorder,
    ControlCheck,
    NonFinite,
    RowRecorder,
    StepProgress,
    as_functions,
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
        step, obs = self.do_step, as_functions(self.observers)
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

    def check_finite(self, n: str, vals, t: float) -> None:
        """Raise :class:`NonFinite` naming n's Real values in ``vals`` that are not finite, if
        any (called when their sum is not: a sum of finite values can overflow)."""
        rp = self.plan.real_pos[n]
        names = self.plan.read_names[n]
        bad = [
            names[j] for j, v in enumerate(vals) if (rp is None or j in rp) and not math.isfinite(v)
        ]
        if bad:
            raise NonFinite(n, bad, t)


def _segments(refs, views: dict, dst) -> list[tuple]:
    """The copies that gather a receiver's values ``dst`` (a memoryview of doubles) from its
    sources' reader buffers (``views``): one (destination, source) pair of memoryviews per run
    of consecutive values of one source; ``refs`` are (source, index in its reader)."""
    segs, j = [], 0
    while j < len(refs):
        s, k = refs[j]
        m = 1
        while j + m < len(refs) and refs[j + m] == (s, k + m):
            m += 1
        segs.append((dst[j : j + m], views[s][k : k + m]))
        j += m
    return segs


def _doubles(buffer) -> "memoryview[float]":
    """A ctypes array of C doubles as a memoryview of doubles."""
    return memoryview(buffer).cast("B").cast("d")


class SingleRate(FixedStep):
    """Every instance steps every base step; all Real (the fast path: the loop makes the
    instances' bare FMI calls itself (:meth:`Slave.bare`), gathers inputs and records rows by
    copying memory from the readers' buffers, and checks each instance's values after its step
    with one sum).

    Each base step runs the entries of :attr:`entries` in order: (instance, copies into its
    inputs, set call, its check; t and h of its step, step call, its check; read call, its
    check, its values), the input part None where an entry sends nothing and the step part
    None where it steps nothing: Gauss-Seidel one entry per instance in coupling order, Jacobi
    first the inputs of every instance, then every step."""

    recorder: BufferRecorder
    entries: list[tuple]
    #: the entries of the first step (without the inputs if they are not sent before it)
    first: list[tuple]
    #: the observers but the recorder (run inlines it)
    others: list

    def make_recorder(self) -> BufferRecorder:
        return BufferRecorder(self.recording, [], self.plan.decimation, self.plan.grid.steps)

    def prepare(self, raw: dict) -> None:
        s = self.session
        bare = {n: s.instances[n].bare(s.readers[n]) for n in s.instances}
        views = {n: _doubles(bare[n].values) for n in s.instances}
        both = [self._entry(n, bare[n], views) for n in self.plan.order]
        if self.plan.gauss_seidel:
            self.entries = both
            self.first = [e[:1] + (None, None, None) + e[4:] for e in both]
        else:  # every input first, from the values of the last communication point
            self.entries = [e[:4] + (None,) * 7 for e in both if e[1] is not None]
            self.entries += [(e[0], None, None, None) + e[4:] for e in both]
            self.first = self.entries[-len(both) :]
        if self.plan.initial_exchange:
            self.first = self.entries
        self.others = as_functions([o for o in self.observers if o is not self.recorder])
        col = 1  # the recorded part of each reader's buffer, in column order
        for n in s.instances:
            m = self.rec_len[n]
            self.recorder.segments.append((col, col + m, views[n][:m]))
            col += m

    def _entry(self, n: str, read, views: dict) -> tuple:
        """The entry of instance ``n`` (see the class), with ``read`` its reader's bare call."""
        inst, s = self.session.instances[n], self.session
        step = inst.bare(self.steppers[n])
        inputs: tuple = (None, None, None)
        if n in s.gathers:
            writer, refs = s.gathers[n]
            write = (
                writer.bare(inst.bare(writer.writer))
                if isinstance(writer, InputExtrapolation)
                else inst.bare(writer)
            )
            inputs = (_segments(refs, views, _doubles(write.values)), write.call, write.check)
        return (n, *inputs, step.t, step.h, step.call, step.check, read.call, read.check, views[n])

    def run(self) -> None:
        grid, rec, isfinite = self.plan.grid, self.recording, math.isfinite
        A, P, D, steps, dec = grid.a, grid.p, grid.d, grid.steps, self.plan.decimation
        flat, width, cap, off = rec.flat, rec.width, rec.cap, rec.off
        segments, others = self.recorder.segments, self.others  # the recorder inlined
        entries, r, done, t1 = self.first, self.recorder.rows, 0, A / D
        try:
            for k in range(steps):
                t = t1  # (A + k P) / D, computed at the previous step
                t1 = (A + (k + 1) * P) / D
                h = t1 - t
                for n, copies, put, put_chk, t_, h_, step, step_chk, get, get_chk, vals in entries:
                    if copies is not None:
                        for dst, src in copies:
                            dst[:] = src
                        status = put()
                        if status:
                            put_chk(status, t)
                    if step is not None:
                        t_.value = t
                        h_.value = h
                        status = step()
                        if status:
                            step_chk(status, t)
                        status = get()
                        if status:
                            get_chk(status, t1)
                        if not isfinite(sum(vals)):
                            self.check_finite(n, vals, t1)
                entries, done = self.entries, k + 1
                if done % dec == 0 or done == steps:
                    base = (r - off) * width  # Recording.put_buffers, inlined
                    flat[base] = t1
                    for a, b, view in segments:
                        flat[base + a : base + b] = view
                    r += 1
                    if r - off == cap:
                        off = rec.flush(r)
                for observe in others:
                    observe(done, t1)
        finally:
            self.done, self.recorder.rows = done, r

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
            self.check_finite(n, vals, t_end)
        self.prev[n] = self.cur[n]
        self.cur[n], self.cur_idx[n] = vals, end
        self.counts[n] += 1

    def do_step_calls(self) -> dict[str, int]:
        return dict(self.counts)
