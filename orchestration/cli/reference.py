"""``robocosim reference``: the paper system as one ODE (plant and controller together, SciPy's
solve_ivp), the reference solution of the co-simulations. SciPy is imported only when it runs:
a co-simulation never needs it."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from orchestration.cli.common import OUTPUT, check_positive, flags, parse_sets
from orchestration.cli.results import write_results
from orchestration.cosim.control import RunControl
from orchestration.errors import UsageError
from orchestration.output.ownership import OutputFolder, precheck

__all__ = ["add_parser", "cmd_reference"]

#: the reference's own folder: it never replaces a co-simulation's results
DEFAULT_OUTPUT = "reference"


def add_parser(subparsers) -> None:
    """Register ``reference`` on ``subparsers`` (an argparse sub-parsers action)."""
    p = subparsers.add_parser(
        "reference",
        parents=[
            flags("--preset", "--set", "--stop-time", "--timeout"),
            flags(*OUTPUT, output=DEFAULT_OUTPUT),
        ],
        help="the monolithic reference: plant and controller as one ODE (solve_ivp)",
    )
    p.add_argument(
        "--output-interval",
        type=float,
        default=0.001,
        help="spacing of recorded rows, s, as run's at its default step (default 0.001; the "
        "solver's own steps do not depend on it)",
    )
    p.add_argument(
        "--rtol", type=float, default=1e-8, help="relative tolerance of solve_ivp (default 1e-8)"
    )
    p.add_argument(
        "--method",
        default="LSODA",
        choices=["LSODA", "Radau", "BDF"],
        help="solve_ivp's method (default LSODA)",
    )
    p.set_defaults(func=cmd_reference)


def cmd_reference(args: argparse.Namespace) -> int:
    """Run the monolithic reference of ``args``; the exit status."""
    from orchestration.paper.figures import start_painters
    from orchestration.paper.monolithic import check_fits
    from orchestration.paper.scenario import Scenario

    if args.output_interval <= 0 or not np.isfinite(args.output_interval):
        raise UsageError(f"--output-interval {args.output_interval!r} must be finite and > 0")
    check_positive("--timeout", args.timeout)
    precheck(args.output, "reference")
    scenario = Scenario.paper(args.preset, parse_sets(args.set), args.stop_time)
    check_fits(scenario, args.output_interval)  # in memory: refused before anything is written
    out = Path(args.output)
    painters = []
    try:
        with OutputFolder(out, "reference") as folder:  # checked and locked before the run
            _check_size(args, scenario, out)
            # processes that warm up matplotlib while the reference runs, then draw its figures
            painters = [] if args.no_figures else start_painters()
            return _controlled(args, scenario, folder, out, painters)
    finally:
        for w in painters:  # not used: the run raised
            w.close()


def _check_size(args: argparse.Namespace, scenario, out: Path) -> None:
    """Refuse, before the run, a reference whose results do not fit on disk (memory is checked
    by :func:`~orchestration.paper.monolithic.check_fits`)."""
    from orchestration.durable import check_free_space
    from orchestration.paper.monolithic import result_dtype, row_count

    rows = row_count(scenario.stop_time, args.output_interval) + 1  # and the stop time
    per_value = 25 if args.format == "csv" else 8
    check_free_space(
        out, rows * len(result_dtype().names or ()) * per_value, f"the results ({rows} rows)"
    )


def _controlled(
    args: argparse.Namespace, scenario, folder: OutputFolder, out: Path, painters: list
) -> int:
    """The reference under signals and ``--timeout``: stopped, nothing is written and the
    output folder stays as it was."""
    from orchestration.cosim.observers import Stopped

    def abandon(ctl: RunControl) -> None:  # the watchdog: the run does not stop
        folder.release()
        print(f"robocosim: {ctl.reason}; {out}/ was left as it was", file=sys.stderr, flush=True)

    control = RunControl(timeout=args.timeout, on_hang=abandon)
    try:
        with control:
            return _monolithic(args, scenario, folder, out, painters, lambda: control.reason)
    except Stopped as stop:
        print(
            f"robocosim: {stop.reason} at t = {stop.time:g} s; the reference was not written, "
            f"{out}/ was left as it was",
            file=sys.stderr,
        )
        return control.exit_status


def _monolithic(
    args: argparse.Namespace, scenario, folder: OutputFolder, out: Path, painters: list, stop
) -> int:
    from orchestration.paper.metrics import SETTLE_TIME_S, format_metrics, scenario_metrics
    from orchestration.paper.monolithic import result_units, run_monolithic

    print(
        f"monolithic run: preset '{scenario.preset}', 0 .. {scenario.stop_time:g} s, "
        f"solve_ivp {args.method} rtol {args.rtol:g}",
        flush=True,
    )
    wall = time.perf_counter()
    result = run_monolithic(
        scenario,
        output_interval=args.output_interval,
        rtol=args.rtol,
        method=args.method,
        stop=stop,
    )
    wall = time.perf_counter() - wall
    metrics = scenario_metrics(result.signals)
    metadata = {
        "title": f"monolithic, preset {scenario.preset}",
        "mode": "monolithic",
        "preset": scenario.preset,
        "overrides": dict(scenario.overrides),
        "stop_time_s": scenario.stop_time,
        "solver": result.info,
        "wall_time_s": wall,
        "parameters": scenario.parameters(),
        "metrics": metrics,
        "units": result_units(),
    }
    assert folder.path is not None, "the folder is open until its commit()"
    written = write_results(
        result.signals,
        folder.path,
        metadata,
        figures=not args.no_figures,
        fmt=args.format,
        figure_format=args.figure_format,
        shown_as=out,
        painters=painters,
        more_figures=lambda d: [_weights_figure(result, scenario, metadata, d, args.figure_format)],
    )
    folder.commit()
    print(
        f"done in {wall:.1f} s ({result.info['nfev']} evaluations); wrote {len(written)} files "
        f"to {out}/"
    )
    print(format_metrics(metrics))
    if scenario.stop_time < SETTLE_TIME_S:  # every window after settling is empty
        print(
            f"note: the metrics after settling cover t >= {SETTLE_TIME_S:g} s and this run ends "
            f"at {scenario.stop_time:g} s: they are nan (--stop-time {SETTLE_TIME_S:g} or more "
            f"gives them)"
        )
    return 0


def _weights_figure(result, scenario, metadata: dict, figures: Path, fmt: str) -> Path:
    """The individual weights (the paper's Fig. 12), from the reference run's states: the
    controller's weights are its state, which only the monolithic run records."""
    from controller_src import CooperativeController
    from orchestration.paper.figures import caption_from_metadata, write_weights_figure

    names = CooperativeController(scenario.controller).state_names()
    w = result.states[:, -len(names) :]
    weights = {n: w[:, k] for k, n in enumerate(names)}
    return write_weights_figure(
        result.signals["time"],
        weights,
        figures,
        metadata.get("title", ""),
        caption_from_metadata(metadata),
        fmt,
    )
