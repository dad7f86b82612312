"""``robocosim adaptive``: co-simulation with error-controlled communication steps (step
doubling with rollback; every FMU must be able to get and set its state)."""

from __future__ import annotations

import argparse

from orchestration.cli.common import COSIM, OUTPUT, flags, pause_collection
from orchestration.cli.cosim import CosimRun, announce, prepare, report, unpack_ahead
from orchestration.cli.results import write_trials

__all__ = ["add_parser", "cmd_adaptive"]

#: the adaptive run's own folder (a fixed-step run's is results/)
DEFAULT_OUTPUT = "results-adaptive"

#: the bar of an adaptive run: the share of the run's time done (the steps are not known before)
PROGRESS_FORMAT = "{l_bar}{bar}| {elapsed} elapsed, {remaining} left"


def add_parser(subparsers) -> None:
    """Register ``adaptive`` on ``subparsers`` (an argparse sub-parsers action)."""
    p = subparsers.add_parser(
        "adaptive",
        parents=[flags(*COSIM), flags(*OUTPUT, output=DEFAULT_OUTPUT)],
        help="co-simulate with error-controlled communication steps: step doubling with "
        "rollback (needs FMU state support in every FMU)",
    )
    p.add_argument(
        "--rtol",
        type=float,
        default=1e-3,
        help="relative tolerance of the step's error estimate (default 1e-3)",
    )
    p.add_argument(
        "--atol",
        type=float,
        default=1e-4,
        help="absolute tolerance in the error signals' units (default 1e-4)",
    )
    p.add_argument(
        "--min-step",
        default="1e-5",
        metavar="H0",
        help="smallest step, s; every step is a multiple of it (default 1e-5)",
    )
    p.add_argument(
        "--max-step", default="0.01", metavar="H1", help="largest step, s (default 0.01)"
    )
    p.add_argument(
        "--initial-step",
        default=None,
        metavar="H",
        help="first step tried, s (default: the minimum step)",
    )
    p.add_argument(
        "--error-signal",
        action="append",
        default=[],
        metavar="PATTERN",
        help="output whose error controls the step (repeatable; default: the system's "
        "error_signals, for the paper system F_n and x_D, y_D, z_D)",
    )
    p.set_defaults(func=cmd_adaptive)


def _split_trials(meta: dict) -> list:
    """The per-trial log goes to its own CSV, ``adaptive_steps.csv``."""
    a = meta["adaptive"] = dict(meta["adaptive"])
    trials = a.pop("log")
    return [lambda folder: write_trials(folder / "adaptive_steps.csv", trials)]


def cmd_adaptive(args: argparse.Namespace) -> int:
    """Run the adaptive co-simulation of ``args``; the exit status."""
    pause_collection()  # until the run steps (CosimRun)
    unpack_ahead(args)  # while the master is imported and the system read
    from orchestration.cosim.adaptive import check_adaptive, cosimulate_adaptive

    resolved, scheme, order, title = prepare(args, kind="adaptive")
    options = dict(
        scheme=scheme,
        stop_time=args.stop_time,
        record=args.record or None,
        order=order,
        rtol=args.rtol,
        atol=args.atol,
        min_step=args.min_step,
        max_step=args.max_step,
        initial_step=args.initial_step,
        error_signals=args.error_signal or None,
    )
    check_adaptive(
        resolved, **options
    )  # bad steps or tolerances: one line, before the announcement

    def simulate(control, progress):
        return cosimulate_adaptive(resolved, **options, progress=progress, control=control)

    step_text = f"adaptive H {args.min_step} .. {args.max_step} s"
    run = CosimRun(
        args, f"{title}, {step_text}, {scheme.value}", split=_split_trials, kind="adaptive"
    )
    run.announcement = lambda: announce(resolved, f"adaptive step, {scheme.value}")
    result, written, *ends = run.run(simulate, PROGRESS_FORMAT)
    status = report(run.out, result, *ends)
    if status is not None:
        return status
    m = result.metadata
    a = m["adaptive"]
    print(
        f"done: {a['accepted']} steps accepted, {a['rejected']} rejected ({a['trials']} "
        f"trials, each a step H and two of H/2 from its restored start: {a['rollbacks']} "
        f"state restores; H {a['smallest_accepted_step_s']:.3g} .. "
        f"{a['largest_accepted_step_s']:.3g} s; doStep calls "
        f"{sum(m['do_step_calls'].values())}) in {m['wall_time_s']:.1f} s; wrote "
        f"{len(written)} files to {run.out}/"
    )
    return 0
