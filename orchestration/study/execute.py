"""One study run, and the worker processes that execute runs in isolation.

Why worker processes. A Python FMU runs inside the host's interpreter (this project's FMUs load
their code under names private to its content, but an FMU with pythonfmu's own binary runs whatever
module of its name the process loaded first), and a segfault in an FMU kills the process that hosts
it. So every run executes in a worker process, a fresh interpreter
started as ``python -c "from orchestration.study.execute import worker_main; ..."`` (not forked
from a host that may already have loaded FMUs, and not re-importing the caller's ``__main__`` as
multiprocessing's spawn would), that

* receives each task with the bytes of the FMUs it needs (no shared file system assumed: the same
  task runs on a Dask worker elsewhere), writes them once into a folder of its own (created by
  ``tempfile.mkdtemp``: mode 0700, an unpredictable name, removed when the worker ends) and checks
  each copy's SHA-256 every time before it runs from it;
* remembers which content each FMU model identifier was loaded with and, asked to run another
  content under the same identifier, answers ``stale`` and exits, so its owner starts a fresh one;
* reports a crash by dying: its owner (:class:`WorkerProcess`) sees the exit signal and records the
  run as failed with it, and starts a new worker for the next run;
* dies with its owner, removing its temporary folder: on Linux the kernel sends it SIGTERM when the
  owner's thread that started it ends (``prctl(PR_SET_PDEATHSIG)``), and a watchdog thread also
  exits once the parent is gone.

Results that say something about the environment rather than the configuration (a timeout, a
worker killed or exited, an exception outside the run such as MemoryError, a damaged FMU copy)
carry ``transient = True`` and are never cached.

Protocol on the worker's stdin/stdout: 8-byte little-endian length, then a pickle. The worker moves
its own stdout to stderr first, so nothing an FMU prints can corrupt the protocol.
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import math
import os
import pickle
import re
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
import traceback
import warnings
import zipfile
from dataclasses import dataclass, field, fields
from fractions import Fraction
from pathlib import Path
from typing import IO, Any

import numpy as np

from orchestration.errors import EnvironmentFailure, StaleFmu, WorkerDied
from orchestration.study.kinds import StudyKind, load_kind

NAN = float("nan")


#: metadata of the Row fields that follow the fixed columns: their place among the CSV's columns
#: after the fixed ones, or the prefix of their flattened entries (a dict field)
_TAIL, _PREFIX = "csv_tail", "csv_prefix"


@dataclass
class Row:
    """One row of a study (``runs.csv``, ``runs.json``): the fields without metadata are the
    fixed columns, in CSV order (:data:`ROW_KEYS`); a row travels and is stored as the dict
    :meth:`as_dict` (this field order), with a study kind's own columns
    (:attr:`~orchestration.study.kinds.StudyKind.row_columns`) added. Times in s, other values in
    the units of the signals they are computed from; NaN where a value does not apply."""

    run_id: str
    scheme: str
    step: float
    step_exact: str
    extrapolation: int
    params: dict
    status: str = "failed"
    reason: str = ""
    fail_time: float | None = None
    ref_max_force_diff: float = NAN
    ref_rms_force_diff: float = NAN
    ref_max_position_diff: float = NAN
    ref_rms_position_diff: float = NAN
    observed_order: float = NAN
    coupling_defect_max: float = NAN
    coupling_energy: float = NAN
    do_step_calls: int = 0
    wall_time_s: float = NAN
    real_time_factor: float = NAN
    coupling_defects: dict = field(default_factory=dict, metadata={_PREFIX: "defect."})
    coupling_energy_residual: float = field(default=NAN, metadata={_TAIL: 0})
    ref_max_output_diff: float = field(default=NAN, metadata={_TAIL: 1})
    ref_max_diff: dict = field(default_factory=dict, metadata={_PREFIX: "ref_max_diff."})
    # the reference differences in the metrics window (after the start-up transient)
    ref_max_force_diff_window: float = field(default=NAN, metadata={_TAIL: 2})
    ref_max_position_diff_window: float = field(default=NAN, metadata={_TAIL: 3})

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


#: the fixed keys of every study row, in CSV order
ROW_KEYS = tuple(f.name for f in fields(Row) if not f.metadata)
#: the columns after the fixed ones, and the dict fields flattened into prefixed columns
_CSV_TAIL = tuple(
    f.name
    for f in sorted(
        (f for f in fields(Row) if _TAIL in f.metadata), key=lambda f: f.metadata[_TAIL]
    )
)
_CSV_PREFIXED = {f.name: f.metadata[_PREFIX] for f in fields(Row) if _PREFIX in f.metadata}


def kind_columns(layout) -> list[str]:
    """The names of a study kind's own columns (``layout``: its ``row_columns``)."""
    return [name for _, names in layout for name in names]


