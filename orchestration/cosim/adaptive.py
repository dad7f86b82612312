"""Adaptive communication steps: step doubling (Richardson) with rollback through FMU states.

Each trial from an accepted point t with step H:

1. every instance saves its state (fmi2GetFMUstate);
2. one coupled step t -> t + H (Jacobi or Gauss-Seidel, inputs held);
3. every instance restores the saved state (fmi2SetFMUstate);
4. two coupled steps t -> t + H/2 -> t + H;
5. the error of the two-step solution is estimated from the difference of the two solutions in the
   error signals at t + H (Richardson with the global order p = 1 of held inputs: the difference
   itself), scaled per signal by ``atol + rtol * max(|y_H|, |y_H/2|)``, and the maximum taken.

If the scaled error is at most 1 the two-step solution is kept (rows are recorded at t + H/2 and
t + H) and the saved states freed; otherwise every instance is restored to t and the trial repeated
with a smaller H. The next H comes from the standard controller
``H * min(max_factor, max(min_factor, safety * err**(-1/2)))`` (the local error of a held input
grows as H^2), without growth right after a rejection, and is clipped to [min_step, max_step].

FMI rules kept: every instance must declare canGetAndSetFMUstate and
canHandleVariableCommunicationStepSize (otherwise a clear error before anything runs); every trial
step is taken with noSetFMUStatePriorToCurrentPoint = fmi2False, since the master may still roll it
back; saved states are freed once the step is accepted (and at the end). An fmi2Discard from a
step is answered by restoring and retrying with H/4, down to the minimum step, and then a clear stop;
an instance that reports itself terminated after a Discard (fmi2GetBooleanStatus(fmi2Terminated),
which is what a pythonfmu ``do_step`` returning False does) is not retried: the run stops with its
logged reason. A non-finite output is treated like a Discard (rejected, retried smaller).

Time is exact: H is an integer multiple of the minimum step (an exact fraction), points are exact
fractions, rounded once to doubles; the last step lands on the stop time bit for bit (it is
shortened, or merged with a remainder shorter than the minimum step). Only hold (extrapolation
order 0) and rate factor 1 are supported here.

Structure: :func:`cosimulate_adaptive` is a façade that checks the settings
(:class:`AdaptivePlan`), opens the same :class:`~orchestration.cosim.session.Session` as the
fixed-step master and runs the :class:`StepDoubling` algorithm on it, whose observers (recorder,
progress, run control) are called after every accepted step.
"""

from __future__ import annotations

import fnmatch
import logging
import math
from dataclasses import dataclass
from fractions import Fraction
from typing import TYPE_CHECKING, Any, Callable, Sequence

from orchestration.cosim.grid import interval, parse_step
from orchestration.cosim.observers import ControlCheck, FractionProgress, observers
from orchestration.cosim.plan import (
    Scheme,
    algebraic_loop_warnings,
    check_order,
    coupling_order,
    selection,
)
from orchestration.cosim.recorder import check_string_lengths, rows_to_signals, value_types
from orchestration.cosim.result import (
    AdaptiveStats,
    CoSimResult,
    RunMetadata,
    column_units,
    versions,
)
from orchestration.cosim.session import RunStop, Session, execute
from orchestration.errors import CoSimError, InputError
from orchestration.system.model import ResolvedSystem, System

if TYPE_CHECKING:
    from orchestration.cosim.control import RunControl

__all__ = ["cosimulate_adaptive", "check_adaptive", "StepDoubling"]

log = logging.getLogger("robocosim.adaptive")


def _positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} {value!r} is not a number") from None
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"{name} {value!r} must be finite and > 0")
    return v


def _check_capabilities(resolved: ResolvedSystem) -> None:
    for n, info in resolved.infos.items():
        missing = [
            flag
            for flag, ok in (
                ("canGetAndSetFMUstate", info.can_get_set_state),
                ("canHandleVariableCommunicationStepSize", info.can_variable_step),
            )
            if not ok
        ]
        if missing:
            raise InputError(
                f"--adaptive needs rollback and variable steps: instance '{n}' "
                f"({info.instance.fmu}) does not declare {' and '.join(missing)}"
            )
        if info.instance.rate != 1:
            raise InputError(
                f"--adaptive steps every instance together: instance '{n}' has rate "
                f"factor {info.instance.rate}, use 1"
            )
    for (ti, tv), k in resolved.extrapolation.items():
        if k:
            raise InputError(
                f"--adaptive holds inputs over a step: connection to '{ti}.{tv}' asks "
                f"for extrapolation order {k}"
            )


