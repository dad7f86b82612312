"""Run every benchmark of the project (``make bench``) and write the index of their records.

Every ``benchmarks/*.py`` but the helpers below is a benchmark; each runs as its own process, on
the paper's FMUs built once (``$ROBOCOSIM_BENCH_FMU_DIR``), and writes ``<name>.md`` and
``<name>.json`` (``benchmarks/record.py``) into the measurements folder, ``docs/measurements``
unless given. Then ``README.md`` there lists every record of the folder: name,
date, headline ratio and its target. A benchmark that fails or writes no record is named at the
end, and the exit status is 1.

    python benchmarks/run_all.py [--quick] [--measurements-dir DIR] [--jobs N] [NAME ...]
    python benchmarks/run_all.py --index-only [--measurements-dir DIR]

``--jobs N`` runs N benchmarks at once: for ``--quick`` smoke runs only, since benchmarks running
side by side disturb each other's timings.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import record

HERE = Path(__file__).resolve().parent
#: modules of this folder that are not benchmarks
HELPERS = {"record", "run_all", "libcosim_one_step", "fmpy_one_step"}


def benchmarks() -> list[str]:
    """The names of the benchmarks, sorted."""
    return sorted(p.stem for p in HERE.glob("*.py") if p.stem not in HELPERS)


def run_one(
    name: str, args: argparse.Namespace, out: Path, env: dict, capture: bool
) -> tuple[str, float]:
    """Run one benchmark; return (failure message or "", wall time in s).

    It runs with a temporary folder of its own (``TMPDIR``), removed after it: what a benchmark
    leaves there (FMPy's unzip folders, say) does not pile up in the machine's.
    """
    before = (out / f"{name}.json").stat().st_mtime_ns if (out / f"{name}.json").exists() else 0
    cmd = [sys.executable, str(HERE / f"{name}.py")]
    if args.measurements_dir:  # else the benchmark finds the same folder ($ROBOCOSIM_... or docs/)
        cmd += ["--measurements-dir", str(out)]
    if args.quick:
        cmd.append("--quick")
    with tempfile.TemporaryDirectory(prefix=f"robocosim-bench-{name}-") as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=capture, text=True, env=dict(env, TMPDIR=tmp))
        wall = time.perf_counter() - t0
    if capture:
        print(f"===== {name} ({wall:.1f} s) =====\n{proc.stdout}{proc.stderr}", flush=True)
    if proc.returncode != 0:
        return f"{name}: exit status {proc.returncode}", wall
    path = out / f"{name}.json"
    if not path.exists() or path.stat().st_mtime_ns <= before:
        return f"{name}: wrote no {path.name}", wall
    return "", wall


def headline(data: dict) -> tuple[str, str, str]:
    """(headline ratio with its value, target, verdict) of one record."""
    if data.get("headline") is None or not data.get("ratios"):
        return "no ratio (absolute numbers)", "-", "-"
    r = data["ratios"][data["headline"]]
    value = "-" if r["value"] is None else f"{r['value']:.3g}"
    target = "none" if r["target"] is None else f"{r['compare']} {r['target']:g}"
    return f"{r['name']} = {value}", target, r["verdict"]


def write_index(out: Path) -> Path:
    """``README.md`` of the measurements folder: one row per record found there."""
    rows = []
    for path in sorted(out.glob("*.json")):
        data = json.loads(path.read_text())
        ratio, target, verdict = headline(data)
        date = data["date_utc"].replace("T", " ").replace("+00:00", " UTC")
        name = f"[{data['name']}]({data['name']}.md)" + (" (quick)" if data["quick"] else "")
        rows.append([name, date, ratio, target, verdict])
    text = [
        "# Measurements",
        "",
        "Written by the benchmarks (`make bench`, i.e. `python benchmarks/run_all.py`); do not "
        "edit by hand. Each file says when and on which machine its numbers were measured; the "
        "machines are shared and noisy, so the targets are ratios measured side by side in one "
        "run, never absolute times.",
        "",
        record.markdown_table(["benchmark", "date", "headline ratio", "target", "verdict"], rows),
        "",
    ]
    index = out / "README.md"
    index.write_text("\n".join(text))
    return index


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    record.add_options(ap)
    ap.add_argument("--jobs", type=int, default=1, help="benchmarks run at once (default 1)")
    ap.add_argument(
        "--index-only", action="store_true", help="run nothing: rewrite the index from the records"
    )
    ap.add_argument("names", nargs="*", help="only these benchmarks (default: all)")
    args = ap.parse_args(argv)
    known = benchmarks()
    unknown = [n for n in args.names if n not in known]
    if unknown:
        print(f"run_all: no benchmark {unknown[0]!r} (known: {', '.join(known)})", file=sys.stderr)
        return 2
    if args.jobs < 1:
        print(f"run_all: --jobs {args.jobs} must be >= 1", file=sys.stderr)
        return 2
    out = record.output_dir(args)
    out.mkdir(parents=True, exist_ok=True)
    if args.index_only:
        print(f"index: {write_index(out)}")
        return 0
    names = args.names or known
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="robocosim-bench-fmus-") as tmp:
        # the paper's FMUs, built once for all benchmarks (not timed by any of them)
        env = dict(os.environ, **{record.FMUS_ENV: str(record.paper_fmus(tmp))})
        with ThreadPoolExecutor(args.jobs) as pool:
            results = list(pool.map(lambda n: run_one(n, args, out, env, args.jobs > 1), names))
    total = time.perf_counter() - t0
    print("\n" + "\n".join(f"  {n:28s} {w:7.1f} s" for n, (_, w) in zip(names, results)))
    print(f"  {'all':28s} {total:7.1f} s")
    index = write_index(out)
    print(f"index: {index}")
    failed = [msg for msg, _ in results if msg]
    for msg in failed:
        print(f"run_all: {msg}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