def csv_columns(rows: list[dict], layout=()) -> list[str]:
    """The columns of ``runs.csv``: the fixed ones (``params`` expanded into ``param.<name>``),
    with a study kind's own columns after the column its ``layout`` places them (its
    ``row_columns``: ``(after, names)`` pairs), the tail, then ``defect.<connection>`` and
    ``ref_max_diff.<signal>`` of every row."""
    after = {anchor: list(names) for anchor, names in layout}
    cols = []
    for k in ROW_KEYS + _CSV_TAIL:
        if k == "params":
            cols += sorted({f"param.{p}" for r in rows for p in r["params"]})
        else:
            cols.append(k)
        cols += [c for c in after.get(k, ()) if any(c in r for r in rows)]
    for name, prefix in _CSV_PREFIXED.items():
        cols += sorted({f"{prefix}{c}" for r in rows for c in r.get(name, {})})
    return cols


def flat_row(row: dict) -> dict:
    """``row`` with its dict fields flattened into the prefixed columns of :func:`csv_columns`."""
    nested = {"params": "param.", **_CSV_PREFIXED}
    d = {k: v for k, v in row.items() if k not in nested}
    for name, prefix in nested.items():
        d.update({f"{prefix}{k}": v for k, v in row.get(name, {}).items()})
    return d


#: the fields of a task that make its run id (with the engine version), by task kind
_DESCRIPTION = {
    "cosim": (
        "kind",
        "system",
        "params",
        "step",
        "scheme",
        "extrapolation",
        "stop_time",
        "start_time",
        "metrics",
        "verdict",
        "reference_id",
        "plot_rows",
    ),
    "monolithic": (
        "kind",
        "system",
        "params",
        "stop_time",
        "reference_interval",
        "reference_rtol",
        "metrics",
        "plot_rows",
        "sources",
    ),
}


@dataclass
class Task:
    """One run of a study, sent to a worker process (pickled).

    ``kind`` is "cosim" (one co-simulation) or "monolithic" (the study kind's reference
    solution). ``system``: {"paper": built by the study kind (the key keeps the run ids of
    existing caches), "preset", "fmus": instance -> sha256, "names": sha256 -> file name} or
    {"paper": False, "dict": the system file's content, ...}. ``study_kind``: the dotted path of
    the kind (:mod:`orchestration.study.kinds`). ``metrics``, ``verdict``: the fields of
    MetricSpec and VerdictSpec. ``reference``: the compared signals of the reference run;
    ``want_compare``: return this run's compared signals. Only the fields of
    :meth:`description` make the run id.
    """

    kind: str
    system: dict
    params: dict
    stop_time: float
    metrics: dict
    plot_rows: int
    run_id: str = ""
    study_kind: str | None = None
    step: str = ""
    scheme: str = ""
    extrapolation: int = 0
    start_time: float = 0.0
    verdict: dict = field(default_factory=dict)
    reference_id: str | None = None
    reference: dict | None = None
    want_compare: bool = False
    reference_interval: float = 0.0
    reference_rtol: float = 0.0
    sources: dict = field(default_factory=dict)

    def description(self) -> dict:
        """What makes the run id (and is stored with a cached result)."""
        return {k: getattr(self, k) for k in _DESCRIPTION[self.kind]}

    def steps(self) -> float:
        """Its communication steps (1 for a reference run)."""
        if self.kind != "cosim":
            return 1.0
        return (self.stop_time - self.start_time) / float(Fraction(self.step))


