"""The co-simulation master: fixed communication steps on an exact time grid, Jacobi or
Gauss-Seidel coupling, integer rate factors per instance (multirate). Error-controlled steps with
rollback: :mod:`orchestration.adaptive`, which shares this module's set-up and initialization.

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

import enum
import fnmatch
import math
import os
import platform
import shutil
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from fractions import Fraction
from operator import itemgetter
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from .fmu_instance import FmuCallError, FmuInstance
from .system import ResolvedSystem, System, SystemError_, algebraic_loop_warnings

if TYPE_CHECKING:
    from .run_control import RunControl

__all__ = ["Scheme", "Extrapolation", "CoSimResult", "CoSimError", "cosimulate", "parse_step", "coupling_order",
           "time_grid"]


class Scheme(enum.Enum):
    """Coupling scheme."""

    JACOBI = "jacobi"
    GAUSS_SEIDEL = "gauss-seidel"

    @classmethod
    def parse(cls, text: "str | Scheme") -> "Scheme":
        if isinstance(text, Scheme):
            return text
        for s in cls:
            if s.value == str(text).lower().replace("_", "-"):
                return s
        raise SystemError_(f"unknown coupling scheme '{text}' (known: jacobi, gauss-seidel)")


class Extrapolation(enum.IntEnum):
    """Order of the polynomial a receiving input follows over a communication step."""

    HOLD = 0
    LINEAR = 1
    QUADRATIC = 2


def _extrapolation_plan(resolved: ResolvedSystem, default) -> tuple[dict, dict, list[str]]:
    """Per connection target: its order, its rate ports, and warnings for feedthrough loops."""
    try:
        default = int(Extrapolation(int(default)))
    except (ValueError, TypeError):
        raise SystemError_(f"extrapolation order {default!r} must be 0, 1 or 2") from None
    orders, rate_names, warnings_ = {}, {}, []
    for (ti, tv), own in resolved.extrapolation.items():
        typ = resolved.infos[ti].variables[tv].type
        if own and typ != "Real":
            raise SystemError_(f"connection to '{ti}.{tv}' asks for extrapolation order {own}: "
                               f"extrapolation applies to Real variables only ('{ti}.{tv}' is "
                               f"{typ})")
    edges: dict[str, set[str]] = {}
    for si, _, ti, _ in resolved.connections:
        edges.setdefault(si, set()).add(ti)

    def reach(a: str) -> set[str]:
        seen, todo = set(), [a]
        while todo:
            x = todo.pop()
            for y in edges.get(x, ()):
                if y not in seen:
                    seen.add(y)
                    todo.append(y)
        return seen

    held = []
    for si, sv, ti, tv in resolved.connections:
        own = resolved.extrapolation.get((ti, tv))
        if resolved.infos[ti].variables[tv].type != "Real":
            orders[(ti, tv)] = 0   # the run's default extrapolates Real connections only
            continue
        ports = resolved.rate_ports(ti, tv)
        k = default if own is None else own
        if own is None and len(ports) < k:
            k = len(ports)   # the run's default applies as far as the input's rate ports allow
            held.append(f"{ti}.{tv}")
        orders[(ti, tv)] = k
        if k == 0:
            continue
        if len(ports) < k:
            raise SystemError_(f"input '{ti}.{tv}' has {len(ports)} input-rate port(s): "
                               f"extrapolation order {k} needs {k} (variables declared as its "
                               f"derivatives, e.g. du1 for u1 on RobotPlant)")
        rate_names[(ti, tv)] = ports[:k]
        loop = {x for x in reach(ti) if si in reach(x) or x == si}
        if si in reach(ti) and any(resolved.infos[x].feedthrough for x in loop | {ti}):
            warnings_.append(f"connection {si}.{sv} -> {ti}.{tv} is extrapolated (order {k}) in a "
                             f"loop with direct feedthrough: extrapolation can destabilise a loop "
                             f"that is stable with hold")
    if held and default:
        warnings_.append(f"extrapolation order {default} lowered to what the inputs' rate ports "
                         f"allow for {', '.join(held)}")
    return orders, rate_names, warnings_


def _extrapolating(writer, ext: list[tuple[int, int]], h: float):
    """Wrap ``writer`` so that, after the transferred values, it sends the slopes of the polynomial
    through the last transferred values (backward differences over the receiver's step h)."""
    hist: list = [None, None]   # the two previous transfers

    def write(values, t):
        y1, y2 = hist
        out = list(values)
        for j, k in ext:   # per connection, in the writer's order: slope, then curvature
            y0 = values[j]
            if y1 is None:
                d = 0.0
            elif k == 1 or y2 is None:
                d = (y0 - y1[j]) / h
            else:
                d = (3.0 * y0 - 4.0 * y1[j] + y2[j]) / (2.0 * h)
            out.append(d)
            if k == 2:
                out.append(0.0 if y2 is None else (y0 - 2.0 * y1[j] + y2[j]) / (h * h))
        hist[0], hist[1] = tuple(values), y1
        writer(out, t)

    def reset():
        """Forget the history (after the exchanges of initialization mode)."""
        hist[0] = hist[1] = None

    write.reset = reset
    return write


def _selection(resolved: ResolvedSystem, record: Sequence[str] | None):
    """Recorded outputs per instance, what to read per instance (recorded, then connection sources
    not recorded) and the result columns."""
    infos = resolved.infos
    patterns = list(record) if record else ["*"]
    recorded = {n: [o for o in info.outputs() if any(fnmatch.fnmatchcase(f"{n}.{o}", p)
                                                     for p in patterns)]
                for n, info in infos.items()}
    if record and not any(recorded.values()):
        raise SystemError_(f"--record {', '.join(record)} matches no output")
    sources = {n: [] for n in infos}
    for si, sv, _, _ in resolved.connections:
        if sv not in sources[si]:
            sources[si].append(sv)
    read_names = {n: recorded[n] + [s for s in sources[n] if s not in recorded[n]] for n in infos}
    columns = ["time"] + [f"{n}.{o}" for n in infos for o in recorded[n]]
    return recorded, read_names, columns


#: the result field's dtype of each FMI 2.0 type (a String field's width is set at the end)
FIELD_DTYPES = {"Real": "f8", "Integer": "i4", "Enumeration": "i4", "Boolean": "?", "String": "U"}


def _types(resolved: ResolvedSystem, read_names: dict, columns: list[str]):
    """(all_real, real positions per instance (None: all Real), FMI type per column)."""
    infos = resolved.infos
    real_pos = {}
    for n in infos:
        types = [infos[n].variables[v].type for v in read_names[n]]
        real_pos[n] = None if all(t == "Real" for t in types) else \
            [j for j, t in enumerate(types) if t == "Real"]
    col_types = ["Real"] + [infos[c.split(".", 1)[0]].variables[c.split(".", 1)[1]].type
                            for c in columns[1:]]
    return all(p is None for p in real_pos.values()), real_pos, col_types


def _structured(rows, columns: list[str], col_types: list[str]) -> np.ndarray:
    """A structured array with a field of each column's type from ``rows`` (an object array or a
    list of rows of Python values); a String field is as wide as its longest value."""
    data = np.array(rows, dtype=object).reshape(len(rows), len(columns))
    fields = []
    for j, (c, t) in enumerate(zip(columns, col_types)):
        dt = FIELD_DTYPES[t]
        if dt == "U":
            dt = f"U{max([1] + [len(x) for x in data[:, j]])}"
        fields.append((c, dt))
    out = np.empty(len(rows), dtype=np.dtype(fields))
    for j, c in enumerate(columns):
        out[c] = data[:, j].tolist()
    return out


def _open_and_initialize(resolved: ResolvedSystem, seq: list[str], read_names: dict,
                         orders: dict, rate_names: dict, receiver_step: dict[str, float],
                         start_time: float, stop_time: float, initial_exchange: bool,
                         instances: dict[str, FmuInstance], typed: bool = False):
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
    readers = {n: (instances[n].typed_reader if typed else instances[n].real_reader)(read_names[n])
               for n in infos}
    pos = {n: {v: k for k, v in enumerate(read_names[n])} for n in infos}
    gathers = {}
    for n in infos:
        ins = [(tv, si, pos[si][sv]) for si, sv, ti, tv in resolved.connections if ti == n]
        if ins:
            ext = [(j, orders.get((n, tv), 0)) for j, (tv, _, _) in enumerate(ins)
                   if orders.get((n, tv), 0) > 0]
            names = [tv for tv, _, _ in ins] + [p for tv, _, _ in ins
                                                for p in rate_names.get((n, tv), [])]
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


class CoSimError(RuntimeError):
    """A run that stopped early; ``result`` holds everything recorded until then."""

    def __init__(self, message: str, result: "CoSimResult") -> None:
        super().__init__(message)
        self.result = result


@dataclass
class CoSimResult:
    """Recorded signals (structured array, ``time`` first) and metadata."""

    signals: np.ndarray
    metadata: dict = field(default_factory=dict)
    error: str | None = None


def parse_step(step: "str | float | Fraction") -> Fraction:
    """An exact, positive step from ``"0.001"``, ``"1/60"``, ``1e-3``, ``1/60`` or a Fraction."""
    try:
        if isinstance(step, Fraction):
            h = step
        elif isinstance(step, str):
            h = Fraction(step.strip())
        else:
            if not math.isfinite(step):
                raise ValueError
            # a float is the double nearest to the step meant (1/60 -> 0.016666666666666666):
            # take the simplest fraction that rounds to it
            h = Fraction(step).limit_denominator(10 ** 9)
            if float(h) != step:
                h = Fraction(repr(float(step)))
    except (ValueError, ZeroDivisionError):
        raise SystemError_(f"communication step {step!r} is not a number or a fraction p/q") from None
    if h <= 0:
        raise SystemError_(f"communication step {step!r} must be > 0")
    return h


def time_grid(start: float, stop: float, step: Fraction, rates: dict[str, int]) -> int:
    """Number of base steps N = (stop - start)/step; raises if it is not an integer or a rate
    factor does not divide it."""
    if not (math.isfinite(start) and math.isfinite(stop)) or \
            Fraction(repr(float(stop))) <= Fraction(repr(float(start))):
        raise SystemError_(f"stop time {stop!r} s must be finite and after the start time {start!r} s")
    t0, T = Fraction(repr(float(start))), Fraction(repr(float(stop)))
    n = (T - t0) / step
    if n.denominator != 1:
        raise SystemError_(f"communication step {step} s does not fit the interval {start!r} .. "
                           f"{stop!r} s: (T - t0)/H = {float(n):.6g} is not an integer")
    for name, k in rates.items():
        if n.numerator % k:
            raise SystemError_(f"rate factor {k} of instance '{name}' does not divide the "
                               f"{n.numerator} base steps of {step} s")
    return n.numerator


def coupling_order(resolved: ResolvedSystem, explicit: Sequence[str] | None = None) -> list[str]:
    """The Gauss-Seidel order (see the module docstring)."""
    names = list(resolved.infos)
    if explicit:
        order = list(explicit)
        unknown = [n for n in order if n not in resolved.infos]
        if unknown:
            raise SystemError_(f"unknown instance '{unknown[0]}' in the coupling order")
        return order + [n for n in names if n not in order]
    edges: dict[str, set[str]] = {n: set() for n in names}
    indeg = {n: 0 for n in names}
    for si, _, ti, _ in resolved.connections:
        if si != ti and resolved.infos[ti].feedthrough and ti not in edges[si]:
            edges[si].add(ti)
            indeg[ti] += 1
    order: list[str] = []
    remaining = list(names)
    while remaining:
        ready = [n for n in remaining if indeg[n] == 0] or remaining[:1]   # break cycles
        n = ready[0]
        order.append(n)
        remaining.remove(n)
        for m in edges[n]:
            indeg[m] -= 1
    return order


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    import fmpy

    from . import __version__

    try:   # from the metadata: importing pythonfmu would cost more than the run of a short system
        pythonfmu = version("pythonfmu")
    except PackageNotFoundError:
        pythonfmu = "not installed"
    return {"robocosim": __version__, "fmpy": fmpy.__version__, "pythonfmu": pythonfmu,
            "python": platform.python_version(), "numpy": np.__version__}


def cosimulate(system: System | ResolvedSystem, step: "str | float | Fraction" = "0.001",
               scheme: "Scheme | str" = Scheme.GAUSS_SEIDEL, stop_time: float | None = None,
               start_time: float = 0.0, record: Sequence[str] | None = None, decimation: int = 1,
               order: Sequence[str] | None = None,
               progress: Callable[[int, int], None] | None = None,
               initial_exchange: bool = True,
               extrapolation: "int | Extrapolation" = 0,
               control: "RunControl | None" = None) -> CoSimResult:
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
        raise SystemError_(f"decimation {decimation!r} must be an integer >= 1")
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
    meta = {"system": resolved.system.to_dict(), "step": str(H), "step_s": float(H),
            "initial_exchange": initial_exchange,
            "extrapolation": {f"{ti}.{tv}": k for (ti, tv), k in orders.items()},
            # the algebraic loops too (the command line prints them before the run)
            "warnings": warnings_ + algebraic_loop_warnings(resolved, sch, order),
            "scheme": sch.value, "order": seq, "start_time_s": float(start_time),
            "stop_time_s": T, "base_steps": N, "decimation": decimation,
            "rates": rates, "guids": {n: i.guid for n, i in infos.items()},
            "inputs_at_start_value": list(resolved.start_inputs),
            "column_types": dict(zip(columns, col_types)),
            "versions": _versions()}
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
                resolved, seq, read_names, orders, rate_names,
                {n: float(rates[n] * H) for n in infos}, float(start_time), T, initial_exchange,
                instances, typed=not all_real)
            steppers = {n: instances[n].stepper() for n in infos}
            rec_len = {n: len(recorded[n]) for n in infos}
            raw = {n: readers[n](float(start_time)) for n in infos}   # each reader's buffer
            cur = {n: raw[n][:] for n in infos}
            cur_idx = {n: 0 for n in infos}   # base index of the time of cur[n]
            prev = {n: cur[n] for n in infos}  # the values before (always at most the current time)

            # t_k = t0 + k H = (A + k P) / D exactly; int / int is correctly rounded in Python
            D = t0.denominator * H.denominator
            A = t0.numerator * H.denominator
            P = H.numerator * t0.denominator

            def record_row(k: int, r: int) -> None:
                vals = [(A + k * P) / D]
                for n in infos:
                    src = cur[n] if cur_idx[n] <= k else prev[n]
                    vals.extend(src[:rec_len[n]])
                rec_.put(r, vals)

            record_row(0, row)
            row += 1
            loop_start = time.perf_counter()
            every = max(1, N // 100)
            gs = sch is Scheme.GAUSS_SEIDEL

            def non_finite(n: str, vals, t: float) -> _NonFinite:
                return _NonFinite(n, [read_names[n][j] for j, v in enumerate(vals)
                                      if (real_pos[n] is None or j in real_pos[n])
                                      and not math.isfinite(v)], t)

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

                plan = [(n, index[n], steppers[n], readers[n],
                         gathers[n][0] if n in gathers else None,
                         picker(gathers[n][1]) if n in gathers else None)
                        for n in seq]
                # a row is copied from the readers' ctypes buffers (each instance is read once
                # per base step, at its end) into the preallocated array, buffer to buffer
                flat = memoryview(data).cast("B").cast("d")
                width = len(columns)
                rec = []
                col = 1
                for n in infos:
                    rec.append((col, col + rec_len[n],
                                memoryview(raw[n]).cast("B").cast("d")[:rec_len[n]]))
                    col += rec_len[n]
                done = 0   # complete base steps
                isfinite = math.isfinite
                cap = rec_.cap   # rows in the buffer; when streaming, it goes to disk when full
                off = 0          # rows before the buffer (on disk)
                t1 = A / D   # t_0
                try:
                    for k in range(N):
                        t = t1   # (A + k P) / D, computed at the previous step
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
                                flat[base + a:base + b] = view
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
            meta["interrupted"] = {"reason": exc.reason, "time_s": exc.time,
                                   "signal": control.signum}
        except FmuCallError as exc:
            log = "\n".join(exc.log[-20:])
            error = f"{exc}" + (f"\nFMU log of '{exc.instance}':\n{log}" if log else "")
        except _NonFinite as exc:
            log = "\n".join(instances[exc.instance].log[-20:]) if exc.instance in instances else ""
            error = (f"instance '{exc.instance}': non-finite output {', '.join(exc.names)} after "
                     f"fmi2DoStep to t = {exc.time!r} s" + (f"\nFMU log:\n{log}" if log else ""))
    finally:
        for inst in instances.values():
            inst.close()
    end = time.perf_counter()
    loop_wall = end - loop_start if loop_start is not None else 0.0
    wall = end - wall
    meta.update({"wall_time_s": wall, "stepping_wall_time_s": loop_wall,
                 "do_step_calls": steps_done, "rows": row,
                 "real_time_factor": (T - float(start_time)) / wall if wall > 0 and not error
                 else None, "error": error})
    signals = rec_.signals(row)
    meta["recording"] = "streamed to disk" if rec_.stream else "in memory"
    result = CoSimResult(signals, meta, error)
    if error:
        raise CoSimError(error, result)
    return result


#: a recording larger than this is streamed to a temporary file in chunks of _CHUNK_ROWS rows;
#: its result is a read-only memory map of that file (memory stays bounded)
STREAM_BYTES = 512 * 1024 ** 2
_CHUNK_ROWS = 16384


class _Recording:
    """The recorded rows: one preallocated array, or, for a large all-Real recording, a buffer of
    ``_CHUNK_ROWS`` rows written to an unnamed temporary file whenever it is full."""

    def __init__(self, n_rows: int, columns: list[str], col_types: list[str],
                 all_real: bool) -> None:
        self.columns, self.col_types, self.all_real = columns, col_types, all_real
        width = len(columns)
        self.stream = all_real and n_rows * width * 8 > STREAM_BYTES
        check_recording_fits(n_rows, width, all_real, on_disk=self.stream)
        self.cap = _CHUNK_ROWS if self.stream else n_rows + 1   # + 1: never full in memory
        rows = _CHUNK_ROWS if self.stream else n_rows
        self.data = np.full((rows, width), np.nan) if all_real else \
            np.empty((rows, width), dtype=object)
        self.file = tempfile.TemporaryFile(prefix="robocosim_rec_") if self.stream else None
        self.off = 0   # rows already in the file

    def put(self, r: int, vals: list) -> None:
        """Row ``r`` (counted from the start of the run)."""
        self.data[r - self.off] = vals
        if r + 1 - self.off == self.cap:
            self.flush(r + 1)

    def flush(self, rows: int) -> int:
        """Write the buffer's first ``rows - off`` rows to the file; return the new offset."""
        n = rows - self.off
        self.file.write(memoryview(self.data[:n]).cast("B"))
        self.file.flush()   # on disk before the offset moves: partial() reads the file directly
        self.data[:n] = np.nan
        self.off = rows
        return rows

    def _dtype(self) -> np.dtype:
        return np.dtype([(c, "f8") for c in self.columns])

    def signals(self, rows: int) -> np.ndarray:
        if not self.stream:
            if self.all_real:
                return np.ascontiguousarray(self.data[:rows]).view(self._dtype()).reshape(-1)
            return _structured(self.data[:rows], self.columns, self.col_types)
        if rows > self.off:
            self.flush(rows)
        self.file.flush()
        if rows == 0:
            return np.empty(0, dtype=self._dtype())
        return np.memmap(self.file, dtype=self._dtype(), mode="r", shape=(rows,))

    def partial(self) -> np.ndarray:
        """The rows recorded so far (those with a time), while the run may still be going on."""
        times = self.data[:, 0]
        done = ~np.isnan(times.astype(float)) if self.all_real else \
            np.array([v is not None for v in times], dtype=bool)
        in_buffer = int(np.argmin(done)) if not done.all() else len(done)
        if not self.stream:
            return self.signals(in_buffer)
        head = np.fromfile(self.file.name if isinstance(self.file.name, str) else
                           f"/proc/self/fd/{self.file.fileno()}", dtype=self._dtype(),
                           count=self.off)
        tail = np.ascontiguousarray(self.data[:in_buffer]).view(self._dtype()).reshape(-1)
        return np.concatenate([head, tail])


#: the share of the available memory a recording may take
MEMORY_SHARE = 0.8


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux: MemAvailable), None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_recording_fits(rows: int, columns: int, all_real: bool = True,
                         on_disk: bool = False) -> None:
    """Refuse, before anything runs, a recording larger than :data:`MEMORY_SHARE` of the available
    memory (or, ``on_disk``, of the free space of the temporary folder), with one line naming its
    size and the way out."""
    per_value = 8 if all_real else 16     # a float, or a reference and a small object
    need = rows * columns * per_value
    if on_disk:
        try:
            have, where = shutil.disk_usage(tempfile.gettempdir()).free, \
                f"free space in {tempfile.gettempdir()}"
        except OSError:
            return
    else:
        have, where = available_memory(), "memory available"
    if have is not None and need > MEMORY_SHARE * have:
        raise SystemError_(f"the recording needs {_bytes(need)} ({rows} rows x {columns} columns), "
                           f"more than {MEMORY_SHARE:.0%} of the {_bytes(have)} of {where}; "
                           f"record less: --decimation K keeps every K-th row, "
                           f"--record 'instance.variable' patterns keep fewer columns")


def _bytes(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} PB"


class _Stopped(Exception):
    def __init__(self, reason: str, t: float) -> None:
        super().__init__(reason)
        self.reason, self.time = reason, t


class _NonFinite(Exception):
    def __init__(self, instance: str, names: list[str], t: float) -> None:
        self.instance, self.names, self.time = instance, names, t
