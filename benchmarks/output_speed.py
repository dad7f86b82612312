"""Output speed: a whole default ``robocosim run`` (80 s, H = 1 ms, all outputs, figures) against
the stepping time it reports.

Each round runs the command as a whole process, timed from start to exit, and reads
``stepping_wall_time_s`` (the co-simulation loop alone) from the run's ``metadata.json``; the ratio
whole / stepping is the cost of everything else (start-up, results file, metadata, figures).
Target (issue 13): ratio <= 1.3. The ratio is the median of the rounds' ratios (robust to the
machine's speed changing between rounds); the times printed are medians too.

    python benchmarks/output_speed.py [--rounds 3] [--stop-time S] [--format csv|npz|parquet]
                                      [--fmu-dir DIR] [--no-figures]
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

from startup import (
    cpu_model,  # this folder is on sys.path when a benchmark runs as a script
)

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
    ap.add_argument("--fmu-dir", default=str(HERE.parent / "fmus"))
    ap.add_argument("--no-figures", action="store_true")
    args = ap.parse_args(argv)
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