_HEADER = struct.Struct("<Q")


_WORKER_CODE = "from orchestration.study.execute import worker_main; worker_main({parent})"


def fmu_sha256(data: bytes) -> str:
    """SHA-256 (hex) of an FMU file's bytes."""
    return hashlib.sha256(data).hexdigest()


def _model_identifier(path: Path) -> str:
    with zipfile.ZipFile(path) as z:
        xml = z.read("modelDescription.xml").decode("utf-8", "replace")
    m = re.search(r'<CoSimulation[^>]*modelIdentifier="([^"]+)"', xml)
    return m.group(1) if m else path.stem


_ROOT: list[Path] = []  # this process's private folder of FMU copies


_PATHS: dict[str, Path] = {}  # sha -> materialized file, this process


_BYTES: dict[str, bytes] = {}  # sha -> the FMU bytes received, to rewrite a damaged copy


_LOADED: dict[str, str] = {}  # model identifier -> sha, this process


def _private_root() -> Path:
    """The folder of this process's FMU copies: made by mkdtemp (mode 0700, a random name), so
    nobody else can plant or swap a file there, and removed at exit."""
    if not _ROOT or not _ROOT[0].is_dir():
        root = Path(tempfile.mkdtemp(prefix="robocosim-study-fmus-"))
        atexit.register(shutil.rmtree, root, True)
        _ROOT[:] = [root]
    return _ROOT[0]


def _file_sha256(path: Path) -> str | None:
    try:
        with open(path, "rb") as f:
            return hashlib.file_digest(f, "sha256").hexdigest()
    except OSError:
        return None


def _materialize(
    fmus: dict[str, tuple[str, bytes]] | None, needed: dict[str, str]
) -> dict[str, Path]:
    """Write the FMUs a task needs (sha -> file name) into this process's private folder, or
    reuse a copy written before once its SHA-256 is checked again (a copy that no longer matches
    is written anew from the bytes received)."""
    out = {}
    for sha, name in needed.items():
        if fmus and sha in fmus and sha not in _BYTES:
            data = fmus[sha][1]
            if fmu_sha256(data) != sha:
                raise EnvironmentFailure(
                    f"FMU {name}: received bytes do not match sha256 {sha[:12]}"
                )
            _BYTES[sha] = data
        path = _PATHS.get(sha)
        if path is not None and _file_sha256(path) == sha:
            out[sha] = path
            continue
        if sha not in _BYTES:
            raise EnvironmentFailure(
                f"FMU {name} (sha256 {sha[:12]}) was not sent to this worker"
                + (" and its copy here is damaged" if path else "")
            )
        path = _private_root() / sha[:32] / name
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_bytes(_BYTES[sha])
        os.replace(tmp, path)
        if _file_sha256(path) != sha:
            raise EnvironmentFailure(
                f"FMU {name}: the copy written in {path.parent} does not match sha256 {sha[:12]}"
            )
        _PATHS[sha] = path
        out[sha] = path
    return out


def _check_fresh(paths: dict[str, Path]) -> None:
    for sha, path in paths.items():
        ident = _model_identifier(path)
        other = _LOADED.get(ident)
        if other is not None and other != sha:
            raise StaleFmu(
                f"FMU model '{ident}' was loaded in this process with other content "
                f"(sha256 {other[:12]}, now {sha[:12]})"
            )


def _mark_loaded(paths: dict[str, Path]) -> None:
    for sha, path in paths.items():
        _LOADED[_model_identifier(path)] = sha


