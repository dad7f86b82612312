"""Memory of the master's recording: peak resident memory against the number of recorded rows.

The master preallocates one float64 array (rows x columns) for the recorded outputs, so memory grows
linearly with the rows, 8 bytes per value and nothing per row beyond that, up to the size at which
the recording is streamed to a temporary file instead (``master.STREAM_BYTES``); then memory stays
bounded. Each run below is a fresh process (peak RSS from getrusage); the first, 10 ms long, is the
baseline of interpreter, FMUs and buffers. ``--full`` adds the 80 s scenario at H = 1e-4 s
(800 001 rows, several minutes); ``--fine`` the 80 s scenario at H = 1e-5 s recording every output
(8 000 001 rows, about 2.8 GB of values, streamed; 15-25 minutes), whose peak must stay below 2 GB.

    python benchmarks/recording_memory.py [--full] [--fine] [--quick] [--measurements-dir DIR]

Ratio: RSS growth over (values x 8 B) of the largest run recording every output at every step
(target at most 1.1: 8 bytes per value, nothing per row). ``--quick``: one 0.1 s run besides the
baseline (a smoke run; far too small to measure memory). The record goes to
``docs/measurements/recording_memory.md`` (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import record as bench_record  # not `record`: main's loop has a variable of that name

CHILD = """
import json, resource, sys
from orchestration.cosim.master import cosimulate
from orchestration.paper.wiring import paper_system
seconds, record, dec = float(sys.argv[2]), json.loads(sys.argv[3]), int(sys.argv[4])
step = sys.argv[5]
r = cosimulate(paper_system(sys.argv[1]), step, stop_time=seconds, record=record,
               decimation=dec)
print(json.dumps([len(r.signals), len(r.signals.dtype.names),
                  resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
                  r.metadata["real_time_factor"], r.metadata["recording"]]))
"""


def run(fmu_dir: Path, seconds: float, record, dec: int, step: str = "0.0001"):
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            CHILD,
            str(fmu_dir),
            str(seconds),
            json.dumps(record),
            str(dec),
            step,
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--fine", action="store_true")
    bench_record.add_options(ap)
    args = ap.parse_args()
    bench_record.check_quick(args)
    if args.quick:
        args.full = args.fine = False
    import datetime
    import platform

    print(
        f"{datetime.datetime.now().isoformat(timespec='seconds')}  {platform.node()}  "
        f"Python {platform.python_version()}"
    )
    with tempfile.TemporaryDirectory() as d:
        fmu_dir = bench_record.paper_fmus(d)
        base = run(fmu_dir, 0.01, None, 1)[2]
        runs = [
            (2.0, None, 1),
            (4.0, None, 1),
            (8.0, None, 1),
            (8.0, ["plant.*"], 1),
            (8.0, None, 10),
        ]
        if args.full:
            runs += [(80.0, None, 1), (80.0, None, 10)]
        if args.quick:
            runs = [(0.1, None, 1)]
        table = []
        print(f"baseline (10 ms run): peak RSS {base / 1e6:.1f} MB")
        print(
            f"{'simulated':>9} {'record':>8} {'decim.':>6} {'rows':>8} {'columns':>7} "
            f"{'RSS growth MB':>13} {'bytes/value':>11} {'values x 8 B, MB':>16}"
        )
        for seconds, record, dec in runs:
            rows, cols, rss, _, how = run(fmu_dir, seconds, record, dec)
            grow = rss - base
            print(
                f"{seconds:8.1f}s {('all' if record is None else ','.join(record)):>8} {dec:6d} "
                f"{rows:8d} {cols:7d} {grow / 1e6:13.1f} {grow / (rows * cols):11.2f} "
                f"{rows * cols * 8 / 1e6:16.1f}  {how}"
            )
            table.append(
                [
                    f"{seconds:g} s",
                    "all" if record is None else ",".join(record),
                    dec,
                    rows,
                    cols,
                    grow / 1e6,
                    grow / (rows * cols),
                    rows * cols * 8 / 1e6,
                    how,
                ]
            )
        if args.fine:
            rows, cols, rss, rtf, how = run(fmu_dir, 80.0, None, 1, "0.00001")
            print(
                f"80 s at H = 1e-5 s, all outputs: {rows} rows x {cols} columns "
                f"({rows * cols * 8 / 1e9:.2f} GB of values, {how}); peak RSS "
                f"{rss / 1e9:.2f} GB (target < 2 GB: {'met' if rss < 2e9 else 'NOT met'}); "
                f"real-time factor {rtf:.3f}"
            )
            table.append(
                [
                    "80 s, H = 1e-5 s",
                    "all",
                    1,
                    rows,
                    cols,
                    (rss - base) / 1e6,
                    (rss - base) / (rows * cols),
                    rows * cols * 8 / 1e6,
                    how,
                ]
            )
    report(args, base, table, rss if args.fine else None)


def report(args, base: int, table: list, fine_rss: int | None) -> None:
    """Write docs/measurements/recording_memory.md and .json."""
    every = [r for r in table if r[1] == "all" and r[2] == 1 and "1e-5" not in r[0]]
    largest = max(every, key=lambda r: r[3])
    ratios = [
        bench_record.Ratio(
            f"RSS growth / (values x 8 B), {largest[0]} recording every output",
            largest[6] / 8,
            1.1,
        )
    ]
    if fine_rss is not None:
        ratios.append(
            bench_record.Ratio("peak RSS of the 80 s run at H = 1e-5 s / 2 GB", fine_rss / 2e9, 1.0)
        )
    bench_record.write(
        "recording_memory",
        "Memory of the master's recording against the recorded rows",
        [
            "simulated",
            "record",
            "decimation",
            "rows",
            "columns",
            "RSS growth (MB)",
            "bytes per value",
            "values x 8 B (MB)",
            "recording",
        ],
        table,
        ratios,
        args=args,
        notes=f"H = 1e-4 s unless stated. Each run is a fresh process (peak RSS from getrusage); "
        f"the growth is counted from a 10 ms run's peak RSS, {base / 1e6:.1f} MB (interpreter, "
        "FMUs and buffers).",
    )


if __name__ == "__main__":
    main()
