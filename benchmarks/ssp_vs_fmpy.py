"""This master against FMPy's own SSP simulator on the same archive and grid (Jacobi, 1 ms).

Both wall times include unzipping, instantiation and freeing; best of 3, interleaved.

    python benchmarks/ssp_vs_fmpy.py [--seconds 2] [--quick] [--measurements-dir DIR]

``--quick``: 0.05 s (a smoke run). The record goes to ``docs/measurements/ssp_vs_fmpy.md``
(``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import record
from fmpy.ssp.simulation import simulate_ssp

from orchestration.cosim.master import cosimulate
from orchestration.paper.wiring import paper_system
from orchestration.system.ssp import export_ssp, load_ssp


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0)
    record.add_options(ap)
    args = ap.parse_args()
    record.check_quick(args)
    if args.quick:
        args.seconds = 0.05
    T, H = args.seconds, 1e-3
    with tempfile.TemporaryDirectory() as d:
        ssp = export_ssp(paper_system(record.paper_fmus(d)), Path(d) / "paper.ssp", "paper")
        ours, theirs = [], []
        for _ in range(3):
            t = time.perf_counter()
            cosimulate(load_ssp(ssp), "0.001", "jacobi", stop_time=T, initial_exchange=False)
            ours.append(time.perf_counter() - t)
            t = time.perf_counter()
            simulate_ssp(str(ssp), stop_time=T, step_size=H)
            theirs.append(time.perf_counter() - t)
    n = T / H
    a, b = min(ours) / n * 1e6, min(theirs) / n * 1e6
    print(f"Jacobi, H = 1 ms, {T:g} s of the paper system from one SSP archive (best of 3)")
    print(f"  robocosim master        {a:8.1f} us per macro step")
    print(f"  fmpy simulate_ssp       {b:8.1f} us per macro step")
    print(f"  speed-up                {b / a:8.2f} x")
    record.write(
        "ssp_vs_fmpy",
        "robocosim against FMPy's SSP simulator on the same archive",
        ["simulator", "best of 3 (us per macro step)"],
        [["robocosim master", a], ["fmpy simulate_ssp", b]],
        [record.Ratio("fmpy simulate_ssp / robocosim master (speed-up)", b / a)],
        args=args,
        notes=f"Jacobi, H = 1 ms, {T:g} s of the paper system from one SSP archive; both wall "
        "times include unzipping, instantiation and freeing; best of 3, interleaved.",
    )


if __name__ == "__main__":
    main()
