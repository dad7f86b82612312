"""Compiled models against the plain Python and the floor: per macro step through FMPy and through
the master, the monolithic reference, and the build from nothing, side by side in one run.

Three pairs of FMUs with the same model descriptions run the paper's Gauss-Seidel loop
(H = 1 ms, every output read at every step):

* ``plain``: ``robocosim build --pure-python`` (the models in plain Python);
* ``compiled``: ``robocosim build`` (the models and the FMU glue compiled with Cython);
* ``floor``: do-nothing C FMUs (``benchmarks/floor_fmu.c``) with the compiled pair's model
  descriptions: what the host's calls cost without any model.

Each pair runs in a raw FMPy loop (``master_overhead.raw_fmpy_loop``: preallocated ctypes
arrays, no master) and through the master (``cosimulate``, its stepping time). The monolithic
reference runs over the scenario's 80 s with the plain and the compiled models
(``ROBOCOSIM_PURE_PYTHON``). The build from nothing is ``robocosim build`` (FMI 2.0 and 3.0)
into a new folder with an empty object cache.

Targets (issue 21): plain / compiled through FMPy >= 3.5; compiled / floor through FMPy <= 3.0;
master / raw FMPy on the compiled FMUs <= 1.1; monolithic plain / compiled >= 3; build from
nothing <= 90 s. The loops run in interleaved rounds (the order rotates); each ratio is the median
of the ratios within a round.

    python benchmarks/compiled_speed.py [--seconds 1] [--rounds 5] [--quick] [--measurements-dir DIR]

``--quick``: 1 round of 0.05 s, a 1 s monolithic run, no build from nothing (a smoke run). The
record goes to ``docs/measurements/compiled_speed.md`` (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import fmpy
import record
from master_overhead import raw_fmpy_loop

from orchestration.cosim.master import cosimulate
from orchestration.paper.fmus import build_fmus
from orchestration.paper.monolithic import run_monolithic
from orchestration.paper.scenario import Scenario
from orchestration.paper.wiring import paper_system

HERE = Path(__file__).resolve().parent
H = 1e-3
TARGETS = {"plain/compiled": 3.5, "compiled/floor": 3.0, "master/raw": 1.1, "monolithic": 3.0}
BUILD_TARGET_S = 90.0


def floor_fmus(compiled_dir: Path, dest: Path) -> Path:
    """Do-nothing C FMUs with the model descriptions of the FMUs in ``compiled_dir``."""
    dest.mkdir(parents=True, exist_ok=True)
    lib = dest / "floor.so"
    include = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(
        [
            "gcc",
            "-shared",
            "-fPIC",
            "-O2",
            "-I",
            str(include),
            "-o",
            str(lib),
            str(HERE / "floor_fmu.c"),
        ],
        check=True,
    )
    for name in record.PAPER_FMUS:
        with zipfile.ZipFile(compiled_dir / f"{name}.fmu") as z:
            md = z.read("modelDescription.xml")
        with zipfile.ZipFile(dest / f"{name}.fmu", "w") as z:
            z.writestr("modelDescription.xml", md)
            z.write(lib, f"binaries/linux64/{name}.so")
    return dest


def master_loop(fmu_dir: Path, seconds: float) -> float:
    r = cosimulate(paper_system(fmu_dir), "0.001", "gauss-seidel", stop_time=seconds)
    return r.metadata["stepping_wall_time_s"]


def monolithic(stop_time: float, pure: bool) -> float:
    os.environ.pop("ROBOCOSIM_PURE_PYTHON", None)
    if pure:
        os.environ["ROBOCOSIM_PURE_PYTHON"] = "1"
    try:
        r = run_monolithic(Scenario.paper(stop_time=stop_time))
    finally:
        os.environ.pop("ROBOCOSIM_PURE_PYTHON", None)
    assert r.info["compiled"] is not pure
    return r.info["wall_time_s"]


def build_from_nothing(tmp: Path) -> float:
    """Wall time of ``robocosim build`` into a new folder with an empty object cache."""
    env = dict(os.environ, ROBOCOSIM_CACHE_DIR=str(tmp / "cache"))
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "orchestration", "build", "--fmu-dir", str(tmp / "fresh")],
        check=True,
        env=env,
        capture_output=True,
    )
    return time.perf_counter() - t0


def rounds(loops: dict, n: int) -> dict[str, list[float]]:
    names = list(loops)
    walls = {k: [] for k in names}
    for r in range(n):  # rotated order: no loop always runs first
        for k in names[r % len(names) :] + names[: r % len(names)]:
            walls[k].append(loops[k]())
    return walls


def median_ratio(walls, a: str, b: str) -> float:
    return statistics.median(x / y for x, y in zip(walls[a], walls[b]))


def measure(args, tmp: Path) -> tuple[list[list], list[record.Ratio]]:
    folders = {"plain": tmp / "plain", "compiled": tmp / "compiled"}
    build_fmus(folders["plain"], pure_python=True)
    build_fmus(folders["compiled"])
    folders["floor"] = floor_fmus(folders["compiled"], tmp / "floor")
    loops = {}
    for kind, d in folders.items():
        loops[f"raw {kind}"] = lambda d=d: raw_fmpy_loop(d, args.seconds)
        loops[f"master {kind}"] = lambda d=d: master_loop(d, args.seconds)
    walls = rounds(loops, args.rounds)
    steps = args.seconds / H
    rows = [[k, min(v) / steps * 1e6, statistics.median(v) / steps * 1e6] for k, v in walls.items()]
    mono = rounds(
        {
            "plain": lambda: monolithic(args.stop_time, True),
            "compiled": lambda: monolithic(args.stop_time, False),
        },
        args.mono_rounds,
    )
    rows += [
        [f"monolithic {k} ({args.stop_time:g} s), s", min(v), statistics.median(v)]
        for k, v in mono.items()
    ]
    ratios = [
        record.Ratio(
            "plain / compiled per macro step, raw FMPy",
            median_ratio(walls, "raw plain", "raw compiled"),
            TARGETS["plain/compiled"],
            ">=",
        ),
        record.Ratio(
            "compiled / floor per macro step, raw FMPy",
            median_ratio(walls, "raw compiled", "raw floor"),
            TARGETS["compiled/floor"],
        ),
        record.Ratio(
            "master / raw FMPy on the compiled FMUs",
            median_ratio(walls, "master compiled", "raw compiled"),
            TARGETS["master/raw"],
        ),
        record.Ratio(
            "plain / compiled through the master",
            median_ratio(walls, "master plain", "master compiled"),
        ),
        record.Ratio(
            "monolithic reference plain / compiled",
            median_ratio(mono, "plain", "compiled"),
            TARGETS["monolithic"],
            ">=",
        ),
    ]
    if not args.quick:
        build = build_from_nothing(tmp)
        rows.append(["robocosim build from nothing (FMI 2.0 and 3.0), s", build, build])
        ratios.append(record.Ratio("build from nothing / 90 s", build / BUILD_TARGET_S, 1.0))
    return rows, ratios


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="simulated time of the loops")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds of the loops")
    ap.add_argument("--stop-time", type=float, default=80.0, help="of the monolithic runs, s")
    ap.add_argument("--mono-rounds", type=int, default=2, help="interleaved monolithic rounds")
    record.add_options(ap)
    args = ap.parse_args()
    record.check_quick(args)
    if args.quick:
        args.seconds, args.rounds, args.stop_time, args.mono_rounds = 0.05, 1, 1.0, 1
    with tempfile.TemporaryDirectory(prefix="robocosim_bench_") as d:
        tempfile.tempdir = d  # FMPy's unzip folders go there, removed with it
        try:
            rows, ratios = measure(args, Path(d))
        finally:
            tempfile.tempdir = None
        shutil.rmtree(d, ignore_errors=True)
    for r in rows:
        print(f"  {r[0]:45s} best {r[1]:10.2f}  median {r[2]:10.2f}")
    for r in ratios:
        print(f"  {r.line()}")
    record.write(
        "compiled_speed",
        "Compiled models: per macro step, monolithic reference, build",
        ["loop", "best (us per macro step; s)", "median"],
        rows,
        ratios,
        args=args,
        notes=(
            "`raw`: a hand-written FMPy loop; `master`: `cosimulate`, its stepping time. `plain`: "
            "FMUs built with `--pure-python`; `compiled`: `robocosim build`; `floor`: do-nothing C "
            "FMUs with the same model descriptions. Ratios: medians of the ratios within "
            "interleaved rounds."
        ),
    )


if __name__ == "__main__":
    main()
