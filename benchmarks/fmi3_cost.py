"""Cost of one macro step through the FMI 3.0 pair against the FMI 2.0 pair, side by side.

Builds both versions of the paper's FMUs into a temporary folder, then runs the closed loop
(Gauss-Seidel, H = 1 ms) through each pair in turn, ``REPEATS`` times interleaved, and reports the
best wall time per macro step of each and their ratio (FMI 3.0 / FMI 2.0). The results are checked
to be equal bit for bit, so both sides do the same model work and differ only in the FMI layer
(FmuInstance with the FMI 2.0 calls on FMU2Slave against the FMI 3.0 calls on FMU3Slave, fmi2.c against fmi3.c).

    python benchmarks/fmi3_cost.py [--stop-time 3] [--repeats 5] [--quick] [--measurements-dir DIR]

``--quick``: 0.05 s, 1 repeat (a smoke run, not a measurement).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import record

from orchestration import cosimulate, paper_system
from orchestration.paper.fmus import build_fmus, fmu_folder

LIMIT = 1.1  # the target: one macro step through the FMI 3.0 pair within 1.1 of the FMI 2.0 pair


def _run(fmu_dir: Path, version: int, stop_time: float):
    system = paper_system(fmu_dir, fmi_version=version)
    t0 = time.perf_counter()
    result = cosimulate(system, "0.001", stop_time=stop_time)
    return time.perf_counter() - t0, result


def main() -> bool:
    """Run the comparison; True if the results are equal and the ratio within the limit."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=3.0)
    ap.add_argument("--repeats", type=int, default=5)
    record.add_options(ap)
    args = ap.parse_args()
    record.check_quick(args)
    if args.quick:
        args.stop_time, args.repeats = 0.05, 1
    with tempfile.TemporaryDirectory(prefix="robocosim-bench-") as tmp:
        d = Path(tmp)
        for version in (2, 3):
            build_fmus(fmu_folder(d, version), fmi_version=version)
        _run(d, 3, 0.05), _run(d, 2, 0.05)  # warm-up: imports, compiled code
        best = {2: float("inf"), 3: float("inf")}
        results = {}
        for _ in range(args.repeats):
            for version in (2, 3):
                seconds, results[version] = _run(d, version, args.stop_time)
                best[version] = min(best[version], seconds)
    a, b = results[2].signals, results[3].signals
    same = a.dtype == b.dtype and all(np.array_equal(a[n], b[n]) for n in a.dtype.names)
    steps = round(args.stop_time / 1e-3)
    ratio = best[3] / best[2]
    print(f"closed loop, Gauss-Seidel, H = 1 ms, {steps} macro steps, best of {args.repeats}:")
    for version in (2, 3):
        print(f"  FMI {version}.0 pair: {best[version] / steps * 1e6:8.1f} us per macro step")
    print(f"  ratio FMI 3.0 / FMI 2.0: {ratio:.3f} (limit {LIMIT}); results bit-identical: {same}")
    record.write(
        "fmi3_cost",
        "One macro step through the FMI 3.0 pair against the FMI 2.0 pair",
        ["pair", f"best of {args.repeats} (us per macro step)"],
        [[f"FMI {v}.0", best[v] / steps * 1e6] for v in (2, 3)],
        [record.Ratio("FMI 3.0 / FMI 2.0", ratio, LIMIT)],
        args=args,
        notes=f"The paper's closed loop, Gauss-Seidel, H = 1 ms, {steps} macro steps, the two "
        f"pairs interleaved; results bit-identical: {same}.",
    )
    return same and ratio <= LIMIT


if __name__ == "__main__":
    main()  # no SystemExit: run_all.py runs this with runpy