def _decimate(signals: np.ndarray, names: list[str] | None, rows: int) -> dict[str, np.ndarray]:
    if len(signals) == 0:
        return {}
    stride = max(1, math.ceil(len(signals) / rows))
    idx = np.arange(0, len(signals), stride)
    if idx[-1] != len(signals) - 1:
        idx = np.append(idx, len(signals) - 1)
    recorded = signals.dtype.names or ()
    cols = ["time"] + [n for n in (names if names is not None else recorded[1:]) if n in recorded]
    return {c: np.ascontiguousarray(signals[c][idx]) for c in cols}


def _base_row(task: Task) -> dict:
    """A failed row of ``task``, with NaN in the study kind's own columns while its metrics
    apply."""
    step = Fraction(task.step)
    row = Row(
        run_id=task.run_id,
        scheme=task.scheme,
        step=float(step),
        step_exact=task.step,
        extrapolation=int(task.extrapolation),
        params=dict(task.params),
    ).as_dict()
    kind = load_kind(task.study_kind)
    if kind is not None and (task.metrics or {}).get("kind") == kind.name:
        row.update(dict.fromkeys(kind_columns(getattr(kind, "row_columns", ())), NAN))
    return row


def _task_kind(task: Task) -> StudyKind:
    """The kind of a task the study kind builds (its system or its reference run)."""
    kind = load_kind(task.study_kind)
    assert kind is not None, f"task {task.run_id} of a study kind names none"
    return kind


def _build_system(task: Task, paths: dict[str, Path]):
    from orchestration.system.files import system_from_dict

    spec = task.system
    if spec["paper"]:  # built by the study kind, its FMUs replaced by this worker's copies
        system = _task_kind(task).build_system(task.params, Path("."), spec["preset"])
        for inst in system.instances:
            inst.fmu = paths[spec["fmus"][inst.name]]
        return system
    d = dict(spec["dict"])
    d["instances"] = [dict(i, fmu=str(paths[spec["fmus"][i["name"]]])) for i in d["instances"]]
    system = system_from_dict(d, Path("."), "study system")
    for k, v in task.params.items():
        system.set(k, v)
    return system


def _cosimulate(task: Task, paths: dict[str, Path]):
    """(resolved system, result, error message or None) of the task's co-simulation."""
    from orchestration.cosim.master import cosimulate
    from orchestration.errors import CoSimError

    resolved = _build_system(task, paths).resolve()
    _mark_loaded(paths)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            result = cosimulate(
                resolved,
                task.step,
                task.scheme,
                task.stop_time,
                start_time=task.start_time,
                extrapolation=task.extrapolation,
            )
            return resolved, result, None
        except CoSimError as exc:
            return resolved, exc.result, str(exc)


def _kind_metrics(task: Task, signals: np.ndarray, spec) -> dict:
    """The study kind's own metrics of a stable run (none while the metric spec is generic)."""
    kind = load_kind(task.study_kind)
    if kind is None or spec.kind != kind.name:
        return {}
    return kind.metrics(signals, spec)