def _default_error_signals(resolved: ResolvedSystem) -> list[tuple[str, str]]:
    """Every connected Real output."""
    out: list[tuple[str, str]] = []
    for si, sv, _, _ in resolved.connections:
        if (si, sv) not in out and resolved.infos[si].variables[sv].type == "Real":
            out.append((si, sv))
    if not out:
        raise InputError(
            "--adaptive needs error signals: the system has no Real "
            "connections; name Real outputs with error_signals"
        )
    return out


def _matching_real_outputs(resolved: ResolvedSystem, pattern: str) -> list[tuple[str, str]]:
    hits = [
        (n, o)
        for n, info in resolved.infos.items()
        for o in info.outputs()
        if fnmatch.fnmatchcase(f"{n}.{o}", pattern)
    ]
    if not hits:
        raise InputError(f"error signal '{pattern}' matches no output of the system")
    real = [h for h in hits if resolved.infos[h[0]].variables[h[1]].type == "Real"]
    if not real:
        n, o = hits[0]
        raise InputError(
            f"error signal '{pattern}': '{n}.{o}' is "
            f"{resolved.infos[n].variables[o].type}; the step's error is "
            f"estimated on Real outputs only"
        )
    return real


def _error_signals(
    resolved: ResolvedSystem, patterns: Sequence[str] | None
) -> list[tuple[str, str]]:
    """The (instance, output) pairs whose error controls the step."""
    pats = list(patterns) if patterns else list(resolved.system.error_signals)
    if not pats:
        return _default_error_signals(resolved)
    out: list[tuple[str, str]] = []
    for p in pats:
        out += [h for h in _matching_real_outputs(resolved, p) if h not in out]
    return out


@dataclass
class AdaptivePlan:
    """The checked settings of an adaptive run and what it reads and records."""

    gauss_seidel: bool
    order: list[str]
    start: Fraction
    stop: Fraction
    stop_time: float
    min_step: Fraction
    max_step: Fraction
    units: int  # the first step, in minimum steps
    units_max: int
    rtol: float
    atol: float
    safety: float
    min_factor: float
    max_factor: float
    error_refs: list[tuple[str, str]]
    recorded: dict[str, list[str]]
    read_names: dict[str, list[str]]
    real_pos: dict[str, list[int] | None]
    all_real: bool
    columns: list[str]
    col_types: list[str]


#: rtol, atol, safety, min_factor, max_factor
_Controller = tuple[float, float, float, float, float]


def _controller(rtol, atol, safety, min_factor, max_factor) -> _Controller:
    """(rtol, atol, safety, min_factor, max_factor), checked; the tolerances as floats."""
    rtol = _positive("rtol", rtol)
    atol = _positive("atol", atol)
    for name, v in (("safety", safety), ("min_factor", min_factor), ("max_factor", max_factor)):
        _positive(name, v)
    if not (safety <= 1 and min_factor < 1 < max_factor):
        raise InputError(
            f"step controller: need safety <= 1 and min_factor < 1 < max_factor "
            f"(got {safety}, {min_factor}, {max_factor})"
        )
    return rtol, atol, safety, min_factor, max_factor


def _units(hmin: Fraction, hmax: Fraction, initial_step) -> tuple[int, int]:
    units_max = max(1, math.floor(hmax / hmin))
    if initial_step is None:
        return 1, units_max
    return min(units_max, max(1, round(parse_step(initial_step) / hmin))), units_max


def _reads(
    resolved: ResolvedSystem, record, err_refs
) -> tuple[
    dict[str, list[str]],
    dict[str, list[str]],
    dict[str, list[int] | None],
    bool,
    list[str],
    list[str],
]:
    """recorded, read_names (the error signals added), real_pos, all_real, columns, col_types."""
    recorded, read_names, columns = selection(resolved, record)
    for n, o in err_refs:
        if o not in read_names[n]:
            read_names[n].append(o)
    all_real, real_pos, col_types = value_types(resolved, read_names, columns)
    return recorded, read_names, real_pos, all_real, columns, col_types


