"""``robocosim run``: co-simulation with a fixed communication step."""

from __future__ import annotations

import argparse

from orchestration.cli.common import COSIM, OUTPUT, flags, parse_rates, pause_collection
from orchestration.cli.cosim import CosimRun, all_units, announce, prepare, report, unpack_ahead

__all__ = ["add_parser", "cmd_run"]


def add_parser(subparsers) -> None:
    """Register ``run`` on ``subparsers`` (an argparse sub-parsers action)."""
    p = subparsers.add_parser(
        "run",
        parents=[flags(*COSIM), flags(*OUTPUT)],
        help="co-simulate the paper system (or --system FILE) through its FMUs with a fixed "
        "communication step",
    )
    p.add_argument(
        "--step",
        default="0.001",
        help="communication step H, s; exact decimals or fractions like 1/60 (default 0.001)",
    )
    p.add_argument(
        "--extrapolation",
        type=int,
        default=0,
        choices=[0, 1, 2],
        help="default input extrapolation order over a step: 0 hold, 1 linear, "
        "2 quadratic (needs input-rate ports; default 0)",
    )
    p.add_argument(
        "--rate",
        action="append",
        default=[],
        metavar="INSTANCE=K",
        help="instance steps K base steps at a time, e.g. controller=2: 2 ms at --step 0.001 "
        "(repeatable; default 1, every base step)",
    )
    p.add_argument(
        "--decimation",
        type=int,
        default=1,
        help="record every K-th communication point (default 1)",
    )
    p.set_defaults(func=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    """Run the co-simulation of ``args``; the exit status."""
    pause_collection()  # until the run steps (CosimRun)
    from orchestration.cosim.grid import parse_step, step_text, time_grid

    step = parse_step(args.step)  # a bad step is one line before anything is printed
    rates = parse_rates(args.rate)
    unpack_ahead(args)  # while the master is imported and the system read
    from orchestration.cosim.master import cosimulate

    resolved, scheme, order, title = prepare(args, rates)
    stop = resolved.stop_time() if args.stop_time is None else args.stop_time
    # a step or rate that does not fit the interval: one line, before the announcement
    time_grid(0.0, stop, step, {n: i.instance.rate for n, i in resolved.infos.items()})

    def simulate(control, progress):
        return cosimulate(
            resolved,
            args.step,
            scheme,
            args.stop_time,
            record=args.record or None,
            decimation=args.decimation,
            order=order,
            progress=progress,
            extrapolation=args.extrapolation,
            control=control,
        )

    rows = None  # the FMUs' default experiment: 80 s for the paper's system
    if args.stop_time is not None:
        rows = int(args.stop_time / float(step)) // max(args.decimation, 1) + 1
    # a multirate run's title names the instances that step slower: "controller at 0.002 s"
    slower = "".join(f", {n} at {step_text(k * step)} s" for n, k in rates.items() if k != 1)
    run = CosimRun(args, f"{title}, H = {step_text(step)} s{slower}, {scheme.value}", rows=rows)
    run.units = all_units(resolved)
    run.announcement = lambda: announce(resolved, f"step {step_text(step)} s, {scheme.value}")
    result, written, *ends = run.run(simulate)
    status = report(run.out, result, *ends)
    if status is not None:
        return status
    m = result.metadata
    print(
        f"done: {m['base_steps']} steps in {m['wall_time_s']:.1f} s (real-time factor "
        f"{m['real_time_factor']:.1f}: simulated s per wall-clock s); wrote {len(written)} files "
        f"to {run.out}/"
    )
    return 0
