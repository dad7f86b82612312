"""``robocosim study``: the command line of the step-size study engine.

Flags override the keys of ``--config FILE``; the resolved configuration is written into the study
folder as ``config.json``, so ``robocosim study --config DIR/config.json`` repeats a study (and,
with its cache, returns at once).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import threading

from orchestration.cli.common import flags
from orchestration.cosim.control import SIGNALS
from orchestration.cosim.grid import step_text

__all__ = ["add_study_parser", "run_study", "config_from_args"]


def add_study_parser(subparsers) -> None:
    """Register the ``study`` subcommand on ``subparsers`` (argparse sub-parsers action)."""
    p = subparsers.add_parser(
        "study",
        parents=[
            flags("--system", "--fmu-dir", "--preset", "--stop-time", "--progress", configured=True)
        ],
        help="step-size sensitivity study: sweep steps x schemes x extrapolation x "
        "parameters, in parallel, with metrics, stability limits and a report",
    )
    p.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="study description (.toml or .json); flags override its keys",
    )
    _sweep_flags(p)
    _engine_flags(p)
    p.set_defaults(func=run_study)


def _sweep_flags(p) -> None:
    """What the study sweeps."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--steps",
        default=None,
        metavar="H1,H2,...",
        help="communication steps, s (exact decimals or fractions p/q; each must fit "
        "the stop time)",
    )
    g.add_argument(
        "--step-range",
        default=None,
        metavar="LO:HI:N",
        help="N steps geometric from LO to HI, s, snapped to steps that fit the stop "
        "time (default 1e-4:5e-2:10)",
    )
    p.add_argument(
        "--schemes",
        default=None,
        metavar="S1,S2",
        help="coupling schemes (default jacobi,gauss-seidel)",
    )
    p.add_argument(
        "--extrapolation",
        default=None,
        metavar="K1,K2",
        help="input extrapolation orders, 0 hold, 1 linear, 2 quadratic (default 0,1)",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="INST.VAR=V1,V2,...",
        help="sweep a parameter, e.g. controller.w_delta=0,5000,10000,20000 "
        "(repeatable; the study crosses all)",
    )


def _engine_flags(p) -> None:
    """Where and how the study runs, and what it writes."""
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes (default: the number of cores; at most one per run)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="run on this Dask scheduler instead (needs the 'dask' extra)",
    )
    p.add_argument("--output", default=None, help="study folder (default study/)")
    p.add_argument(
        "--reference",
        default=None,
        choices=["monolithic", "finest"],
        help="compare with the monolithic solution (default for the paper system) or "
        "the finest step of the same scheme and order (default otherwise)",
    )
    p.add_argument(
        "--stability",
        action="store_true",
        default=None,
        help="also find the largest stable step per scheme and order by bisection",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=None,
        help="wall-time limit per run, s (default: 10 times the projected wall time "
        "from the runs finished so far, at least 60 s; 1 h until one has finished)",
    )
    p.add_argument(
        "--no-report", action="store_true", help="write runs.csv, runs.json and study.json only"
    )


def config_from_args(args: argparse.Namespace):
    """The :class:`~orchestration.study.config.StudyConfig` of the flags (and ``--config``)."""
    from orchestration.study.config import StudyConfig, load_config

    cfg = load_config(args.config) if args.config else StudyConfig()
    cfg.update(
        {
            "steps": args.steps,
            "step_range": args.step_range,
            "schemes": args.schemes,
            "extrapolation": args.extrapolation,
            "params": args.param or None,
            "stop_time": args.stop_time,
            "workers": args.workers,
            "scheduler": args.scheduler,
            "output": args.output,
            "reference": args.reference,
            "stability": args.stability,
            "system": args.system,
            "fmu_dir": args.fmu_dir,
            "preset": args.preset,
            "timeout": args.timeout,
        }
    )
    if cfg.system is None and cfg.kind is None:  # no system file: the paper's system
        from orchestration.paper.study import KIND

        cfg.kind = KIND
    return cfg


def _limit_text(limit) -> str:
    """A stability limit's bracket in one phrase, steps as the report writes them."""
    a, b = limit.largest_stable, limit.smallest_unstable
    if a is not None and b is not None:
        return f"{step_text(a)} s (first unstable {step_text(b)} s)"
    if a is not None:
        return f"{step_text(a)} s, the largest step tried (no step tried was unstable)"
    if b is not None:
        return f"none (unstable down to the smallest step tried, {step_text(b)} s)"
    return "none (no run finished)"


class _Interrupted(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP during a study (``signum``)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def _signals_interrupt():
    """SIGINT, SIGTERM and SIGHUP end the study as Ctrl-C does (its workers stopped, its folder
    unlocked, its cache kept); a further signal while it ends is ignored."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        for s in SIGNALS:
            signal.signal(s, signal.SIG_IGN)
        raise _Interrupted(signum)

    old = {s: signal.signal(s, handler) for s in SIGNALS}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def run_study(args: argparse.Namespace) -> int:
    """Run the study of ``args``: 0 when the study is complete (diverged and failed runs are
    results, listed on stderr); bad input raises a usage error (one line, status 2), a failing
    reference run a RuntimeError (one line, status 1)."""
    from orchestration.output.ownership import precheck
    from orchestration.study import runner

    cfg = config_from_args(args)
    precheck(cfg.output, "study")  # a folder that is not a study's: refused before any work
    cfg = runner.prepare(cfg)
    n, sets = cfg.run_count(), math.prod(len(v) for v in cfg.params.values())
    where = cfg.scheduler or f"{cfg.local_workers()} local worker process(es)"
    print(
        f"study: {n} runs ({len(cfg.resolved_steps)} steps x {len(cfg.schemes)} schemes x "
        f"{len(cfg.extrapolations)} extrapolation orders x {sets} parameter "
        f"sets), {cfg.start_time:g} .. {cfg.stop_time:g} s, reference {cfg.reference}, on {where}",
        flush=True,
    )
    try:
        with _signals_interrupt():
            result = runner.run_study(cfg, report=not args.no_report, show_progress=args.progress)
    except _Interrupted as stop:  # the workers are ended, the folder unlocked
        print(
            f"robocosim: interrupted by {signal.Signals(stop.signum).name}; the runs finished "
            f"so far are in {cfg.output}/cache, the same command resumes from them",
            file=sys.stderr,
        )
        return 128 + stop.signum
    counts = {
        s: sum(r["status"] == s for r in result.rows) for s in ("stable", "diverged", "failed")
    }
    print(
        f"done in {result.wall_time_s:.1f} s: {counts['stable']} stable, {counts['diverged']} "
        f"diverged, {counts['failed']} failed, {result.cached} from the cache; wrote "
        f"{len(result.files)} files to {cfg.output}/"
    )
    for L in result.limits:
        print(f"  largest stable step, {L.label}: {_limit_text(L)}")
    for r in result.rows:
        if r["status"] == "failed":
            print(
                f"  failed: {r['scheme']}, k = {r['extrapolation']}, "
                f"H = {step_text(r['step_exact'])} s"
                f"{', ' + str(r['params']) if r['params'] else ''}: {r['reason']}",
                file=sys.stderr,
            )
    return 0