def cosimulate_adaptive(
    system: System | ResolvedSystem,
    rtol: float = 1e-3,
    atol: float = 1e-4,
    min_step: "str | float | Fraction" = "1e-5",
    max_step: "str | float | Fraction" = "0.01",
    initial_step: "str | float | Fraction | None" = None,
    scheme: "Scheme | str" = Scheme.GAUSS_SEIDEL,
    stop_time: float | None = None,
    start_time: float | None = None,
    record: Sequence[str] | None = None,
    error_signals: Sequence[str] | None = None,
    order: Sequence[str] | None = None,
    safety: float = 0.9,
    min_factor: float = 0.2,
    max_factor: float = 2.0,
    progress: Callable[[int, int], None] | None = None,
    control: "RunControl | None" = None,
) -> CoSimResult:
    """Co-simulate ``system`` with error-controlled communication steps (see the module docstring).

    Parameters
    ----------
    system : System or ResolvedSystem
    rtol, atol : float
        Relative (1) and absolute (in the signals' units) tolerance of the local error estimate;
        both > 0.
    min_step, max_step : str, float or Fraction
        Bounds of the step H, s; H is a multiple of ``min_step``.
    initial_step : optional
        First H tried, s (default ``min_step``; it doubles per accepted step while the error allows).
    scheme, stop_time, start_time, record, order, progress, control
        As for :func:`orchestration.cosim.master.cosimulate` (progress in per mille of the run).
    error_signals : sequence of str, optional
        ``instance.variable`` patterns of the outputs whose error is controlled (default: the
        system's ``error_signals``, else every connected output).
    safety, min_factor, max_factor : float
        Step-size controller: safety factor and the limits of the change of H per step.

    Returns
    -------
    CoSimResult
        Rows at every accepted communication point (half steps included). ``metadata["adaptive"]``
        holds the tolerances, the counts (trials, accepted, rejected, rollbacks), the smallest and
        largest accepted H, and a log of every trial (t, H, error estimate, accepted, reason).
        On a failure :class:`CoSimError` is raised; its ``result`` keeps the accepted rows.
    """
    resolved = system if isinstance(system, ResolvedSystem) else system.resolve()
    sch = Scheme.parse(scheme)
    controller = _controller(rtol, atol, safety, min_factor, max_factor)
    selected = (record, error_signals, order)
    steps, times = (min_step, max_step, initial_step), (start_time, stop_time)
    plan = _plan(resolved, sch, steps, times, selected, controller)
    if progress is _check_only:
        raise _Checked
    return _run(resolved, plan, sch, order, progress, control)


def _check_only(done: int, total: int) -> None:
    """The ``progress`` of :func:`check_adaptive`: plan and check the run, do not start it."""


class _Checked(Exception):
    """Raised by :func:`cosimulate_adaptive` given :func:`_check_only`: the run checked."""


def check_adaptive(system: System | ResolvedSystem, **options) -> None:
    """Raise the InputError that :func:`cosimulate_adaptive` with ``options`` would raise before
    its first step (steps, tolerances, error signals, capabilities), running nothing."""
    try:
        cosimulate_adaptive(system, **options, progress=_check_only)
    except _Checked:
        pass


def _run(resolved, plan: AdaptivePlan, sch, order, progress, control) -> CoSimResult:
    """Open a session, run :class:`StepDoubling`; the result or CoSimError."""
    meta = _metadata(resolved, plan, sch, order)
    if control is not None and control.check_output is not None:  # at least one row a max step
        fewest = math.ceil((plan.stop - plan.start) / plan.max_step) + 1
        control.check_output(fewest, len(plan.columns))
    session = Session(
        resolved, plan.read_names, float(plan.start), plan.stop_time, not plan.all_real
    )
    assert meta.adaptive is not None, "_metadata() sets the adaptive stats"
    algorithm = StepDoubling(plan, session, meta.adaptive, progress, control)
    if control is not None:  # the accepted rows so far and the FMU folders, for a watchdog
        control.partial = lambda: CoSimResult(
            algorithm.signals(list(algorithm.recorded)),
            dict(meta.to_dict(), rows=len(algorithm.recorded)),
            None,
            meta,
        )
        control.unzip_dirs = session.unzip_dirs
    error = execute(session, meta, algorithm)
    algorithm.summarize()
    result = CoSimResult(algorithm.signals(algorithm.recorded), meta.to_dict(), error, meta)
    if error:
        raise CoSimError(error, result)
    return result


