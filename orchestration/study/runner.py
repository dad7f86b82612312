"""The study engine: tasks from a configuration, a resumable cache, local or Dask execution,
reference runs, stability bisection and the study folder's files.

Flow of :func:`run_study`:

1. references: the monolithic solution of each parameter set (a monolithic reference that fails
   stops the study with one line, before the other runs) or, with ``reference = "finest"``, the
   finest step of each scheme, extrapolation order and parameter set that finished stable: a finest
   run that fails, diverges or times out is a row of its own, noted in one line, and the next step
   becomes the reference;
2. every configuration of the sweep, each an independent :func:`orchestration.cosim.master.cosimulate`
   in a worker process (:mod:`.execute`), compared with its reference there;
3. optionally the largest stable step per scheme, order and parameter set, by bisection
   (:func:`orchestration.study.stability.stability_limit`), each evaluation a run of its own;
4. observed orders, ``runs.csv``, ``runs.json``, ``study.json``, ``config.json`` and the report.

Each finished run is stored under ``cache/<run_id>.json`` (and its decimated signals in
``cache/<run_id>.npz``), where the run id is the SHA-256 of the run's configuration together with
the SHA-256 of every FMU file's bytes (and, for the monolithic reference, the fingerprints of the
model packages): rerunning a study skips what is cached, an interrupted one continues, and a
rebuilt FMU makes new ids. Only results that belong to the configuration are cached: a timeout, a
worker killed or exited, an exception outside the run (MemoryError, a damaged FMU copy) or a Dask
failure is not (``transient`` results). Each entry carries the SHA-256 of its content (and of
its ``.npz``): an entry that does not match it (edited by hand, damaged) or is unreadable is
removed with a one-line note naming the run, and the run is done again; entries of an earlier
format (:data:`~orchestration.study.cache.CACHE_FORMAT`) are run again after one note.

Runs without a ``timeout`` get one derived from the study's own runs (:class:`AutoTimeout`), so a
hung FMU never holds a study for ever."""

from __future__ import annotations

import concurrent.futures as cf
import csv
import hashlib
import json
import math
import sys
import threading
import time
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any, Callable, TextIO

import numpy as np

from orchestration.output.progress import ProgressBar
from orchestration.study.cache import Cache, _jsonable, _no_nan, _params_label, _status
from orchestration.study.config import StudyConfig
from orchestration.study.execute import (
    Task,
    csv_columns,
    flat_row,
    fmu_sha256,
)
from orchestration.study.executors import AutoTimeout, DaskExecutor, LocalExecutor
from orchestration.study.kinds import kind_ref
from orchestration.study.metrics import observed_orders

__all__ = [
    "run_study",
    "prepare",
    "StudyResult",
    "StudyProgress",
    "LocalExecutor",
    "DaskExecutor",
    "Cache",
    "AutoTimeout",
    "ENGINE_VERSION",
]


#: part of every run id: bump when the meaning of a row changes
ENGINE_VERSION = 1
NAN = float("nan")
PLOT_ROWS = 2000  # rows of each run's signals kept for the report's overlays


class StudyProgress:
    """Counts of a study's runs, drawn as the project's progress bar
    (:class:`orchestration.output.progress.ProgressBar`) on ``stream``.

    Parameters
    ----------
    total : int
        Runs expected (more can be added with :meth:`add`, e.g. bisection evaluations).
    stream : file, optional
        Where to draw (default sys.stderr).
    clock : callable
        Time source, s (tests pass a fake one).
    show : bool, optional
        Draw (True), do not (False), or only if ``stream`` is a terminal (None, the default).
    """

    def __init__(
        self,
        total: int,
        stream: TextIO | None = None,
        clock: Callable[[], float] = time.perf_counter,
        show: bool | None = None,
    ) -> None:
        self.total, self.done, self.cached = total, 0, 0
        self.failed = self.diverged = 0
        self.clock = clock
        self.start = clock()
        # the bar shows the counts and this ETA (from executed runs only: a cached run is free)
        self.bar = ProgressBar(
            total, "runs", stream, show, "{l_bar}{bar}| {n_fmt}/{total_fmt} runs{postfix}"
        )
        self.stream, self.enabled = self.bar.stream, self.bar.enabled
        self._lock = threading.Lock()

    def add(self, n: int) -> None:
        with self._lock:
            self.total += n
            self.bar.add(n)

    def update(self, status: str, cached: bool = False) -> None:
        """One run finished with ``status`` (from the cache if ``cached``)."""
        with self._lock:
            self.done += 1
            self.failed += status == "failed"
            self.diverged += status == "diverged"
            self.cached += cached
            if self.enabled:
                self.bar.advance(1, self.counts())

    def close(self) -> None:
        """End the bar's line."""
        with self._lock:
            self.bar.close()

    def __enter__(self) -> "StudyProgress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def eta(self) -> float | None:
        """Seconds left, from the mean wall time of the runs executed so far (not cached)."""
        ran = self.done - self.cached
        if ran <= 0:
            return None
        return (self.clock() - self.start) / ran * max(0, self.total - self.done)

    def counts(self) -> str:
        """Failed, diverged and cached runs, time elapsed and left."""
        eta = self.eta()
        left = "?" if eta is None else _duration(eta)
        return (
            f"{self.failed} failed, {self.diverged} diverged, {self.cached} cached, "
            f"{_duration(self.clock() - self.start)} elapsed, {left} left"
        )

    def text(self) -> str:
        return f"{self.done}/{self.total} runs, {self.counts()}"


