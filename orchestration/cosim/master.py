"""The co-simulation master: fixed communication steps on an exact time grid, Jacobi or
Gauss-Seidel coupling, integer rate factors per instance (multirate). Error-controlled steps with
rollback: :mod:`orchestration.cosim.adaptive`, which shares this module's set-up and initialization.

Time. The communication step H is an exact fraction (``0.001`` is 1/1000, ``1/60`` is 1/60). The
run has exactly N = (T - t0)/H base steps, N must be an integer (otherwise a clear error, never a
silent extra step), and base point n is t0 + n H computed exactly and rounded once to a double. An
instance with rate factor k steps from base point n to n + k (n a multiple of k) with
``communicationStepSize = float(t_{n+k}) - float(t_n)``; this difference is exact (Sterbenz), so
``currentCommunicationPoint + communicationStepSize`` is the next point bit for bit and the last step
lands on T.

Coupling. A connection is transferred when the receiving instance starts a step and is held during
it. The value it gets is the newest output of the source whose time is at most

* the start of the receiver's step (Jacobi: every instance uses the values of the last
  communication point; instances are stepped as if in parallel), or
* the end of the receiver's step (Gauss-Seidel: instances are stepped in order and use the values
  their predecessors just produced).

The Gauss-Seidel order is derived from the connection graph and the declared direct feedthrough
(the graph is cut at inputs of instances whose outputs do not depend on their inputs; remaining
cycles are broken in declaration order) or given explicitly.

Initialization. All instances enter initialization mode; connected values are exchanged in the
coupling order until they no longer change (at most 10 passes), so the first step of every
instance sees consistent inputs; then all exit initialization mode.

Results are recorded at t0 and at every communication point (or every ``decimation``-th one, and
always the last), each row stamped with the time whose values it holds; an instance between its
own communication points contributes its last values (held).

Types. Connections, values and recording cover every FMI 2.0 type: each variable is read and set
with the call of its type (fmi2GetReal, fmi2GetInteger (also Enumeration), fmi2GetBoolean,
fmi2GetString) and recorded in a field of its type (float64, int32, bool, str). Extrapolation and
the non-finite check apply to Real variables. A system whose exchanged and recorded variables are
all Real runs on the Real-only path (one fmi2GetReal per instance and step, rows copied buffer to
buffer); any other type switches the run to the typed path. An unconnected input without a given
value keeps its start value (listed in the metadata as ``inputs_at_start_value``).
"""

from __future__ import annotations

import math
import time
import warnings
from fractions import Fraction
from operator import itemgetter
from typing import TYPE_CHECKING, Callable, Sequence

from orchestration.cosim.grid import parse_step, time_grid
from orchestration.cosim.plan import (
    Extrapolation,
    Scheme,
    _extrapolating,
    _extrapolation_plan,
    _selection,
    algebraic_loop_warnings,
    coupling_order,
)
from orchestration.cosim.recorder import _Recording, _types
from orchestration.cosim.result import CoSimResult, _versions
from orchestration.errors import CoSimError, FmuCallError, InputError
from orchestration.fmi.instance import FmuInstance
from orchestration.system.model import ResolvedSystem, System

if TYPE_CHECKING:
    from orchestration.cosim.control import RunControl


def _open_and_initialize(
    resolved: ResolvedSystem,
    seq: list[str],
    read_names: dict,
    orders: dict,
    rate_names: dict,
    receiver_step: dict[str, float],
    start_time: float,
    stop_time: float,
    initial_exchange: bool,
    instances: dict[str, FmuInstance],
    typed: bool = False,
):
    """Open every instance (into ``instances``, which the caller closes), build a reader per
    instance and a writer per receiver, and run initialization mode. ``typed``: the readers and
    writers handle every FMI type (lists of Python values); otherwise Real only (ctypes buffers).

    Returns ``readers`` (instance -> read()) and ``gathers`` (receiver -> (writer, [(source
    instance, index in the source's reader), ...])). A writer of extrapolated inputs also sends the
    slopes over ``receiver_step[instance]``.
    """
    infos = resolved.infos
    for n, info in infos.items():
        inst = FmuInstance(info, start_time, stop_time)
        instances[n] = inst
        inst.__enter__()
    readers = {
        n: (instances[n].typed_reader if typed else instances[n].real_reader)(read_names[n])
        for n in infos
    }
    pos = {n: {v: k for k, v in enumerate(read_names[n])} for n in infos}
    gathers = {}
    for n in infos:
        ins = [(tv, si, pos[si][sv]) for si, sv, ti, tv in resolved.connections if ti == n]
        if ins:
            ext = [
                (j, orders.get((n, tv), 0))
                for j, (tv, _, _) in enumerate(ins)
                if orders.get((n, tv), 0) > 0
            ]
            names = [tv for tv, _, _ in ins] + [
                p for tv, _, _ in ins for p in rate_names.get((n, tv), [])
            ]
            writer = (instances[n].typed_writer if typed else instances[n].real_writer)(names)
            if ext:
                writer = _extrapolating(writer, ext, receiver_step[n])
            gathers[n] = (writer, [(si, k) for _, si, k in ins])

    for n in infos:
        instances[n].enter_initialization()
    cur = {n: readers[n](start_time)[:] for n in infos}
    for _ in range(10 if initial_exchange else 0):
        changed = False
        for n in seq:
            if n in gathers:
                writer, refs = gathers[n]
                writer([cur[s][k] for s, k in refs], start_time)
            new = readers[n](start_time)[:]
            if new != cur[n]:
                changed = True
                cur[n] = new
        if not changed:
            break
    for n in infos:
        instances[n].exit_initialization()
    for writer, _ in gathers.values():
        if hasattr(writer, "reset"):
            writer.reset()
    return readers, gathers