def _plan(resolved, sch, steps: tuple, times: tuple, selected: tuple, controller: _Controller):
    """The checked grid, order and selection of an adaptive run: ``steps`` (min_step,
    max_step, initial_step), ``times`` (start_time, stop_time), ``selected`` (record,
    error_signals, order), ``controller`` (rtol, atol, safety, min_factor, max_factor)."""
    (min_step, max_step, initial_step), (start_time, stop_time) = steps, times
    record, error_signals, order = selected
    hmin, hmax = parse_step(min_step), parse_step(max_step)
    if hmin > hmax:
        raise InputError(f"minimum step {min_step} s is larger than the maximum step {max_step} s")
    T = resolved.stop_time() if stop_time is None else float(stop_time)
    if start_time is None:
        start_time = resolved.start_time()
    t0, Tf = interval(start_time, T)
    if hmin > Tf - t0:
        raise InputError(f"minimum step {min_step} s is longer than the run ({T - start_time:g} s)")
    _check_capabilities(resolved)
    err_refs = _error_signals(resolved, error_signals)
    units, units_max = _units(hmin, hmax, initial_step)
    gs = sch is Scheme.GAUSS_SEIDEL
    seq = coupling_order(resolved, order) if gs else list(resolved.infos)
    if order and not gs:
        check_order(resolved, order)  # a wrong order is refused under Jacobi too
    settings = (*controller, err_refs, *_reads(resolved, record, err_refs))
    return AdaptivePlan(gs, seq, t0, Tf, T, hmin, hmax, units, units_max, *settings)


def _metadata(resolved, plan: AdaptivePlan, sch, order) -> RunMetadata:
    return RunMetadata(
        system=resolved.system.to_dict(),
        step="adaptive",
        scheme=sch.value,
        order=plan.order,
        start_time_s=float(plan.start),
        stop_time_s=plan.stop_time,
        guids={n: i.guid for n, i in resolved.infos.items()},
        versions=versions(),
        inputs_at_start_value=list(resolved.start_inputs),
        column_types=dict(zip(plan.columns, plan.col_types)),
        units=column_units(resolved, plan.columns),
        extrapolation={},
        warnings=algebraic_loop_warnings(resolved, sch, order),
        adaptive=AdaptiveStats(
            rtol=plan.rtol,
            atol=plan.atol,
            min_step=str(plan.min_step),
            max_step=str(plan.max_step),
            error_signals=[f"{n}.{o}" for n, o in plan.error_refs],
            safety=plan.safety,
            min_factor=plan.min_factor,
            max_factor=plan.max_factor,
        ),
    )