def execute_task(task: Task, fmus: dict[str, tuple[str, bytes]] | None = None) -> dict:
    """Run one task of a study in this process and return its result (never raises for a run
    that fails: the row says why).

    Parameters
    ----------
    task : Task
        Built by :mod:`orchestration.study.runner`.
    fmus : dict, optional
        sha256 -> (file name, bytes) of FMUs not yet written on this machine.

    Returns
    -------
    dict
        ``row`` (the study row without ``observed_order``), ``plot`` (decimated signals for the
        report), ``compare`` (the compared signals, if ``want_compare``).
    """
    if task.kind == "monolithic":
        return _execute_monolithic(task)
    from orchestration.errors import InputError
    from orchestration.study.config import MetricSpec, VerdictSpec
    from orchestration.study.stability import study_verdict

    row = _base_row(task)
    spec = MetricSpec(**task.metrics)
    paths = _materialize(fmus, dict(task.system["names"]))
    _check_fresh(paths)
    try:
        resolved, result, error = _cosimulate(task, paths)
    except (InputError, ValueError) as exc:
        row["reason"] = f"could not start: {exc}"
        return {"row": row, "plot": {}, "compare": None}
    signals, meta = result.signals, result.metadata
    v = study_verdict(signals, VerdictSpec(**task.verdict), error, task.stop_time)
    status, reason, fail_time = v.status, v.reason, v.time
    row.update(
        status=status,
        reason=reason,
        fail_time=fail_time,
        do_step_calls=int(sum(meta["do_step_calls"].values())),
        wall_time_s=float(meta["wall_time_s"]),
    )
    span = float(task.stop_time) - float(task.start_time)
    row["real_time_factor"] = (
        span / row["wall_time_s"] if status == "stable" and row["wall_time_s"] > 0 else NAN
    )
    row.update(_kind_metrics(task, signals, spec) if status == "stable" else {})
    compare = _measure(row, signals, meta, resolved, spec, task.reference)
    return {
        "row": row,
        "plot": _decimate(signals, spec.plot_signals, task.plot_rows),
        "compare": compare if task.want_compare and status == "stable" else None,
    }


def _measure(row: dict, signals, meta, resolved, spec, reference) -> dict[str, np.ndarray]:
    """The generic metrics of a run into ``row`` (coupling defect and energy; the distance from
    ``reference`` if stable); returns the compared signals."""
    from orchestration.study.metrics import bond_energy, coupling_defects, reference_diffs

    defects = coupling_defects(signals, meta, resolved.connections)
    row["coupling_defects"] = defects
    row["coupling_defect_max"] = max(defects.values()) if defects else NAN
    e_r, e_s = bond_energy(signals, meta, resolved.connections, spec.power_bonds)
    row["coupling_energy"], row["coupling_energy_residual"] = e_r, e_r - e_s
    compare_names = _compare_names(spec, resolved)
    compare = {c: np.ascontiguousarray(signals[c]) for c in ["time"] + compare_names}
    if row["status"] == "stable":
        row.update(reference_diffs(compare, reference, spec))
    return compare


def _compare_names(spec, resolved) -> list[str]:
    names = list(dict.fromkeys(spec.force + spec.position + list(spec.compare or [])))
    if spec.compare is None:
        names += [
            f"{si}.{sv}" for si, sv, _, _ in resolved.connections if f"{si}.{sv}" not in names
        ]
    return names


def _execute_monolithic(task: Task) -> dict:
    """The study kind's reference solution (e.g. the paper's monolithic model, solve_ivp) of one
    parameter set."""
    from orchestration.study.config import MetricSpec

    spec = MetricSpec(**task.metrics)
    kind = _task_kind(task)
    wall = time.perf_counter()
    try:
        res = kind.reference(
            task.params,
            task.system["preset"],
            task.stop_time,
            task.reference_interval,
            task.reference_rtol,
        )
    except (MemoryError, OSError):
        raise  # the environment's failure: reported by the worker, not cached
    except Exception as exc:  # a failing reference is reported by the caller as one line
        return {"row": None, "error": f"{type(exc).__name__}: {exc}".splitlines()[0]}
    wall = time.perf_counter() - wall
    sig = res.signals
    names = list(dict.fromkeys(spec.force + spec.position + list(spec.compare or [])))
    return {
        "row": None,
        "error": None,
        "info": dict(res.info, wall_time_s=wall),
        "compare": {c: np.ascontiguousarray(sig[c]) for c in ["time"] + names},
        "plot": _decimate(sig, spec.plot_signals, task.plot_rows),
    }


# ---------------------------------------------------------------------- worker processes
def _send(stream, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)))
    stream.write(data)
    stream.flush()


def _recv(stream):
    head = stream.read(_HEADER.size)
    if len(head) < _HEADER.size:
        raise EOFError("worker stream closed")
    (n,) = _HEADER.unpack(head)
    data = stream.read(n)
    if len(data) < n:
        raise EOFError("worker stream closed")
    return pickle.loads(data)


