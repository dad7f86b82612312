"""Memory of the master's recording: peak traced allocation against the number of rows.

The master preallocates one float64 array (rows x columns) for the recorded outputs, so memory grows
linearly with the recorded rows, 8 bytes per value and nothing per row beyond that. This measures the
peak (tracemalloc, which sees NumPy's buffers) of runs of increasing length at H = 1e-4 s and, with
``--full``, the 80 s scenario at H = 1e-4 s (800 001 rows; about two minutes).

    python benchmarks/recording_memory.py [--full]
"""

from __future__ import annotations

import argparse
import tempfile
import tracemalloc
from pathlib import Path

from orchestration.fmu_build import build_fmus
from orchestration.master import cosimulate
from orchestration.system import paper_system


def peak(fmu_dir: Path, seconds: float, record=None, decimation: int = 1) -> tuple[int, int, int]:
    tracemalloc.start()
    r = cosimulate(paper_system(fmu_dir), "0.0001", stop_time=seconds, record=record,
                   decimation=decimation)
    _, top = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return len(r.signals), len(r.signals.dtype.names), top


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        fmu_dir = Path(d)
        build_fmus(fmu_dir)
        runs = [(0.5, None, 1), (1.0, None, 1), (2.0, None, 1), (2.0, ["plant.*"], 1),
                (2.0, None, 10)]
        if args.full:
            runs += [(80.0, None, 1), (80.0, None, 10)]
        print(f"{'simulated':>9} {'record':>10} {'decim.':>6} {'rows':>8} {'columns':>7} "
              f"{'peak MB':>8} {'bytes/value':>11}")
        for seconds, record, dec in runs:
            rows, cols, top = peak(fmu_dir, seconds, record, dec)
            print(f"{seconds:8.1f}s {('all' if record is None else ','.join(record)):>10} "
                  f"{dec:6d} {rows:8d} {cols:7d} {top / 1e6:8.1f} {top / (rows * cols):11.2f}")


if __name__ == "__main__":
    main()
