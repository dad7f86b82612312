"""Study engine: the same sweep serially (1 worker process) and in parallel (2), side by side.

A sweep of 8 runs of the paper system (H = 1/2000 and 1/1000 s x Jacobi, Gauss-Seidel x
extrapolation 0, 1; 0-6 s) plus its monolithic reference, each study into a fresh folder (no
cache), alternating serial and parallel ``repeats`` times; the best wall time of each is compared.
Also measured: the start-up of one worker process (a fresh interpreter importing the master) and
the mean wall time of one run, so the cost of a process per run can be judged. Target (issue 6):
parallel at least 1.7 times faster than serial on this 2-core machine.

    python benchmarks/study_parallel.py [--stop-time 6] [--repeats 2] [--workers 2]
"""

from __future__ import annotations

import argparse
import io
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from orchestration.paper.study import KIND  # noqa: E402
from orchestration.study import StudyConfig, prepare, run_study  # noqa: E402
from orchestration.study.execute import Task, WorkerProcess  # noqa: E402


def worker_startup(n: int = 3) -> float:
    """Mean time, s, from starting a worker process until it answers (a failing no-op task)."""
    times = []
    for _ in range(n):
        t = time.perf_counter()
        w = WorkerProcess()
        w.send(
            Task(
                kind="monolithic",
                system={"preset": "no-such-preset"},
                params={},
                stop_time=1.0,
                reference_interval=0.1,
                reference_rtol=1e-6,
                metrics={},
                plot_rows=10,
                study_kind=KIND.ref,
            ),
            {},
        )
        w.receive()
        times.append(time.perf_counter() - t)
        w.close()
    return statistics.mean(times)


def study(workers: int, stop_time: float, fmu_dir: Path, out: Path) -> tuple[float, list[dict]]:
    cfg = StudyConfig()
    cfg.update(
        {
            "fmu_dir": str(fmu_dir),
            "output": str(out),
            "stop_time": stop_time,
            "steps": "1/2000,1/1000",
            "schemes": "jacobi,gauss-seidel",
            "extrapolation": "0,1",
            "workers": workers,
            "kind": KIND,
        }
    )
    prepare(cfg)
    t = time.perf_counter()
    res = run_study(cfg, stream=io.StringIO(), report=False)
    return time.perf_counter() - t, res.rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=6.0, help="s (default 6)")
    ap.add_argument("--repeats", type=int, default=2, help="alternations (default 2)")
    ap.add_argument("--workers", type=int, default=2, help="parallel workers (default 2)")
    ap.add_argument("--fmu-dir", default=str(ROOT / "fmus"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="study_bench_") as tmp:
        tmp = Path(tmp)
        serial, parallel, rows = [], [], []
        for i in range(args.repeats):
            for workers, acc in ((1, serial), (args.workers, parallel)):
                wall, rs = study(
                    workers, args.stop_time, Path(args.fmu_dir), tmp / f"w{workers}_{i}"
                )
                acc.append(wall)
                rows = rs
                print(f"  repeat {i + 1}, {workers} worker(s): {wall:6.2f} s", flush=True)
        startup = worker_startup()
    runs = [r for r in rows]
    per_run = statistics.mean(r["wall_time_s"] for r in runs)
    bad = [r for r in runs if r["status"] != "stable"]
    print(
        f"study of {len(runs)} runs (0-{args.stop_time:g} s, H = 1/2000 and 1/1000 s) plus the "
        f"monolithic reference; {len(bad)} not stable"
    )
    print("| workers | best wall time [s] |")
    print("|---|---|")
    print(f"| 1 | {min(serial):.2f} |")
    print(f"| {args.workers} | {min(parallel):.2f} |")
    print(f"speedup {min(serial) / min(parallel):.2f}x (target >= 1.7x)")
    print(
        f"worker process start-up {startup:.2f} s; one run {per_run:.2f} s on average "
        f"(the master's wall time, in a parallel study)"
    )


if __name__ == "__main__":
    main()
