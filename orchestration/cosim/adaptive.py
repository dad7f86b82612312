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
"""

from __future__ import annotations

import fnmatch
import logging
import math
import time
from fractions import Fraction
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from orchestration.cosim.master import _open_and_initialize
from orchestration.cosim.plan import Scheme, _selection, coupling_order
from orchestration.cosim.result import CoSimResult, _versions
from orchestration.errors import CoSimError, FmuCallError
from orchestration.fmi.instance import FmuInstance

if TYPE_CHECKING:
    from orchestration.cosim.control import RunControl
from orchestration.cosim.grid import parse_step
from orchestration.cosim.plan import algebraic_loop_warnings
from orchestration.cosim.recorder import _structured, _types
from orchestration.errors import InputError
from orchestration.system.model import ResolvedSystem, System

__all__ = ["cosimulate_adaptive"]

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


def _error_signals(
    resolved: ResolvedSystem, patterns: Sequence[str] | None
) -> list[tuple[str, str]]:
    pats = list(patterns) if patterns else list(resolved.system.error_signals)
    if not pats:
        out = []
        for si, sv, _, _ in resolved.connections:
            if (si, sv) not in out and resolved.infos[si].variables[sv].type == "Real":
                out.append((si, sv))
        if not out:
            raise InputError(
                "--adaptive needs error signals: the system has no Real "
                "connections; name Real outputs with error_signals"
            )
        return out
    out = []
    for p in pats:
        hits = [
            (n, o)
            for n, info in resolved.infos.items()
            for o in info.outputs()
            if fnmatch.fnmatchcase(f"{n}.{o}", p)
        ]
        if not hits:
            raise InputError(f"error signal '{p}' matches no output of the system")
        real = [h for h in hits if resolved.infos[h[0]].variables[h[1]].type == "Real"]
        if not real:
            n, o = hits[0]
            raise InputError(
                f"error signal '{p}': '{n}.{o}' is "
                f"{resolved.infos[n].variables[o].type}; the step's error is "
                f"estimated on Real outputs only"
            )
        out += [h for h in real if h not in out]
    return out


def cosimulate_adaptive(
    system: System | ResolvedSystem,
    rtol: float = 1e-3,
    atol: float = 1e-4,
    min_step: "str | float | Fraction" = "1e-5",
    max_step: "str | float | Fraction" = "0.01",
    initial_step: "str | float | Fraction | None" = None,
    scheme: "Scheme | str" = Scheme.GAUSS_SEIDEL,
    stop_time: float | None = None,
    start_time: float = 0.0,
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
        both > 0 (defaults 1e-3 and 1e-4).
    min_step, max_step : str, float or Fraction
        Bounds of the step H, s (defaults 1e-5 and 0.01); H is a multiple of ``min_step``.
    initial_step : optional
        First H tried, s (default: ``min_step``; it doubles on each accepted step while the error
        allows).
    scheme : Scheme or "jacobi" | "gauss-seidel"
    stop_time, start_time : float
        As for :func:`orchestration.cosim.master.cosimulate`.
    record : sequence of str, optional
        ``fnmatch`` patterns of recorded outputs (default all).
    error_signals : sequence of str, optional
        ``instance.variable`` patterns of the outputs whose error is controlled (default: the
        system's ``error_signals``, else every connected output).
    safety, min_factor, max_factor : float
        Step-size controller: safety factor (default 0.9) and the limits of the change of H from
        one step to the next (defaults 0.2 and 2).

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
    rtol = _positive("rtol", rtol)
    atol = _positive("atol", atol)
    for name, v in (("safety", safety), ("min_factor", min_factor), ("max_factor", max_factor)):
        _positive(name, v)
    if not (safety <= 1 and min_factor < 1 < max_factor):
        raise InputError(
            f"step controller: need safety <= 1 and min_factor < 1 < max_factor "
            f"(got {safety}, {min_factor}, {max_factor})"
        )
    hmin, hmax = parse_step(min_step), parse_step(max_step)
    if hmin > hmax:
        raise InputError(f"minimum step {min_step} s is larger than the maximum step {max_step} s")
    T = resolved.stop_time() if stop_time is None else float(stop_time)
    t0 = Fraction(repr(float(start_time)))
    Tf = Fraction(repr(T)) if math.isfinite(T) else None
    if Tf is None or Tf <= t0:
        raise InputError(
            f"stop time {stop_time!r} s must be finite and after the start time {start_time!r} s"
        )
    if hmin > Tf - t0:
        raise InputError(f"minimum step {min_step} s is longer than the run ({T - start_time:g} s)")
    _check_capabilities(resolved)
    err_refs = _error_signals(resolved, error_signals)
    units_max = max(1, math.floor(hmax / hmin))
    units = (
        1
        if initial_step is None
        else min(units_max, max(1, round(parse_step(initial_step) / hmin)))
    )

    infos = resolved.infos
    seq = coupling_order(resolved, order) if sch is Scheme.GAUSS_SEIDEL else list(infos)
    recorded, read_names, columns = _selection(resolved, record)
    for n, o in err_refs:
        if o not in read_names[n]:
            read_names[n].append(o)
    all_real, real_pos, col_types = _types(resolved, read_names, columns)
    index = {n: i for i, n in enumerate(seq)}
    err_at = [(index[n], read_names[n].index(o)) for n, o in err_refs]
    rec = [(index[n], len(recorded[n])) for n in infos]
    meta = {
        "system": resolved.system.to_dict(),
        "step": "adaptive",
        "scheme": sch.value,
        "order": seq,
        "start_time_s": float(start_time),
        "stop_time_s": T,
        "guids": {n: i.guid for n, i in infos.items()},
        "versions": _versions(),
        "inputs_at_start_value": list(resolved.start_inputs),
        "column_types": dict(zip(columns, col_types)),
        "extrapolation": {},
        "warnings": algebraic_loop_warnings(resolved, sch, order),
    }
    trials: list[dict] = []
    counts = {"trials": 0, "accepted": 0, "rejected": 0, "rollbacks": 0}
    rows: list[list[float]] = []
    if control is not None:  # the accepted rows so far and the FMU folders, for a watchdog
        control.partial = lambda: CoSimResult(
            _signals(list(rows), columns, col_types, all_real), dict(meta, rows=len(rows)), None
        )
        control.unzip_dirs = lambda: [i.unzip_dir for i in list(instances.values()) if i.unzip_dir]
    steps_done = {n: 0 for n in infos}
    accepted_h: list[Fraction] = []
    error: str | None = None
    instances: dict[str, FmuInstance] = {}
    wall = time.perf_counter()
    loop_start = None
    saved: dict = {}
    try:
        try:
            readers, gathers = _open_and_initialize(
                resolved,
                seq,
                read_names,
                {},
                {},
                {},
                float(t0),
                T,
                True,
                instances,
                typed=not all_real,
            )
            plan = [
                (
                    n,
                    instances[n].trial_stepper(),
                    readers[n],
                    gathers[n][0] if n in gathers else None,
                    [(index[s], k) for s, k in gathers[n][1]] if n in gathers else None,
                )
                for n in seq
            ]
            vals_now = [readers[n](float(t0))[:] for n in seq]

            def row(t: float) -> list[float]:
                r = [t]
                for i, m in rec:
                    r += vals_now[i][:m]
                return r

            def coupled_step(ta: Fraction, tb: Fraction):
                """One macro step; None, or (instance, why) for a Discard or non-finite output."""
                fa, fb = float(ta), float(tb)
                h = fb - fa
                if sch is Scheme.JACOBI:
                    for n, step, read, writer, refs in plan:
                        if writer is not None:
                            writer([vals_now[i][k] for i, k in refs], fa)
                for n, step, read, writer, refs in plan:
                    if writer is not None and sch is Scheme.GAUSS_SEIDEL:
                        writer([vals_now[i][k] for i, k in refs], fa)
                    status = step(fa, h)
                    steps_done[n] += 1
                    if status == 2:
                        return n, "discard"
                    vals = read(fb)[:]
                    rp = real_pos[n]
                    if not math.isfinite(sum(vals) if rp is None else sum([vals[j] for j in rp])):
                        bad = [
                            read_names[n][j]
                            for j, v in enumerate(vals)
                            if (rp is None or j in rp) and not math.isfinite(v)
                        ]
                        return n, f"non-finite output {', '.join(bad)}"
                    vals_now[index[n]] = vals
                return None

            def restore(t: Fraction, values) -> None:
                for n in seq:
                    instances[n].set_state(saved[n], float(t))
                vals_now[:] = [list(v) for v in values]
                counts["rollbacks"] += 1

            rows.append(row(float(t0)))
            loop_start = time.perf_counter()
            t = t0
            no_growth = False
            total = Tf - t0
            while t < Tf:
                H = units * hmin
                rest = Tf - t
                if H >= rest or rest - H < hmin:
                    H = rest
                half, t1 = t + H / 2, t + H
                for n in seq:
                    saved[n] = instances[n].get_state(float(t))
                start_vals = [list(v) for v in vals_now]
                counts["trials"] += 1
                failed = coupled_step(t, t1)
                y_big = None if failed else [vals_now[i][k] for i, k in err_at]
                restore(t, start_vals)
                mid = None
                moved = failed is None  # the instances have left the state saved at t
                if failed is None:
                    failed = coupled_step(t, half)
                    if failed is None:
                        mid = row(float(half))
                        failed = coupled_step(half, t1)
                if failed is None:
                    y = [vals_now[i][k] for i, k in err_at]
                    err = max(
                        abs(a - b) / (atol + rtol * max(abs(a), abs(b))) for a, b in zip(y, y_big)
                    )
                    reason = ""
                else:
                    n, why = failed
                    if why == "discard" and instances[n].terminated():
                        last = instances[n].log[-1].strip() if instances[n].log else "no message"
                        raise _Stop(
                            f"instance '{n}': fmi2DoStep in the trial step from t = "
                            f"{float(t)!r} s (H = {float(H):.6g} s) returned fmi2Discard "
                            f"and reports itself terminated: {last}"
                        )
                    err, reason = math.inf, f"instance '{n}': {why}"
                ok = err <= 1.0
                trials.append(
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
                if ok:
                    for n in seq:
                        instances[n].free_state(saved.pop(n))
                    rows.append(mid)
                    rows.append(row(float(t1)))
                    accepted_h.append(H)
                    counts["accepted"] += 1
                    t = t1
                    fac = max_factor if err == 0 else safety * err**-0.5
                    fac = min(1.0 if no_growth else max_factor, max(min_factor, fac))
                    no_growth = False
                    if progress is not None:
                        progress(int(1000 * (t - t0) / total), 1000)
                    if control is not None and control.reason is not None:
                        meta["interrupted"] = {
                            "reason": control.reason,
                            "time_s": float(t),
                            "signal": control.signum,
                        }
                        raise _Stop(f"{control.reason} at t = {float(t)!r} s")
                else:
                    counts["rejected"] += 1
                    if moved:
                        restore(t, start_vals)
                    for n in seq:
                        instances[n].free_state(saved.pop(n))
                    if H <= hmin:
                        raise _Stop(
                            f"step from t = {float(t)!r} s rejected at the minimum step "
                            f"{float(hmin):g} s ({reason or f'error estimate {err:.3g}'})"
                        )
                    fac = 0.25 if failed else max(min_factor, safety * err**-0.5)
                    no_growth = True
                units = min(units_max, max(1, math.floor(H * Fraction(fac) / hmin)))
        except FmuCallError as exc:
            tail = "\n".join(exc.log[-20:])
            error = f"{exc}" + (f"\nFMU log of '{exc.instance}':\n{tail}" if tail else "")
        except _Stop as exc:
            error = str(exc)
    finally:
        for n, s in saved.items():
            if n in instances:
                instances[n].free_state(s)
        for inst in instances.values():
            inst.close()
    end = time.perf_counter()
    wall_total = end - wall
    meta.update(
        {
            "wall_time_s": wall_total,
            "stepping_wall_time_s": end - loop_start if loop_start is not None else 0.0,
            "do_step_calls": steps_done,
            "rows": len(rows),
            "error": error,
            "real_time_factor": (T - float(start_time)) / wall_total
            if wall_total > 0 and not error
            else None,
            "adaptive": dict(
                counts,
                rtol=rtol,
                atol=atol,
                min_step=str(hmin),
                max_step=str(hmax),
                error_signals=[f"{n}.{o}" for n, o in err_refs],
                safety=safety,
                min_factor=min_factor,
                max_factor=max_factor,
                smallest_accepted_step_s=float(min(accepted_h)) if accepted_h else None,
                largest_accepted_step_s=float(max(accepted_h)) if accepted_h else None,
                log=trials,
            ),
        }
    )
    signals = _signals(rows, columns, col_types, all_real)
    result = CoSimResult(signals, meta, error)
    if error:
        raise CoSimError(error, result)
    return result


class _Stop(Exception):
    """The adaptive run cannot go on (message says why)."""


def _signals(rows: list, columns: list[str], col_types: list[str], all_real: bool) -> np.ndarray:
    if all_real:
        data = np.array(rows, dtype=float).reshape(len(rows), len(columns))
        return np.ascontiguousarray(data).view(np.dtype([(c, "f8") for c in columns])).reshape(-1)
    return _structured(rows, columns, col_types)