_PR_SET_PDEATHSIG = 1


def _die_with_parent(parent: int | None) -> None:
    """End this process when its parent ends, removing its temporary folder first: on Linux the
    kernel sends SIGTERM when the parent thread that started it exits (even by SIGKILL), and the
    handler ends the process; a daemon thread also polls the parent (it runs while the main thread
    waits in an FMU call that released the GIL)."""
    if parent is None:
        return

    def end(*_) -> None:
        _remove_own_tmp()
        os._exit(1)

    signal.signal(signal.SIGTERM, end)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
                raise OSError(ctypes.get_errno(), "prctl")
        except (OSError, AttributeError):
            pass  # the watchdog below still runs
    if os.getppid() != parent:  # the parent ended before prctl took effect
        end()

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                end()

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def _remove_own_tmp() -> None:
    """Remove the temporary folder the owner made for this worker (if it is one)."""
    tmp = tempfile.gettempdir()
    if os.path.basename(tmp).startswith("robocosim-worker-"):
        shutil.rmtree(tmp, ignore_errors=True)


def worker_main(parent: int | None = None) -> None:
    """Loop of a worker process: read (task, fmus), answer ("done", result) or ("stale", msg).
    ``parent``: the owner's process id; the worker ends when the owner ends."""
    _die_with_parent(parent)
    try:
        _worker_loop()
    finally:  # the temporary folder its owner made for it (the owner removes it after a kill)
        _remove_own_tmp()