def _duration(s: float) -> str:
    s = int(round(s))
    return (
        f"{s // 3600}h{s // 60 % 60:02d}m"
        if s >= 3600
        else (f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s")
    )


def _run_id(description: dict) -> str:
    text = json.dumps(_jsonable(dict(description, engine=ENGINE_VERSION)), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _with_id(task: Task) -> Task:
    task.run_id = _run_id(task.description())
    return task


@dataclass
class _Study:
    cfg: StudyConfig
    system_spec: dict
    fmus: dict[str, tuple[str, bytes]]
    fmu_files: dict[str, str]  # file -> sha256

    def cosim_task(
        self,
        params: dict,
        step: Fraction,
        scheme: str,
        extrapolation: int,
        reference_id: str | None,
    ) -> Task:
        cfg = self.cfg
        return _with_id(
            Task(
                kind="cosim",
                system=self.system_spec,
                params=params,
                step=str(step),  # the exact fraction, "1/40" (an integer step: "2")
                scheme=scheme,
                extrapolation=extrapolation,
                stop_time=cfg.resolved_stop_time(),
                start_time=cfg.start_time,
                metrics=vars(cfg.metrics),
                verdict=vars(cfg.verdict),
                reference_id=reference_id,
                plot_rows=PLOT_ROWS,
                study_kind=kind_ref(cfg.study_kind()),
            )
        )

    def monolithic_task(self, params: dict) -> Task:
        """The study kind's reference run of ``params``."""
        cfg = self.cfg
        kind = cfg.study_kind()
        assert kind is not None, "a monolithic reference needs a kind (StudyConfig.validate)"
        return _with_id(
            Task(
                kind="monolithic",
                system={"paper": True, "preset": cfg.preset},
                params=params,
                stop_time=cfg.resolved_stop_time(),
                reference_interval=cfg.reference_interval,
                reference_rtol=cfg.reference_rtol,
                metrics=vars(cfg.metrics),
                plot_rows=PLOT_ROWS,
                sources=kind.reference_fingerprint(),
                study_kind=kind.ref,
            )
        )


def prepare(cfg: StudyConfig) -> StudyConfig:
    """Build the study kind's FMUs if missing or stale, then validate the configuration."""
    kind = cfg.study_kind()
    if kind is not None:
        kind.ensure_fmus(Path(cfg.fmu_dir), lambda text: print(text, file=sys.stderr, flush=True))
    return cfg.validate()


def _system_spec(cfg: StudyConfig) -> tuple[dict, dict, dict]:
    system = cfg.build_system(cfg.param_sets()[0])
    fmus: dict[str, tuple[str, bytes]] = {}
    by_instance, files = {}, {}
    for inst in system.instances:
        path = Path(inst.fmu)
        data = path.read_bytes()
        sha = fmu_sha256(data)
        fmus[sha] = (path.name, data)
        by_instance[inst.name] = sha
        files[str(path.resolve())] = sha
    names = {sha: name for sha, (name, _) in fmus.items()}
    if cfg.study_kind() is not None:
        spec = {"paper": True, "preset": cfg.preset, "fmus": by_instance, "names": names}
    else:
        d = system.to_dict()
        for i in d["instances"]:
            i["fmu"] = by_instance[i["name"]]
            i["parameters"] = {
                k: v for k, v in i["parameters"].items() if f"{i['name']}.{k}" not in cfg.params
            }
        d.pop("stop_time", None)
        d.pop("start_time", None)  # the task's
        spec = {"paper": False, "dict": d, "fmus": by_instance, "names": names}
    return spec, fmus, files


@dataclass
class StudyResult:
    """What :func:`run_study` produced."""

    rows: list[dict]
    limits: list = field(default_factory=list)
    files: list[Path] = field(default_factory=list)
    references: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    cached: int = 0


def _signals_array(d: dict[str, np.ndarray]) -> np.ndarray:
    names = list(d)
    arr = np.empty(len(d["time"]), dtype=[(n, d[n].dtype) for n in names])  # each its type
    for n in names:
        arr[n] = d[n]
    return arr


class _Runs:
    """Results of tasks, in order: from the cache or executed (and then cached), counted on the
    progress bar; ``cached`` counts the cached ones that are rows of the study."""

    def __init__(self, cache: Cache, executor, progress: StudyProgress) -> None:
        self.cache, self.executor, self.progress = cache, executor, progress
        self.cached = 0

    def __call__(self, tasks: list[Task], need_compare: bool = False, rows: bool = True):
        outs: dict[int, dict] = {}
        running: dict[cf.Future, Task] = {}
        # the most expensive first (most steps), so that the last runs are short ones
        for t in sorted(tasks, key=lambda t: -_cost(t)):
            hit = self.cache.get(t.run_id, need_compare)
            if hit is not None:
                self.cached += rows and t.kind == "cosim"
                self.progress.update(_status(hit), cached=True)
                outs[id(t)] = hit
            else:
                running[self.executor.submit(t)] = t
        for f in cf.as_completed(running):
            t, r = running[f], f.result()
            self.cache.put(t.run_id, r, dict(t.description(), run_id=t.run_id))
            self.progress.update(_status(r))
            outs[id(t)] = r
        return [outs[id(t)] for t in tasks]


@dataclass
class _References:
    """The reference of each group (by :func:`_ref_key`): its result, run id and (finest) step;
    ``info``: run id -> what study.json says about it."""

    results: dict = field(default_factory=dict)
    ids: dict = field(default_factory=dict)
    steps: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)


def _ref_key(reference: str, params: dict, scheme: str, extrapolation: int):
    """A monolithic reference is one per parameter set, a finest one per group."""
    p = json.dumps(params, sort_keys=True)
    return p if reference == "monolithic" else (p, scheme, extrapolation)


def _monolithic_references(study: _Study, param_sets: list[dict], run: _Runs) -> _References:
    """The kind's reference run of each parameter set; one that fails stops the study."""
    refs = _References()
    tasks = [study.monolithic_task(p) for p in param_sets]
    for p, t, r in zip(param_sets, tasks, run(tasks, need_compare=True)):
        if r.get("error") or not r.get("compare"):
            what = _params_label(p) or "no parameter changed"
            raise RuntimeError(f"the monolithic reference run ({what}) failed: {r.get('error')}")
        key = _ref_key("monolithic", p, "", 0)
        refs.results[key], refs.ids[key] = r, t.run_id
        refs.info[t.run_id] = {"params": p, **_jsonable(r.get("info") or {})}
    return refs


def _finest_references(cfg, study: _Study, groups, run: _Runs, results: dict, stream):
    """The finest step that finishes stable is the reference of its group; the steps tried
    before it are rows of their own (into ``results``), each noted in one line."""
    refs = _References()
    failed: dict[Any, list[dict]] = {}  # by _ref_key
    steps = cfg.resolved_steps
    todo, i = list(groups), 0
    while todo and i < len(steps):
        tasks = [study.cosim_task(p, steps[i], s, k, None) for p, s, k in todo]
        for t in tasks:
            t.want_compare = True
        left = []
        for (p, s, k), t, r in zip(todo, tasks, run(tasks, need_compare=True)):
            results[t.run_id] = r
            row, key = r["row"], _ref_key("finest", p, s, k)
            if row["status"] == "stable" and r.get("compare"):
                refs.results[key], refs.ids[key], refs.steps[key] = r, t.run_id, steps[i]
                refs.info[t.run_id] = {
                    "params": p,
                    "scheme": s,
                    "extrapolation": k,
                    "step": t.step,
                    "finer_steps_not_finished": failed.get(key, []),
                }
                continue
            failed.setdefault(key, []).append(
                {"step": t.step, "status": row["status"], "reason": row["reason"]}
            )
            _note_failed_reference(t, row, steps[i + 1] if i + 1 < len(steps) else None, stream)
            left.append((p, s, k))
        todo, i = left, i + 1
    return refs


def _note_failed_reference(t: Task, row: dict, next_step: Fraction | None, stream) -> None:
    nxt = (
        f"the reference is the next step, {next_step} s"
        if next_step is not None
        else "no step finished: these runs have no reference"
    )
    print(
        f"robocosim: note: the reference run (step {t.step} s, {t.scheme}, "
        f"extrapolation {t.extrapolation}{', ' + _params_label(t.params) if t.params else ''}) "
        f"is {row['status']}: {row['reason']}; {nxt}",
        file=stream,
        flush=True,
    )


def _sweep_tasks(cfg, study: _Study, groups, refs: _References) -> list[Task]:
    """Every configuration of the sweep with a reference (finest: the steps above it)."""
    tasks = []
    for p, s, k in groups:
        key = _ref_key(cfg.reference, p, s, k)
        if key not in refs.results:
            continue  # finest reference: every step already ran, none finished
        for h in cfg.resolved_steps:
            if cfg.reference == "finest" and h <= refs.steps[key]:
                continue
            t = study.cosim_task(p, h, s, k, refs.ids[key])
            t.reference = refs.results[key]["compare"]
            tasks.append(t)
    return tasks


def _limited(tasks: list[Task], cache: Cache, limit: int) -> list[Task]:
    """The cached tasks and at most ``limit`` of the others."""
    todo = [t for t in tasks if cache.get(t.run_id) is None][:limit]
    keep = {t.run_id for t in todo}
    return [t for t in tasks if t.run_id in keep or cache.get(t.run_id) is not None]


def run_study(
    cfg: StudyConfig,
    stream: TextIO | None = None,
    limit: int | None = None,
    report: bool = True,
    show_progress: bool | None = None,
) -> StudyResult:
    """Run a validated study (see :func:`prepare`) and write its folder.

    Parameters
    ----------
    cfg : StudyConfig
        Validated configuration.
    stream : file, optional
        Progress and messages (default sys.stderr; the bar only on a terminal).
    limit : int, optional
        Run at most this many sweep configurations not yet cached, then stop (a deliberate
        interruption, as a test of resuming does); the files are written for what is done.
    report : bool
        Call the report writer (:func:`orchestration.study.report.write_report`).
    show_progress : bool, optional
        Draw the progress bar on ``stream`` (True), do not (False), or only if it is a terminal
        (None, the default).

    Returns
    -------
    StudyResult
    """
    from orchestration.output.ownership import OutputFolder

    # the study's folder, locked (one study at a time) and robocosim's own (never a user's)
    with OutputFolder(cfg.output, "study", in_place=True, trees=("cache",)) as folder:
        result = _run_study_in(cfg, Path(cfg.output), stream, limit, report, show_progress)
        folder.commit()  # its marker lists what the study wrote
    return result


def _check_room(cfg: StudyConfig, out: Path) -> None:
    """Refuse a study whose cache (each run's signals at PLOT_ROWS rows, the least it keeps)
    would not fit in the free space of its folder, before the first run."""
    from orchestration.durable import check_free_space

    runs = len(cfg.resolved_steps) * len(cfg.schemes) * len(cfg.extrapolations)
    runs *= len(cfg.param_sets())
    assert cfg.metrics is not None, "StudyConfig.validate() resolves the metrics"
    names = cfg.metrics.plot_signals
    if names is None:
        r0 = cfg.build_system(cfg.param_sets()[0]).resolve()
        columns = sum(len(info.outputs()) for info in r0.infos.values())
    else:
        columns = len(names)
    need = runs * (PLOT_ROWS + 1) * (columns + 1) * 8
    check_free_space(out, need, f"the cache files of the study's {runs} runs")


def _run_study_in(cfg, out: Path, stream, limit, report, show_progress) -> StudyResult:
    """:func:`run_study` in its locked folder ``out``."""
    stream = sys.stderr if stream is None else stream
    wall = time.perf_counter()
    _check_room(cfg, out)
    cache = Cache(out / "cache", lambda text: print(text, file=stream, flush=True))
    # the resolved configuration first: an interrupted study can be continued from it
    (out / "config.json").write_text(json.dumps(_jsonable(cfg.to_dict()), indent=2) + "\n")
    study = _Study(cfg, *_system_spec(cfg))
    executor = (
        DaskExecutor(cfg.scheduler, study.fmus, cfg.timeout)
        if cfg.scheduler
        else LocalExecutor(cfg.local_workers(), study.fmus, cfg.timeout)
    )
    try:
        run, refs, results, limits = _run_all(
            cfg, study, cache, executor, stream, limit, show_progress
        )
    except KeyboardInterrupt:
        executor.shutdown(kill=True)
        raise
    except BaseException:
        executor.shutdown()
        raise
    executor.shutdown()
    rows = list(_rows(results))
    signals = _selected_signals(cfg, results, refs.results)
    files_written = _write_outputs(
        cfg, study, out, rows, limits, refs.info, wall, run.cached, report=report, signals=signals
    )
    return StudyResult(
        rows, limits, files_written, refs.info, time.perf_counter() - wall, run.cached
    )


def _run_all(
    cfg, study: _Study, cache: Cache, executor, stream, limit: int | None, show: bool | None
):
    """References, sweep and stability limits: (the runs, the references, run id -> result,
    the stability limits)."""
    param_sets = cfg.param_sets()
    groups = [(p, s, k) for p in param_sets for s in cfg.schemes for k in cfg.extrapolations]
    n_sweep = len(groups) * len(cfg.resolved_steps)
    n_refs = len(param_sets) if cfg.reference == "monolithic" else 0
    with StudyProgress(n_sweep + n_refs, stream, show=show) as progress:  # the bar's line ends
        run = _Runs(cache, executor, progress)
        results: dict[str, dict] = {}
        if cfg.reference == "monolithic":
            refs = _monolithic_references(study, param_sets, run)
        else:
            refs = _finest_references(cfg, study, groups, run, results, stream)
        tasks = _sweep_tasks(cfg, study, groups, refs)
        if limit is not None:
            tasks = _limited(tasks, cache, limit)
        for t, r in zip(tasks, run(tasks)):
            results[t.run_id] = r
        limits = []
        if cfg.stability and limit is None:
            limits = _stability(cfg, study, groups, run, progress)
    return run, refs, results, limits


def _cost(task: Task) -> float:
    """Relative cost of a task: its number of communication steps (a monolithic run first)."""
    return math.inf if task.kind != "cosim" else task.steps()


def _rows(results: dict[str, dict]):
    for r in results.values():
        if r.get("row") is not None:
            yield dict(r["row"])


def _stability(cfg, study: _Study, groups, run, progress) -> list:
    from orchestration.study.stability import stability_limit

    def bisect(group):
        p, s, k = group

        def is_stable(step: Fraction) -> tuple[bool, str]:
            progress.add(1)
            t = study.cosim_task(p, Fraction(step), s, k, None)
            row = run([t], rows=False)[0]["row"]
            return row["status"] == "stable", f"{row['status']}: {row['reason']}"

        label = f"{s}, extrapolation {k}" + (f", {_params_label(p)}" if p else "")
        return stability_limit(
            is_stable,
            cfg.start_time,
            cfg.stop_time,
            cfg.stability_lo,
            cfg.stability_hi,
            cfg.stability_rel_tol,
            label,
            scheme=s,
            extrapolation=k,
        )

    with cf.ThreadPoolExecutor(max_workers=max(1, len(groups))) as pool:
        return list(pool.map(bisect, groups))


def _selected_signals(cfg, results, references) -> dict[str, np.ndarray]:
    """The overlays for the report, by run id: per scheme (lowest extrapolation order, first
    parameter set) the finest, the middle and the coarsest stable step; and the monolithic
    reference, under the key "monolithic reference"."""
    out: dict[str, np.ndarray] = {}
    p0 = cfg.param_sets()[0]
    if cfg.reference == "monolithic":
        ref = references.get(json.dumps(p0, sort_keys=True))
        if ref and ref.get("plot"):
            out["monolithic reference"] = _signals_array(ref["plot"])
    k0 = min(cfg.extrapolations)
    for s in cfg.schemes:
        wanted = {"scheme": s, "extrapolation": k0, "params": p0, "status": "stable"}
        stable = sorted(
            (r for r in results.values() if _shows(r, wanted)), key=lambda r: r["row"]["step"]
        )
        for i in sorted({0, len(stable) // 2, len(stable) - 1} if stable else ()):
            r = stable[i]
            out[r["row"]["run_id"]] = _signals_array(r["plot"])
    return out


def _shows(result: dict, wanted: dict) -> bool:
    """The result has signals and a row with the ``wanted`` values."""
    row = result.get("row")
    if not row or not result.get("plot"):
        return False
    return all(row[k] == v for k, v in wanted.items())


def _versions() -> dict:
    import platform

    import fmpy
    import pythonfmu

    from orchestration import __version__

    v = {
        "robocosim": __version__,
        "fmpy": fmpy.__version__,
        "pythonfmu": pythonfmu.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }
    try:
        import dask
        import distributed

        v.update(dask=dask.__version__, distributed=distributed.__version__)
    except ImportError:
        pass
    return v


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else repr(v))
    return str(v)


def _write_rows(out: Path, rows: list[dict], layout=()) -> tuple[Path, Path]:
    """``runs.csv`` (flat columns, :func:`~orchestration.study.execute.csv_columns`; ``layout``:
    the study kind's ``row_columns``) and ``runs.json`` (the rows, NaN as null)."""
    cols = csv_columns(rows, layout)
    csv_path = out / "runs.csv"
    with open(csv_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            fr = flat_row(r)
            w.writerow([_cell(fr.get(c)) for c in cols])
    json_path = out / "runs.json"
    json_path.write_text(json.dumps(_no_nan(_jsonable(rows)), indent=1) + "\n")
    return csv_path, json_path


def _limit_summary(L) -> dict:
    """A stability limit as study.json lists it."""
    return {
        "label": L.label,
        "largest_stable": None if L.largest_stable is None else str(L.largest_stable),
        "smallest_unstable": None if L.smallest_unstable is None else str(L.smallest_unstable),
        "evaluations": [[str(h), bool(ok), why] for h, ok, why in L.evaluations],
    }


def _write_outputs(
    cfg,
    study: _Study,
    out: Path,
    rows: list[dict],
    limits: list,
    ref_info: dict,
    wall: float,
    cached: int,
    report: bool = True,
    signals: dict | None = None,
) -> list[Path]:
    rows.sort(
        key=lambda r: (
            json.dumps(r["params"], sort_keys=True),
            r["scheme"],
            r["extrapolation"],
            r["step"],
        )
    )
    observed_orders(rows, cfg.metrics.order_metric)
    csv_path, json_path = _write_rows(out, rows, getattr(cfg.study_kind(), "row_columns", ()))
    config = cfg.to_dict()
    cfg_path = out / "config.json"
    cfg_path.write_text(json.dumps(_jsonable(config), indent=2) + "\n")
    counts = {s: sum(r["status"] == s for r in rows) for s in ("stable", "diverged", "failed")}
    limit_summary = [_limit_summary(L) for L in limits]
    study_path = out / "study.json"
    wall_s = time.perf_counter() - wall
    study_path.write_text(
        json.dumps(
            _no_nan(
                _jsonable(
                    {
                        "config": config,
                        "versions": _versions(),
                        "fmus": study.fmu_files,
                        "runs": len(rows),
                        "status_counts": counts,
                        "cached_runs": cached,
                        "wall_time_s": wall_s,
                        "references": ref_info,
                        "stability_limits": limit_summary,
                        "engine_version": ENGINE_VERSION,
                    }
                )
            ),
            indent=2,
        )
        + "\n"
    )
    written = [csv_path, json_path, study_path, cfg_path]
    if report:
        from orchestration.study.report import write_report

        kind = cfg.study_kind()
        extras = getattr(kind, "report_extras", ())
        shown = _report_config(cfg, config)
        written += list(write_report(out, rows, limits, shown, signals or None, extras=extras))
    return written


def _report_config(cfg: StudyConfig, config: dict) -> dict:
    """``config`` as the report gets it: ``report.units`` (column -> (unit, factor)), the units
    the FMUs declare with the study kind's display units over them, ``report.signals``, the
    kind's choice of signals to overlay (the report takes those recorded, else the first two
    recorded columns), and the kind's ``report.metrics`` (labels) and ``report.ranking``."""
    from orchestration.fmi.inspect import declared_units

    units: dict[str, tuple[str, float]] = {
        f"{inst.name}.{name}": (unit, 1.0)
        for inst in cfg.build_system(cfg.param_sets()[0]).instances
        for name, unit in declared_units(inst.fmu).items()
    }
    kind = cfg.study_kind()
    units.update(getattr(kind, "signal_units", {}))
    signals = list(getattr(kind, "report_signals", ()))
    report = dict(config.get("report") or {}, units=units, signals=signals)
    report.update(metrics=dict(getattr(kind, "metric_labels", {})))
    if kind is not None and kind.ranking_columns is not None:
        report.update(ranking=list(kind.ranking_columns))
    return dict(config, report=report)
