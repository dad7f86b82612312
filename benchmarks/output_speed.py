"""Output speed: a whole default ``robocosim run`` (80 s, H = 1 ms, all outputs, figures) against
the stepping time it reports.

Each round runs the command as a whole process, timed from start to exit, and reads
``stepping_wall_time_s`` (the co-simulation loop alone) from the run's ``metadata.json``; the ratio
whole / stepping is the cost of everything else (start-up, results file, metadata, figures).
Target (issue 13): ratio <= 1.3. The ratio is the median of the rounds' ratios (robust to the
machine's speed changing between rounds); the times printed are medians too.

    python benchmarks/output_speed.py [--rounds 3] [--stop-time S] [--format csv|npz|parquet]
                                      [--fmu-dir DIR] [--no-figures] [--quick]
                                      [--measurements-dir DIR]

``--quick``: 1 round of 0.1 s without figures (a smoke run). The record goes to
``docs/measurements/output_speed.md`` (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import record  # this folder is on sys.path when a benchmark runs as a script
from startup import cpu_model

HERE = Path(__file__).resolve().parent
TARGET = 1.3
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def one_round(args: argparse.Namespace, out: Path) -> tuple[float, float, int]:
    """(whole command's wall time, its stepping time, bytes written) of one run."""
    cmd = [
        sys.executable,
        "-m",
        "orchestration",
        "run",
        "--output",
        str(out),
        "--fmu-dir",
        args.fmu_dir,
    ]
    if args.format != "csv":
        cmd += ["--format", args.format]
    if args.stop_time is not None:
        cmd += ["--stop-time", str(args.stop_time)]
    if args.no_figures:
        cmd.append("--no-figures")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=ENV)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(
            f"output_speed: {' '.join(cmd)} failed ({proc.returncode}): "
            f"{proc.stderr.strip().splitlines()[-1:] or ''}"
        )
    meta = json.loads((out / "metadata.json").read_text())
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    return wall, meta["stepping_wall_time_s"], size


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument(
        "--stop-time", type=float, default=None, help="default: the FMUs' default experiment, 80 s"
    )
    ap.add_argument("--format", default="csv", choices=["csv", "npz", "parquet"])
    ap.add_argument("--fmu-dir", default=str(record.prebuilt_fmus() or HERE.parent / "fmus"))
    ap.add_argument("--no-figures", action="store_true")
    record.add_options(ap)
    args = ap.parse_args(argv)
    record.check_quick(args)
    if args.quick:
        args.rounds, args.stop_time, args.no_figures = 1, 0.1, True
    walls, steps, ratios = [], [], []
    with tempfile.TemporaryDirectory(prefix="robocosim-output-speed-") as tmp:
        # build the FMUs first if needed (not timed)
        subprocess.run(
            [
                sys.executable,
                "-m",
                "orchestration",
                "run",
                "--stop-time",
                "0.001",
                "--no-figures",
                "--fmu-dir",
                args.fmu_dir,
                "--output",
                str(Path(tmp) / "warm-up"),
            ],
            check=True,
            capture_output=True,
            env=ENV,
        )
        for i in range(args.rounds):
            wall, step, size = one_round(args, Path(tmp) / f"r{i}")
            walls.append(wall)
            steps.append(step)
            ratios.append(wall / step)
            print(
                f"  round {i + 1}: whole {wall:6.2f} s, stepping {step:6.2f} s, ratio "
                f"{wall / step:5.2f}, outputs {size / 1e6:.1f} MB",
                flush=True,
            )
    ratio = statistics.median(ratios)
    what = (
        f"robocosim run{'' if args.stop_time is None else f' --stop-time {args.stop_time:g}'}"
        f" --format {args.format}{' --no-figures' if args.no_figures else ''}"
    )
    print(f"output speed, {what} ({args.rounds} rounds, medians):")
    print(
        f"  {datetime.datetime.now().isoformat(timespec='seconds')}  {platform.node()}  "
        f"{cpu_model()}  {os.cpu_count()} cores  Python {platform.python_version()}"
    )
    print(
        f"  whole command {statistics.median(walls):.2f} s, stepping "
        f"{statistics.median(steps):.2f} s, everything else "
        f"{statistics.median(w - s for w, s in zip(walls, steps)):.2f} s"
    )
    print(
        f"  whole / stepping = {ratio:.2f} (target <= {TARGET}): "
        f"{'met' if ratio <= TARGET else 'NOT met'}"
    )
    record.write(
        "output_speed",
        f"Output speed: {what}",
        ["", "whole command (s)", "stepping (s)", "everything else (s)", "whole / stepping"],
        [[f"round {i + 1}", w, s, w - s, w / s] for i, (w, s) in enumerate(zip(walls, steps))]
        + [
            [
                "median",
                statistics.median(walls),
                statistics.median(steps),
                statistics.median(w - s for w, s in zip(walls, steps)),
                ratio,
            ]
        ],
        [record.Ratio("whole / stepping, median of the rounds", ratio, TARGET)],
        args=args,
        notes="Each round runs the command as a whole process, timed from start to exit, and "
        "reads `stepping_wall_time_s` (the co-simulation loop alone) from its `metadata.json`; "
        "the ratio is the cost of everything else (start-up, results file, metadata, figures).",
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