def _worker_loop() -> None:
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # stray prints (also from C) go to stderr
    sys.stdout = sys.stderr
    inp = os.fdopen(os.dup(0), "rb")
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the owner decides about interrupts
    while True:
        try:
            msg = _recv(inp)
        except EOFError:
            return
        if msg is None:
            return
        task, fmus = msg
        try:
            result = execute_task(task, fmus)
            _send(out, ("done", result))
        except StaleFmu as exc:
            _send(out, ("stale", str(exc)))
            return
        except BaseException as exc:  # not a run result (MemoryError, a damaged copy, a bug)
            _send(out, ("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))


def _signal_name(code: int) -> str:
    try:
        return signal.Signals(-code).name
    except ValueError:
        return f"signal {-code}"


class WorkerProcess:
    """Owner's handle of one worker process (see the module docstring).

    Parameters
    ----------
    python : str
        Interpreter to start (default: this one).
    """

    def __init__(self, python: str = sys.executable) -> None:
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        # the worker's temporary files (FMU unzip folders) go into a folder of its own, removed
        # when it ends, also when it was killed or crashed before removing them itself
        self.tmp = tempfile.mkdtemp(prefix="robocosim-worker-")
        env["TMPDIR"] = self.tmp
        self.started = time.perf_counter()
        self.proc = subprocess.Popen(
            [python, "-c", _WORKER_CODE.format(parent=os.getpid())],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
            start_new_session=True,
        )
        assert self.proc.stdin is not None and self.proc.stdout is not None  # both are pipes
        self.stdin: IO[bytes] = self.proc.stdin
        self.stdout: IO[bytes] = self.proc.stdout
        self.known: set[str] = set()  # FMU shas already sent
        self.task: Task | None = None
        self.task_started = 0.0

    def fileno(self) -> int:
        return self.stdout.fileno()

    def send(self, task: Task, fmus: dict[str, tuple[str, bytes]]) -> None:
        """Start ``task`` (FMU bytes are sent only the first time this worker needs them)."""
        needed = task.system.get("names", {})
        extra = {sha: fmus[sha] for sha in needed if sha not in self.known and sha in fmus}
        self.task, self.task_started = task, time.perf_counter()
        try:
            _send(self.stdin, (task, extra))
        except (BrokenPipeError, OSError):
            pass  # it died; receive() reports how
        self.known |= set(extra)

    def receive(self) -> tuple[str, Any]:
        """The answer to the current task (blocks); raises WorkerDied with the reason."""
        try:
            kind, payload = _recv(self.stdout)
        except (EOFError, OSError, pickle.UnpicklingError):
            code = self.proc.wait()
            self.task = None
            self._remove_tmp()
            if code < 0:
                raise WorkerDied(f"worker process died: {_signal_name(code)}") from None
            raise WorkerDied(f"worker process exited with status {code}") from None
        self.task = None
        if kind == "stale":
            self.proc.wait()
            self._remove_tmp()
        return kind, payload

    def kill(self) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                self.proc.kill()
        self.proc.wait()
        self._remove_tmp()

    def _remove_tmp(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)

    def close(self) -> None:
        """Ask the worker to finish and wait for it."""
        if self.proc.poll() is None:
            try:
                _send(self.stdin, None)
                self.stdin.close()
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                self.kill()
        for s in (self.stdin, self.stdout):
            try:
                s.close()
            except OSError:
                pass
        self._remove_tmp()


def run_isolated(
    task: Task,
    fmus: dict[str, tuple[str, bytes]],
    timeout: float | None = None,
    worker: WorkerProcess | None = None,
) -> tuple[dict, WorkerProcess | None]:
    """Run ``task`` in a worker process (``worker`` or a new one) and return (result, the worker
    to reuse or None if it ended). A crash, a timeout or a stale FMU never raises: a crash or a
    timeout gives a failed row, a stale worker is replaced and the task run again."""
    for _ in range(3):
        if worker is None or worker.proc.poll() is not None:
            worker = WorkerProcess()
        worker.send(task, fmus)
        if timeout and not select.select([worker], [], [], timeout)[0]:
            worker.kill()
            return failed_result(task, timeout_reason(timeout), transient=True), None
        try:
            kind, payload = worker.receive()
        except WorkerDied as exc:
            return died_result(task, exc), None
        if kind == "done":
            return payload, worker
        if kind == "error":
            return failed_result(task, payload.splitlines()[0], transient=True), worker
        worker = None  # stale: a fresh process
    return failed_result(task, "stale FMU content could not be avoided"), None


def failed_result(task: Task, reason: str, transient: bool = False) -> dict:
    """The result of a task whose process failed (no signals); ``transient``: caused by the
    environment, not by the configuration (never cached)."""
    if task.kind == "monolithic":
        return {"row": None, "error": reason, "transient": transient}
    row = _base_row(task)
    row.update(status="failed", reason=reason)
    return {"row": row, "plot": {}, "compare": None, "transient": transient}


def timeout_reason(seconds: float) -> str:
    return f"timeout: no result within {seconds:.3g} s (worker killed)"


#: deaths that say something about the FMU and its configuration (cached); any other signal
#: (SIGKILL from the OOM killer or a user, SIGTERM, ...) or an exit is the environment's
_CRASH_SIGNALS = {"SIGSEGV", "SIGBUS", "SIGFPE", "SIGILL", "SIGABRT", "SIGSYS", "SIGTRAP"}


def died_result(task: Task, exc: "WorkerDied") -> dict:
    """The failed result of a task whose worker died; transient unless it crashed."""
    text = str(exc)
    crashed = any(text.endswith(f": {s}") for s in _CRASH_SIGNALS)
    return failed_result(task, text, transient=not crashed)


_DASK_LOCAL = threading.local()


def run_on_dask_worker(
    task: Task, fmus: dict[str, tuple[str, bytes]], timeout: float | None = None
) -> dict:
    """The function a Dask worker runs: the task goes to a worker process of its own (one per
    Dask worker thread), kept for the next task, so a crash or stale FMU code never touches the
    Dask worker itself."""
    result, _DASK_LOCAL.worker = run_isolated(
        task, fmus, timeout, getattr(_DASK_LOCAL, "worker", None)
    )
    return result


if __name__ == "__main__":
    worker_main()