def cosimulate(
    system: System | ResolvedSystem,
    step: "str | float | Fraction" = "0.001",
    scheme: "Scheme | str" = Scheme.GAUSS_SEIDEL,
    stop_time: float | None = None,
    start_time: float = 0.0,
    record: Sequence[str] | None = None,
    decimation: int = 1,
    order: Sequence[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    initial_exchange: bool = True,
    extrapolation: "int | Extrapolation" = 0,
    control: "RunControl | None" = None,
) -> CoSimResult:
    """Run a co-simulation of ``system`` with fixed communication steps.

    Parameters
    ----------
    system : System or ResolvedSystem
    step : str, float or Fraction
        Base communication step H, s (exact: "1/60" is 1/60).
    scheme : Scheme or "jacobi" | "gauss-seidel"
    stop_time : float, optional
        End time T, s (default: the system's, else the FMUs' default experiment).
    record : sequence of str, optional
        ``fnmatch`` patterns on ``instance.variable`` selecting the recorded outputs (default: all
        outputs of all instances).
    decimation : int
        Record every ``decimation``-th communication point (and t0 and T).
    order : sequence of str, optional
        Explicit Gauss-Seidel order of instance names.
    progress : callable, optional
        Called as ``progress(done_steps, total_steps)`` about a hundred times per run.
    extrapolation : int
        Default order of the input extrapolation of every connection (0 hold, 1 linear, 2
        quadratic); a connection's own ``extrapolation`` overrides it. Orders >= 1 need input-rate
        ports on the receiving input (variables declared as its derivatives): the master sends the
        held value and the slopes of the polynomial through the last transferred values, so the
        FMU sees the input vary inside the step at no extra doStep call.
    initial_exchange : bool
        Exchange connected values in initialization mode and before the first step (default).
        False leaves every input at its start value for the first step, as importers do that start
        connectors at zero (FMPy's ``simulate_ssp``); useful only to compare with them.
    control : RunControl, optional
        Checked after every base step: once its ``reason`` is set (a signal, a wall-clock limit),
        stepping stops and :class:`CoSimError` is raised with the rows so far and
        ``metadata["interrupted"]``. Its ``partial`` is set to a function returning those rows
        (for a watchdog, while an FMU call does not return).

    Returns
    -------
    CoSimResult
        On a failure :class:`CoSimError` is raised; its ``result`` keeps the rows recorded so far.
    """
    resolved = system if isinstance(system, ResolvedSystem) else system.resolve()
    sch = Scheme.parse(scheme)
    H = parse_step(step)
    if not isinstance(decimation, int) or decimation < 1:
        raise InputError(f"decimation {decimation!r} must be an integer >= 1")
    T = resolved.stop_time() if stop_time is None else float(stop_time)
    infos = resolved.infos
    rates = {n: i.instance.rate for n, i in infos.items()}
    N = time_grid(start_time, T, H, rates)
    seq = coupling_order(resolved, order) if sch is Scheme.GAUSS_SEIDEL else list(infos)
    orders, rate_names, warnings_ = _extrapolation_plan(resolved, extrapolation)
    for w in warnings_:
        warnings.warn(w, stacklevel=2)
    t0 = Fraction(repr(float(start_time)))

    recorded, read_names, columns = _selection(resolved, record)
    all_real, real_pos, col_types = _types(resolved, read_names, columns)
    n_rows = N // decimation + 1 + (1 if N % decimation else 0)
    rec_ = _Recording(n_rows, columns, col_types, all_real)
    data = rec_.data
    meta = {
        "system": resolved.system.to_dict(),
        "step": str(H),
        "step_s": float(H),
        "initial_exchange": initial_exchange,
        "extrapolation": {f"{ti}.{tv}": k for (ti, tv), k in orders.items()},
        # the algebraic loops too (the command line prints them before the run)
        "warnings": warnings_ + algebraic_loop_warnings(resolved, sch, order),
        "scheme": sch.value,
        "order": seq,
        "start_time_s": float(start_time),
        "stop_time_s": T,
        "base_steps": N,
        "decimation": decimation,
        "rates": rates,
        "guids": {n: i.guid for n, i in infos.items()},
        "inputs_at_start_value": list(resolved.start_inputs),
        "column_types": dict(zip(columns, col_types)),
        "versions": _versions(),
    }
    steps_done = {n: 0 for n in infos}
    row = 0
    wall = time.perf_counter()
    error: str | None = None
    loop_start = None
    instances: dict[str, FmuInstance] = {}
    if control is not None:
        control.partial = lambda: CoSimResult(rec_.partial(), dict(meta), None)
        control.unzip_dirs = lambda: [i.unzip_dir for i in list(instances.values()) if i.unzip_dir]
    ctl = control
    try:
        try:
            readers, gathers = _open_and_initialize(
                resolved,
                seq,
                read_names,
                orders,
                rate_names,
                {n: float(rates[n] * H) for n in infos},
                float(start_time),
                T,
                initial_exchange,
                instances,
                typed=not all_real,
            )
            steppers = {n: instances[n].stepper() for n in infos}
            rec_len = {n: len(recorded[n]) for n in infos}
            raw = {n: readers[n](float(start_time)) for n in infos}  # each reader's buffer
            cur = {n: raw[n][:] for n in infos}
            cur_idx = {n: 0 for n in infos}  # base index of the time of cur[n]
            prev = {n: cur[n] for n in infos}  # the values before (always at most the current time)

            # t_k = t0 + k H = (A + k P) / D exactly; int / int is correctly rounded in Python
            D = t0.denominator * H.denominator
            A = t0.numerator * H.denominator
            P = H.numerator * t0.denominator

            def record_row(k: int, r: int) -> None:
                vals = [(A + k * P) / D]
                for n in infos:
                    src = cur[n] if cur_idx[n] <= k else prev[n]
                    vals.extend(src[: rec_len[n]])
                rec_.put(r, vals)

            record_row(0, row)
            row += 1
            loop_start = time.perf_counter()
            every = max(1, N // 100)
            gs = sch is Scheme.GAUSS_SEIDEL

            def non_finite(n: str, vals, t: float) -> _NonFinite:
                return _NonFinite(
                    n,
                    [
                        read_names[n][j]
                        for j, v in enumerate(vals)
                        if (real_pos[n] is None or j in real_pos[n]) and not math.isfinite(v)
                    ],
                    t,
                )

            if all_real and all(r == 1 for r in rates.values()):
                # single rate: every instance steps every base step; a plan per instance in order
                index = {n: i for i, n in enumerate(seq)}
                vals_now = [cur[n] for n in seq]

                def picker(refs):
                    """f(vals_now) -> the connected values (one C itemgetter if one source)."""
                    flat = [(index[s_], j) for s_, j in refs]
                    sources_ = {s_ for s_, _ in flat}
                    if len(sources_) == 1 and len(flat) > 1:
                        s0 = flat[0][0]
                        get = itemgetter(*[j for _, j in flat])
                        return lambda vn: get(vn[s0])
                    return lambda vn: [vn[s_][j] for s_, j in flat]

                plan = [
                    (
                        n,
                        index[n],
                        steppers[n],
                        readers[n],
                        gathers[n][0] if n in gathers else None,
                        picker(gathers[n][1]) if n in gathers else None,
                    )
                    for n in seq
                ]
                # a row is copied from the readers' ctypes buffers (each instance is read once
                # per base step, at its end) into the preallocated array, buffer to buffer
                flat = memoryview(data).cast("B").cast("d")
                width = len(columns)
                rec = []
                col = 1
                for n in infos:
                    rec.append(
                        (
                            col,
                            col + rec_len[n],
                            memoryview(raw[n]).cast("B").cast("d")[: rec_len[n]],
                        )
                    )
                    col += rec_len[n]
                done = 0  # complete base steps
                isfinite = math.isfinite
                cap = rec_.cap  # rows in the buffer; when streaming, it goes to disk when full
                off = 0  # rows before the buffer (on disk)
                t1 = A / D  # t_0
                try:
                    for k in range(N):
                        t = t1  # (A + k P) / D, computed at the previous step
                        t1 = (A + (k + 1) * P) / D
                        h = t1 - t
                        if gs:
                            for n, i, step, read, writer, pick in plan:
                                if writer is not None and (k or initial_exchange):
                                    writer(pick(vals_now), t)
                                step(t, h)
                                vals = read(t1)[:]
                                if not isfinite(sum(vals)):
                                    raise non_finite(n, vals, t1)
                                vals_now[i] = vals
                        else:
                            for n, i, step, read, writer, pick in plan:
                                if writer is not None and (k or initial_exchange):
                                    writer(pick(vals_now), t)
                            for n, i, step, read, writer, pick in plan:
                                step(t, h)
                                vals = read(t1)[:]
                                if not isfinite(sum(vals)):
                                    raise non_finite(n, vals, t1)
                                vals_now[i] = vals
                        if (k + 1) % decimation == 0 or k + 1 == N:
                            base = (row - off) * width
                            flat[base] = t1
                            for a, b, view in rec:
                                flat[base + a : base + b] = view
                            row += 1
                            if row - off == cap:
                                off = rec_.flush(row)
                        if progress is not None and (k + 1) % every == 0:
                            progress(k + 1, N)
                        done = k + 1
                        if ctl is not None and ctl.reason is not None:
                            raise _Stopped(ctl.reason, t1)
                finally:
                    for n, i, *_ in plan:
                        steps_done[n] = done
                        cur[n] = vals_now[i]
            else:

                def feed(n: str, limit: int, t: float) -> None:
                    """Set n's connected inputs from the newest source values of time <= limit."""
                    writer, refs = gathers[n]
                    writer([(cur[s] if cur_idx[s] <= limit else prev[s])[j] for s, j in refs], t)

                def advance(n: str, k: int, t_k: float) -> None:
                    end = k + rates[n]
                    t_end = (A + end * P) / D
                    steppers[n](t_k, t_end - t_k)
                    vals = readers[n](t_end)[:]
                    rp = real_pos[n]
                    if not math.isfinite(sum(vals) if rp is None else sum([vals[j] for j in rp])):
                        raise non_finite(n, vals, t_end)
                    prev[n] = cur[n]
                    cur[n], cur_idx[n] = vals, end
                    steps_done[n] += 1

                due_lists: dict[tuple, list[str]] = {}
                for k in range(N):
                    key = tuple(k % rates[n] == 0 for n in seq)
                    due = due_lists.get(key)
                    if due is None:
                        due = due_lists[key] = [n for n in seq if k % rates[n] == 0]
                    t_k = (A + k * P) / D
                    if gs:
                        for n in due:
                            if n in gathers and (k or initial_exchange):
                                feed(n, k + rates[n], t_k)
                            advance(n, k, t_k)
                    else:
                        for n in due:
                            if n in gathers and (k or initial_exchange):
                                feed(n, k, t_k)
                        for n in due:
                            advance(n, k, t_k)
                    if (k + 1) % decimation == 0 or k + 1 == N:
                        record_row(k + 1, row)
                        row += 1
                    if progress is not None and (k + 1) % every == 0:
                        progress(k + 1, N)
                    if ctl is not None and ctl.reason is not None:
                        raise _Stopped(ctl.reason, (A + (k + 1) * P) / D)
        except _Stopped as exc:
            error = f"{exc.reason} at t = {exc.time!r} s"
            meta["interrupted"] = {
                "reason": exc.reason,
                "time_s": exc.time,
                "signal": control.signum,
            }
        except FmuCallError as exc:
            log = "\n".join(exc.log[-20:])
            error = f"{exc}" + (f"\nFMU log of '{exc.instance}':\n{log}" if log else "")
        except _NonFinite as exc:
            log = "\n".join(instances[exc.instance].log[-20:]) if exc.instance in instances else ""
            error = (
                f"instance '{exc.instance}': non-finite output {', '.join(exc.names)} after "
                f"fmi2DoStep to t = {exc.time!r} s" + (f"\nFMU log:\n{log}" if log else "")
            )
    finally:
        for inst in instances.values():
            inst.close()
    end = time.perf_counter()
    loop_wall = end - loop_start if loop_start is not None else 0.0
    wall = end - wall
    meta.update(
        {
            "wall_time_s": wall,
            "stepping_wall_time_s": loop_wall,
            "do_step_calls": steps_done,
            "rows": row,
            "real_time_factor": (T - float(start_time)) / wall if wall > 0 and not error else None,
            "error": error,
        }
    )
    signals = rec_.signals(row)
    meta["recording"] = "streamed to disk" if rec_.stream else "in memory"
    result = CoSimResult(signals, meta, error)
    if error:
        raise CoSimError(error, result)
    return result


class _Stopped(Exception):
    def __init__(self, reason: str, t: float) -> None:
        super().__init__(reason)
        self.reason, self.time = reason, t


class _NonFinite(Exception):
    def __init__(self, instance: str, names: list[str], t: float) -> None:
        self.instance, self.names, self.time = instance, names, t
