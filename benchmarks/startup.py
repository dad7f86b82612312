"""Start-up: a 1-step co-simulation with robocosim against libcosim and FMPy runs of the same FMUs.

All are whole processes, timed from start to exit:

* ``robocosim``: ``robocosim run --stop-time 0.001 --step 0.001 --no-figures`` on the paper system
  (the FMUs already built; it writes results.csv and metadata.json);
* ``libcosim``: ``benchmarks/libcosim_one_step.py``, libcosimpy loading the same two FMUs, wiring
  them as the paper system and taking one 1 ms step;
* ``fmpy``: ``benchmarks/fmpy_one_step.py``, a minimal FMPy script doing the same with FMPy alone.

Targets: robocosim / libcosim <= 1.5 (issue 10), robocosim / FMPy script <= 1.15 (issue 21). They
run in interleaved rounds (the order alternates); each ratio is the median of the ratios within
a round (robust to the machine's speed changing between rounds), beside the ratio of the best
times, and each process's median CPU time (user and system, all its threads: robocosim
unpacks its FMUs in threads while it starts). All run with Python's bytecode cache on (PYTHONDONTWRITEBYTECODE is removed from their environment), after two uncounted warm-up runs.

    python benchmarks/startup.py [--rounds 9] [--fmu-dir DIR] [--quick] [--measurements-dir DIR]

``--quick``: 1 round after 1 warm-up (a smoke run). The record goes to
``docs/measurements/startup.md`` (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import record
from record import cpu_model  # noqa: F401 (output_speed imports it from here)

HERE = Path(__file__).resolve().parent
TARGET = 1.5
#: issue 21: against a minimal FMPy script that steps the same FMUs once (fmpy_one_step.py)
TARGET_FMPY = 1.15


# Python's ordinary behaviour, cached bytecode: without it (PYTHONDONTWRITEBYTECODE set, as on some
# CI machines) every process recompiles robocosim's editable sources, while libcosimpy's, installed
# by pip, come compiled; the FMUs' own code is compiled at every start in both.
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def timed(cmd: list[str]) -> tuple[float, float]:
    """(wall time of ``cmd`` from process start to exit, its CPU time: user and system, with
    the processes it waited for); a failing command stops the benchmark."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    if proc.returncode != 0:
        raise SystemExit(
            f"startup: {' '.join(cmd)} failed ({proc.returncode}): "
            f"{proc.stderr.strip().splitlines()[-1:] or ''}"
        )
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=9, help="interleaved rounds (default 9)")
    ap.add_argument(
        "--fmu-dir",
        default=None,
        help="the built paper FMUs (default: build them into a temporary folder)",
    )
    record.add_options(ap)
    args = ap.parse_args()
    record.check_quick(args)
    if args.quick:
        args.rounds = 1
    if args.rounds < 1:
        print(f"startup: --rounds {args.rounds} must be >= 1", file=sys.stderr)
        sys.exit(2)
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        print("startup: libcosimpy is not installed (pip install -e '.[test]')", file=sys.stderr)
        sys.exit(2)
    with tempfile.TemporaryDirectory() as tmp:
        if args.fmu_dir is None:
            fmu_dir = record.paper_fmus(Path(tmp) / "fmus")
        else:
            fmu_dir = Path(args.fmu_dir)
            missing = [
                f
                for f in ("RobotPlant.fmu", "CooperativeController.fmu")
                if not (fmu_dir / f).is_file()
            ]
            if missing:
                print(f"startup: {fmu_dir}/{missing[0]} does not exist", file=sys.stderr)
                sys.exit(2)
        commands = {
            "robocosim": [
                sys.executable,
                "-m",
                "orchestration",
                "run",
                "--stop-time",
                "0.001",
                "--step",
                "0.001",
                "--no-figures",
                "--fmu-dir",
                str(fmu_dir),
                "--output",
                str(Path(tmp) / "results"),
            ],
            "libcosim": [sys.executable, str(HERE / "libcosim_one_step.py"), str(fmu_dir)],
            "fmpy": [sys.executable, str(HERE / "fmpy_one_step.py"), str(fmu_dir)],
        }
        python_only = [sys.executable, "-c", "pass"]
        names = list(commands)
        walls: dict[str, list[float]] = {k: [] for k in names + ["python -c pass"]}
        cpus: dict[str, list[float]] = {k: [] for k in walls}
        for _ in range(
            1 if args.quick else 2
        ):  # warm the page cache and write __pycache__; not counted
            for cmd in commands.values():
                timed(cmd)
        for r in range(args.rounds):  # alternating order: neither always runs first
            for k in names if r % 2 == 0 else names[::-1]:
                wall, cpu = timed(commands[k])
                walls[k].append(wall)
                cpus[k].append(cpu)
            wall, cpu = timed(python_only)
            walls["python -c pass"].append(wall)
            cpus["python -c pass"].append(cpu)
    ratios = [a / b for a, b in zip(walls["robocosim"], walls["libcosim"])]
    median = statistics.median(ratios)
    best = min(walls["robocosim"]) / min(walls["libcosim"])
    to_fmpy = [a / b for a, b in zip(walls["robocosim"], walls["fmpy"])]
    fmpy_median = statistics.median(to_fmpy)
    print(
        f"start-up, 1 step of 1 ms of the paper system, whole processes "
        f"({args.rounds} interleaved rounds)"
    )
    print(
        f"  {datetime.datetime.now().isoformat(timespec='seconds')}  {platform.node()}  "
        f"{cpu_model()}  Python {platform.python_version()}"
    )
    print(f"  {'':16s} {'best':>8s} {'median':>8s} {'worst':>8s} {'CPU':>8s}")
    for k, v in walls.items():
        print(
            f"  {k:16s} {min(v):7.3f}s {statistics.median(v):7.3f}s {max(v):7.3f}s "
            f"{statistics.median(cpus[k]):7.3f}s"
        )
    print(
        f"  robocosim / libcosim = {median:.2f} (median over rounds; of the bests {best:.2f}, "
        f"rounds {min(ratios):.2f} .. {max(ratios):.2f})   target <= {TARGET}"
    )
    print(f"  robocosim / minimal FMPy script = {fmpy_median:.2f}   target <= {TARGET_FMPY}")
    record.write(
        "startup",
        "Start-up: robocosim against libcosim, 1 step of 1 ms of the paper system",
        ["process", "best (s)", "median (s)", "worst (s)", "median CPU (s)"],
        [
            [k, min(v), statistics.median(v), max(v), statistics.median(cpus[k])]
            for k, v in walls.items()
        ],
        [
            record.Ratio(
                "robocosim / libcosim, median of the per-round ratios",
                median,
                TARGET,
                note=f"of the bests {best:.2f}, rounds {min(ratios):.2f} .. {max(ratios):.2f}",
            ),
            record.Ratio(
                "robocosim / minimal FMPy script, median of the per-round ratios",
                fmpy_median,
                TARGET_FMPY,
                note=f"rounds {min(to_fmpy):.2f} .. {max(to_fmpy):.2f}",
            ),
        ],
        args=args,
        notes=f"Whole processes from start to exit, {args.rounds} interleaved rounds (the order "
        "alternates), bytecode cache on, after uncounted warm-up runs. `robocosim run --stop-time "
        "0.001 --step 0.001 --no-figures` against `benchmarks/libcosim_one_step.py` (libcosimpy "
        "loading the same two FMUs, wired as the paper system, one 1 ms step). `python -c pass` "
        "is the interpreter alone; `fmpy`: `benchmarks/fmpy_one_step.py`, a minimal FMPy script "
        "(both model descriptions read, extracted, instantiated, initialized, one step, freed). "
        "CPU: user and system time of the process, all its threads (robocosim unpacks its two "
        "FMUs in threads from its start, while it reads the model descriptions).",
    )


if __name__ == "__main__":
    main()
