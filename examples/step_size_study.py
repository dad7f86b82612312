"""A step-size study of the paper system from Python: Gauss-Seidel and Jacobi at three
communication steps, each run against the monolithic reference; prints the maximum force
difference per run and the observed order, and writes the study folder (``runs.csv``,
``report.md`` with its plots).

    python examples/step_size_study.py [OUTPUT] [--stop-time S] [--steps 1/2000,1/1000,1/500]
                                       [--workers N] [--fmu-dir DIR]

The same study on the command line:

    robocosim study --steps 1/2000,1/1000,1/500 --extrapolation 0 --stop-time 2 --output OUTPUT
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from orchestration.paper.study import KIND  # the paper's system, its reference and metrics
from orchestration.study import StudyConfig, prepare, run_study
from orchestration.study.config import parse_step_list


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("output", nargs="?", default="study-example", type=Path)
    ap.add_argument("--stop-time", type=float, default=2.0, help="s")
    ap.add_argument("--steps", default="1/2000,1/1000,1/500", help="communication steps, s")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--fmu-dir", default="fmus", type=Path, help="built there if missing")
    args = ap.parse_args(argv)

    cfg = StudyConfig(
        kind=KIND,
        steps=parse_step_list(args.steps),  # exact fractions: every step fits the stop time
        schemes=["gauss-seidel", "jacobi"],
        extrapolations=[0],
        stop_time=args.stop_time,
        workers=args.workers,
        output=args.output,
        fmu_dir=args.fmu_dir,
    )
    result = run_study(prepare(cfg), stream=sys.stdout)

    print(f"{'scheme':<13} {'H [ms]':>7} {'status':<9} {'max |dF_n| [N]':>15} {'order':>6}")
    for row in sorted(result.rows, key=lambda r: (r["scheme"], r["step"])):
        order = row.get("observed_order")  # against the next finer step
        print(
            f"{row['scheme']:<13} {row['step'] * 1e3:7.3f} {row['status']:<9} "
            f"{row['ref_max_force_diff']:15.5f} "
            f"{'' if order is None or math.isnan(order) else f'{order:6.2f}'}"
        )
    print(f"{len(result.rows)} runs in {result.wall_time_s:.1f} s; files in {args.output}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