class StepDoubling:
    """Step doubling with rollback (the module docstring): trials from the accepted point ``t``
    until the stop time; ``stats`` (the metadata's) counts them and logs every trial."""

    #: per instance: name, step, read, and writer and refs (both None: no inputs)
    steps_plan: list[tuple[str, Any, Any, Any, Any]]

    def __init__(
        self,
        plan: AdaptivePlan,
        session: Session,
        stats: AdaptiveStats,
        progress: Callable[[int, int], None] | None = None,
        control: "RunControl | None" = None,
    ) -> None:
        self.plan, self.session, self.stats = plan, session, stats
        self.index = {n: i for i, n in enumerate(plan.order)}
        self.err_at = [(self.index[n], plan.read_names[n].index(o)) for n, o in plan.error_refs]
        self.rec = [(self.index[n], len(plan.recorded[n])) for n in plan.recorded]
        self.recorded: list[list] = []  # the accepted rows
        self.strings = [j for j, t in enumerate(plan.col_types) if t == "String"]
        self.counts = {n: 0 for n in plan.recorded}  # fmi2DoStep calls
        self.accepted_h: list[Fraction] = []
        self.saved: dict = {}  # the instances' states at t, while a trial may be rolled back
        self.t, self.units, self.no_growth = plan.start, plan.units, False
        self.observers = observers(
            self._record,
            FractionProgress(progress, plan.start, plan.stop) if progress is not None else None,
            ControlCheck(control) if control is not None else None,
        )

    # ---------------------------------------------------------------- the algorithm interface
    def start(self) -> None:
        s, t0 = self.session, float(self.plan.start)
        s.open()
        s.initialize(self.plan.order, True)
        self.steps_plan = [
            (
                n,
                s.instances[n].trial_stepper(),
                s.readers[n],
                s.gathers[n][0] if n in s.gathers else None,
                [(self.index[m], k) for m, k in s.gathers[n][1]] if n in s.gathers else None,
            )
            for n in self.plan.order
        ]
        self.vals_now = [s.readers[n](t0)[:] for n in self.plan.order]
        self.recorded.append(self.row(t0))

    def run(self) -> None:
        while self.t < self.plan.stop:
            self.trial()

    def release(self) -> None:
        """Free the states still saved (a run ended inside a trial)."""
        for n, state in self.saved.items():
            if n in self.session.instances:
                self.session.instances[n].free_state(state)
        self.saved.clear()

    def do_step_calls(self) -> dict[str, int]:
        return dict(self.counts)

    def rows(self) -> int:
        return len(self.recorded)

    def signals(self, rows: list):
        p = self.plan
        return rows_to_signals(rows, p.columns, p.col_types, p.all_real)

    def summarize(self) -> None:
        """The smallest and largest accepted step into ``stats``."""
        h = self.accepted_h
        self.stats.smallest_accepted_step_s = float(min(h)) if h else None
        self.stats.largest_accepted_step_s = float(max(h)) if h else None

    # ---------------------------------------------------------------- one trial
    def row(self, t: float) -> list:
        r = [t]
        for i, m in self.rec:
            r += self.vals_now[i][:m]
        if self.strings:
            check_string_lengths(r, self.strings, self.plan.columns, not self.recorded)
        return r

    def _step_size(self) -> Fraction:
        """This trial's H: the controller's, shortened to land on the stop time (or merged with a
        remainder shorter than the minimum step)."""
        hmin = self.plan.min_step
        H = self.units * hmin
        rest = self.plan.stop - self.t
        return rest if H >= rest or rest - H < hmin else H

    def trial(self) -> None:
        """One trial from t: a big step, rollback, two half steps; accepted or rejected."""
        t, H = self.t, self._step_size()
        half, t1 = t + H / 2, t + H
        instances = self.session.instances
        for n in self.plan.order:
            self.saved[n] = instances[n].get_state(float(t))
        start_vals = [list(v) for v in self.vals_now]
        self.stats.trials += 1
        failed = self.coupled_step(t, t1)
        y_big = None if failed else self._error_values()
        self._restore(t, start_vals)
        mid = None
        moved = failed is None  # the instances have left the state saved at t
        if failed is None:
            failed = self.coupled_step(t, half)
            if failed is None:
                mid = self.row(float(half))
                failed = self.coupled_step(half, t1)
        err, reason = self._estimate(failed, y_big, t, H)
        ok = err <= 1.0
        self._log(t, H, err, ok, reason)
        if ok:
            assert mid is not None, "an accepted step has no failure: its half step ran"
            fac = self._accept(t1, H, mid, err)
        else:
            fac = self._reject(t, H, start_vals, moved, failed, err, reason)
        self.units = min(
            self.plan.units_max, max(1, math.floor(H * Fraction(fac) / self.plan.min_step))
        )

    def coupled_step(self, ta: Fraction, tb: Fraction):
        """One macro step; None, or (instance, why) for a Discard or non-finite output."""
        fa, fb = float(ta), float(tb)
        h = fb - fa
        vals_now, gs = self.vals_now, self.plan.gauss_seidel
        if not gs:
            for n, step, read, writer, refs in self.steps_plan:
                if writer is not None:
                    writer([vals_now[i][k] for i, k in refs], fa)
        for n, step, read, writer, refs in self.steps_plan:
            if writer is not None and gs:
                writer([vals_now[i][k] for i, k in refs], fa)
            status = step(fa, h)
            self.counts[n] += 1
            if status == 2:
                return n, "discard"
            vals = read(fb)[:]
            bad = self._non_finite(n, vals)
            if bad:
                return n, f"non-finite output {', '.join(bad)}"
            vals_now[self.index[n]] = vals
        return None

    def _non_finite(self, n: str, vals) -> list[str]:
        rp = self.plan.real_pos[n]
        if math.isfinite(sum(vals) if rp is None else sum([vals[j] for j in rp])):
            return []
        names = self.plan.read_names[n]
        return [
            names[j] for j, v in enumerate(vals) if (rp is None or j in rp) and not math.isfinite(v)
        ]

    def _error_values(self) -> list[float]:
        return [self.vals_now[i][k] for i, k in self.err_at]

    def _restore(self, t: Fraction, values) -> None:
        for n in self.plan.order:
            self.session.instances[n].set_state(self.saved[n], float(t))
        self.vals_now[:] = [list(v) for v in values]
        self.stats.rollbacks += 1

    def _free_states(self) -> None:
        for n in self.plan.order:
            self.session.instances[n].free_state(self.saved.pop(n))

    def _estimate(self, failed, y_big, t: Fraction, H: Fraction) -> tuple[float, str]:
        """The scaled error of the two-step solution (inf for a failed step) and why it failed;
        a Discard of an instance that reports itself terminated ends the run."""
        p = self.plan
        if failed is None:
            y = self._error_values()
            err = max(
                abs(a - b) / (p.atol + p.rtol * max(abs(a), abs(b))) for a, b in zip(y, y_big)
            )
            return err, ""
        n, why = failed
        inst = self.session.instances[n]
        if why == "discard" and inst.terminated():
            last = inst.log[-1].strip() if inst.log else "no message"
            raise RunStop(
                f"instance '{n}': fmi2DoStep in the trial step from t = "
                f"{float(t)!r} s (H = {float(H):.6g} s) returned fmi2Discard "
                f"and reports itself terminated: {last}"
            )
        return math.inf, f"instance '{n}': {why}"

    def _log(self, t: Fraction, H: Fraction, err: float, ok: bool, reason: str) -> None:
        self.stats.log.append(
            {"t": float(t), "H": float(H), "error": err, "accepted": ok, "reason": reason}
        )
        log.debug(
            "t = %.9g s, H = %.6g s, error %.3g: %s%s",
            float(t),
            float(H),
            err,
            "accepted" if ok else "rejected",
            f" ({reason})" if reason else "",
        )

    def _accept(self, t1: Fraction, H: Fraction, mid: list, err: float) -> float:
        """Keep the two-step solution; the observers see it; returns the factor of the next H."""
        p = self.plan
        self._free_states()
        self.mid = mid
        self.accepted_h.append(H)
        self.stats.accepted += 1
        self.t = t1
        fac = p.max_factor if err == 0 else p.safety * err**-0.5
        fac = min(1.0 if self.no_growth else p.max_factor, max(p.min_factor, fac))
        self.no_growth = False
        for observe in self.observers:
            observe(self.stats.accepted, t1)
        return fac

    def _record(self, done: int, t: Fraction) -> None:
        """The recorder: the rows at t - H/2 and t."""
        self.recorded.append(self.mid)
        self.recorded.append(self.row(float(t)))

    def _reject(self, t, H, start_vals, moved: bool, failed, err: float, reason: str) -> float:
        """Roll back to t; returns the factor of the retried H (a clear stop at the minimum)."""
        p = self.plan
        self.stats.rejected += 1
        if moved:
            self._restore(t, start_vals)
        self._free_states()
        if H <= p.min_step:
            raise RunStop(
                f"step from t = {float(t)!r} s rejected at the minimum step "
                f"{float(p.min_step):g} s ({reason or f'error estimate {err:.3g}'})"
            )
        self.no_growth = True
        return 0.25 if failed else max(p.min_factor, p.safety * err**-0.5)
