"""Memory of the master's recording: peak resident memory against the number of recorded rows.

The master preallocates one float64 array (rows x columns) for the recorded outputs, so memory grows
linearly with the rows, 8 bytes per value and nothing per row beyond that, up to the size at which
the recording is streamed to a temporary file instead (``master.STREAM_BYTES``); then memory stays
bounded. Each run below is a fresh process (peak RSS from getrusage); the first, 10 ms long, is the
baseline of interpreter, FMUs and buffers. ``--full`` adds the 80 s scenario at H = 1e-4 s
(800 001 rows, several minutes); ``--fine`` the 80 s scenario at H = 1e-5 s recording every output
(8 000 001 rows, about 2.8 GB of values, streamed; 15-25 minutes), whose peak must stay below 2 GB.

    python benchmarks/recording_memory.py [--full] [--fine]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = """
import json, resource, sys
from orchestration.cosim.master import cosimulate
from orchestration.system.model import paper_system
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
    from orchestration.paper.fmus import build_fmus

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--fine", action="store_true")
    args = ap.parse_args()
    import datetime
    import platform

    print(
        f"{datetime.datetime.now().isoformat(timespec='seconds')}  {platform.node()}  "
        f"Python {platform.python_version()}"
    )
    with tempfile.TemporaryDirectory() as d:
        fmu_dir = Path(d)
        build_fmus(fmu_dir)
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
        if args.fine:
            rows, cols, rss, rtf, how = run(fmu_dir, 80.0, None, 1, "0.00001")
            print(
                f"80 s at H = 1e-5 s, all outputs: {rows} rows x {cols} columns "
                f"({rows * cols * 8 / 1e9:.2f} GB of values, {how}); peak RSS "
                f"{rss / 1e9:.2f} GB (target < 2 GB: {'met' if rss < 2e9 else 'NOT met'}); "
                f"real-time factor {rtf:.3f}"
            )


if __name__ == "__main__":
    main()
