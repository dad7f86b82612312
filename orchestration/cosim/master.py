"""The co-simulation master: fixed communication steps on an exact time grid, Jacobi or
Gauss-Seidel coupling, integer rate factors per instance (multirate). Error-controlled steps with
rollback: :mod:`orchestration.cosim.adaptive`.

Structure (as in libcosim): :func:`cosimulate` is a façade that validates the input, plans the run
(:class:`~orchestration.cosim.fixed.FixedStepPlan`), opens a
:class:`~orchestration.cosim.session.Session` (instances, readers, writers, initialization) and
runs an algorithm object on it (:class:`~orchestration.cosim.fixed.SingleRate`, the fast path, or
:class:`~orchestration.cosim.fixed.Multirate`), which calls its observers (recorder, progress, run
control) after every base step; extrapolation is a manipulator of the receivers' inputs
(:mod:`orchestration.cosim.extrapolation`).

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

Initialization (:class:`~orchestration.cosim.session.Session`). All instances enter
initialization mode; connected values are exchanged in the coupling order until they no longer
change (at most 10 passes), so the first step of every instance sees consistent inputs; then all
exit initialization mode.

Extrapolation. A connection's order (0 hold, 1 linear, 2 quadratic; the run's ``extrapolation``
where the connection sets none) needs as many input-rate ports on the receiving input (variables
declared as its derivatives): the master sends the held value and the slopes of the polynomial
through the last transferred values, so the FMU sees the input vary inside the step at no extra
doStep call.

Run control. A :class:`~orchestration.cosim.control.RunControl` is checked after every base step:
once its ``reason`` is set (a signal, a wall-clock limit), stepping stops and :class:`CoSimError`
is raised with the rows so far and ``metadata["interrupted"]``. Its ``partial`` is set to a
function returning those rows (for a watchdog, while an FMU call does not return).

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

import warnings
from fractions import Fraction
from typing import TYPE_CHECKING, Callable, Sequence

from orchestration.cosim.extrapolation import extrapolation_plan
from orchestration.cosim.fixed import FixedStepPlan, Multirate, SingleRate
from orchestration.cosim.grid import TimeGrid, parse_step
from orchestration.cosim.plan import (
    Extrapolation,
    Scheme,
    algebraic_loop_warnings,
    check_order,
    coupling_order,
    selection,
)
from orchestration.cosim.recorder import Recording, value_types
from orchestration.cosim.result import (
    CoSimResult,
    FixedStepInfo,
    RunMetadata,
    column_units,
    versions,
)
from orchestration.cosim.session import Session, execute
from orchestration.errors import CoSimError, InputError
from orchestration.system.model import ResolvedSystem, System

if TYPE_CHECKING:
    from orchestration.cosim.control import RunControl

__all__ = ["cosimulate"]


def cosimulate(
    system: System | ResolvedSystem,
    step: "str | float | Fraction" = "0.001",
    scheme: "Scheme | str" = Scheme.GAUSS_SEIDEL,
    stop_time: float | None = None,
    start_time: float | None = None,
    record: Sequence[str] | None = None,
    decimation: int = 1,
    order: Sequence[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    initial_exchange: bool = True,
    extrapolation: "int | Extrapolation" = 0,
    control: "RunControl | None" = None,
) -> CoSimResult:
    """Run a co-simulation of ``system`` with fixed communication steps (the module docstring).

    Parameters
    ----------
    system : System or ResolvedSystem
    step : str, float or Fraction
        Base communication step H, s (exact: "1/60" is 1/60).
    scheme : Scheme or "jacobi" | "gauss-seidel"
    stop_time, start_time : float
        End time T (default: the system's, else the FMUs' default experiment) and t0 (default:
        the system's, else 0), s.
    record : sequence of str, optional
        ``fnmatch`` patterns on ``instance.variable`` of the recorded outputs (default: all).
    decimation : int
        Record every ``decimation``-th communication point (and t0 and T).
    order : sequence of str, optional
        Explicit Gauss-Seidel order of instance names.
    progress : callable, optional
        Called as ``progress(done_steps, total_steps)`` about a hundred times per run.
    initial_exchange : bool
        Exchange connected values in initialization mode and before the first step (default);
        False leaves every input at its start value for the first step (as FMPy's
        ``simulate_ssp`` does; only to compare with such importers).
    extrapolation : int
        Default input extrapolation order of every connection (0 hold, 1 linear, 2 quadratic;
        a connection's own overrides it; see "Extrapolation" above).
    control : RunControl, optional
        Checked after every base step (see "Run control" above).

    Returns
    -------
    CoSimResult
        On a failure :class:`CoSimError` is raised; its ``result`` keeps the rows recorded so far.
    """
    resolved = system if isinstance(system, ResolvedSystem) else system.resolve()
    sch = Scheme.parse(scheme)
    plan = _plan(resolved, step, sch, stop_time, start_time, record, decimation, order)
    plan.initial_exchange = initial_exchange
    plan.extrapolation = extrapolation_plan(resolved, extrapolation)
    for w in plan.extrapolation.warnings:
        warnings.warn(w, stacklevel=2)
    return _run(resolved, plan, sch, order, progress, control)


def _run(resolved, plan: FixedStepPlan, sch, order, progress, control) -> CoSimResult:
    """Record, open a session, run the algorithm that applies; the result or CoSimError."""
    columns, col_types = _columns(resolved, plan)
    steps, dec = plan.grid.steps, plan.decimation
    n_rows = steps // dec + 1 + (1 if steps % dec else 0)
    recording = Recording(n_rows, columns, col_types, plan.all_real)
    if control is not None and control.check_output is not None:
        control.check_output(n_rows, len(columns))
    meta = _metadata(resolved, plan, sch, order, dict(zip(columns, col_types)))
    session = Session(
        resolved, plan.read_names, meta.start_time_s, meta.stop_time_s, typed=not plan.all_real
    )
    if control is not None:
        control.partial = lambda: CoSimResult(recording.partial(), meta.to_dict(), None, meta)
        control.unzip_dirs = session.unzip_dirs
        # all-Real rows in memory: a view, so cheap to take at every progress report
        control.rows = recording.partial if recording.all_real and not recording.stream else None
    algorithm = (SingleRate if plan.single_rate else Multirate)(
        plan, session, recording, progress, control
    )
    error = execute(session, meta, algorithm)
    assert meta.stats is not None, "execute() sets the run's stats"
    signals = recording.signals(meta.stats.rows)
    meta.recording = "streamed to disk" if recording.stream else "in memory"
    result = CoSimResult(signals, meta.to_dict(), error, meta)
    if error:
        raise CoSimError(error, result)
    return result


def _plan(resolved, step, sch, stop_time, start_time, record, decimation, order) -> FixedStepPlan:
    """The checked grid, order and selection of a run (extrapolation set by the caller)."""
    H = parse_step(step)
    if not isinstance(decimation, int) or decimation < 1:
        raise InputError(f"decimation {decimation!r} must be an integer >= 1")
    T = resolved.stop_time() if stop_time is None else float(stop_time)
    rates = {n: i.instance.rate for n, i in resolved.infos.items()}
    t0 = resolved.start_time() if start_time is None else float(start_time)
    grid = TimeGrid(t0, T, H, rates)
    gs = sch is Scheme.GAUSS_SEIDEL
    seq = coupling_order(resolved, order) if gs else list(resolved.infos)
    if order and not gs:
        check_order(resolved, order)  # a wrong order is refused under Jacobi too
    return FixedStepPlan(
        grid=grid,
        step=H,
        stop_time=T,
        order=seq,
        gauss_seidel=gs,
        decimation=decimation,
        rates=rates,
        record=record,
    )


def _columns(resolved: ResolvedSystem, plan: FixedStepPlan) -> tuple[list[str], list[str]]:
    """Select what is read and recorded (into ``plan``); the columns and their FMI types."""
    plan.recorded, plan.read_names, columns = selection(resolved, plan.record)
    plan.all_real, plan.real_pos, col_types = value_types(resolved, plan.read_names, columns)
    return columns, col_types


def _metadata(resolved, plan: FixedStepPlan, sch, order, column_types) -> RunMetadata:
    return RunMetadata(
        system=resolved.system.to_dict(),
        step=str(plan.step),
        scheme=sch.value,
        order=plan.order,
        start_time_s=float(plan.grid.start),
        stop_time_s=plan.stop_time,
        guids={n: i.guid for n, i in resolved.infos.items()},
        versions=versions(),
        inputs_at_start_value=list(resolved.start_inputs),
        column_types=column_types,
        units=column_units(resolved, column_types),
        extrapolation={f"{ti}.{tv}": k for (ti, tv), k in plan.extrapolation.orders.items()},
        # the algebraic loops too (the command line prints them before the run)
        warnings=plan.extrapolation.warnings + algebraic_loop_warnings(resolved, sch, order),
        fixed=FixedStepInfo(
            step_s=float(plan.step),
            initial_exchange=plan.initial_exchange,
            base_steps=plan.grid.steps,
            decimation=plan.decimation,
            rates=plan.rates,
        ),
    )
