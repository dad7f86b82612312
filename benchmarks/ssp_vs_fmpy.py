"""This master against FMPy's own SSP simulator on the same archive and grid (Jacobi, 1 ms).

Both wall times include unzipping, instantiation and freeing; best of 3, interleaved.

    python benchmarks/ssp_vs_fmpy.py [--seconds 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from fmpy.ssp.simulation import simulate_ssp

from orchestration.cosim.master import cosimulate
from orchestration.paper.fmus import build_fmus
from orchestration.paper.wiring import paper_system
from orchestration.system.ssp import export_ssp, load_ssp


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0)
    args = ap.parse_args()
    T, H = args.seconds, 1e-3
    with tempfile.TemporaryDirectory() as d:
        build_fmus(Path(d))
        ssp = export_ssp(paper_system(Path(d)), Path(d) / "paper.ssp", "paper")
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


if __name__ == "__main__":
    main()
