"""Study engine: the same sweep serially (1 worker process) and in parallel (2), side by side.

A sweep of 8 runs of the paper system (H = 1/2000 and 1/1000 s x Jacobi, Gauss-Seidel x
extrapolation 0, 1; 0-6 s) plus its monolithic reference, each study into a fresh folder (no
cache), alternating serial and parallel ``repeats`` times; the best wall time of each is compared.
Also measured: the start-up of one worker process (a fresh interpreter importing the master) and
the mean wall time of one run, so the cost of a process per run can be judged. Target (issue 6):
parallel at least 1.7 times faster than serial on this 2-core machine.

    python benchmarks/study_parallel.py [--stop-time 6] [--repeats 2] [--workers 2] [--quick]
                                        [--measurements-dir DIR]

``--quick``: 2 runs of 0-0.05 s at H = 1/1000 s, 1 repeat, 1 worker start-up (a smoke run). The record goes to
``docs/measurements/study_parallel.md`` (``benchmarks/record.py``).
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

import record  # noqa: E402 (this folder is on sys.path when a benchmark runs as a script)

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


def study(
    workers: int, stop_time: float, fmu_dir: Path, out: Path, quick: bool = False
) -> tuple[float, list[dict]]:
    cfg = StudyConfig()
    cfg.update(
        {
            "fmu_dir": str(fmu_dir),
            "output": str(out),
            "stop_time": stop_time,
            "steps": "1/1000" if quick else "1/2000,1/1000",
            "schemes": "jacobi,gauss-seidel",
            "extrapolation": "0" if quick else "0,1",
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
    ap.add_argument("--fmu-dir", default=str(record.prebuilt_fmus() or ROOT / "fmus"))
    record.add_options(ap)
    args = ap.parse_args()
    record.check_quick(args)
    if args.quick:
        args.stop_time, args.repeats = 0.05, 1
    with tempfile.TemporaryDirectory(prefix="study_bench_") as tmp:
        tmp = Path(tmp)
        serial, parallel, rows = [], [], []
        for i in range(args.repeats):
            for workers, acc in ((1, serial), (args.workers, parallel)):
                wall, rs = study(
                    workers, args.stop_time, Path(args.fmu_dir), tmp / f"w{workers}_{i}", args.quick
                )
                acc.append(wall)
                rows = rs
                print(f"  repeat {i + 1}, {workers} worker(s): {wall:6.2f} s", flush=True)
        startup = worker_startup(1 if args.quick else 3)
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
    record.write(
        "study_parallel",
        "Study engine: the same sweep serially and in parallel",
        ["workers", "best wall time (s)", "all repeats (s)"],
        [
            [1, min(serial), ", ".join(f"{w:.2f}" for w in serial)],
            [args.workers, min(parallel), ", ".join(f"{w:.2f}" for w in parallel)],
        ],
        [
            record.Ratio(
                f"speed-up, best serial / best on {args.workers} workers",
                min(serial) / min(parallel),
                1.7,
                ">=",
            )
        ],
        args=args,
        notes=f"A study of {len(runs)} runs of the paper system (0-{args.stop_time:g} s, H = "
        + (
            "1/1000 s x Jacobi, Gauss-Seidel x extrapolation 0"
            if args.quick
            else "1/2000 and 1/1000 s x Jacobi, Gauss-Seidel x extrapolation 0, 1"
        )
        + ") plus its monolithic "
        f"reference, each into a fresh folder (no cache), alternating serial and parallel "
        f"{args.repeats} times; {len(bad)} runs not stable. A worker process starts in "
        f"{startup:.2f} s; one run takes {per_run:.2f} s on average (the master's wall time, in "
        "a parallel study).",
    )


if __name__ == "__main__":
    main()
