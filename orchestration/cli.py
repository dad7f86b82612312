"""Command-line interface: ``robocosim`` (also ``python -m orchestration``).

Errors in the user's input are printed as one line naming the offending item, without a traceback,
and the exit status is non-zero (2 for bad input, 1 for a failed run).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from plant_src import ParameterError

from .fmu_info import FmuFileError

__all__ = ["main", "write_results"]


class UsageError(Exception):
    """Bad command-line input."""


def _parse_sets(items: list[str]) -> dict[str, str]:
    from .scenario import parse_assignment

    out = {}
    for item in items:
        model, name, value = parse_assignment(item)
        out[f"{model}.{name}"] = value
    return out


def write_results(signals: np.ndarray, out_dir: Path, metadata: dict, figures: bool = True) -> list[Path]:
    """Write ``results.csv``, ``metadata.json`` and (optionally) the PNG figures into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    names = signals.dtype.names
    csv = out_dir / "results.csv"
    data = np.column_stack([signals[n] for n in names]) if len(signals) else np.empty((0, len(names)))
    np.savetxt(csv, data, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    meta = out_dir / "metadata.json"
    meta.write_text(json.dumps(metadata, indent=2, default=float) + "\n")
    written = [csv, meta]
    if figures and len(signals) > 1:
        from .figures import write_figures

        written += write_figures(signals, out_dir / "figures", title=metadata.get("title", ""))
    return written


def _cmd_run(args: argparse.Namespace) -> int:
    from .metrics import format_metrics, scenario_metrics
    from .monolithic import run_monolithic
    from .scenario import Scenario

    if not args.monolithic:
        raise UsageError("co-simulation through the FMUs is not available yet in this version; "
                         "use 'robocosim run --monolithic'")
    if args.output_interval <= 0 or not np.isfinite(args.output_interval):
        raise UsageError(f"--output-interval {args.output_interval!r} must be finite and > 0")
    scenario = Scenario.paper(args.preset, _parse_sets(args.set), args.stop_time)
    print(f"monolithic run: preset '{scenario.preset}', 0 .. {scenario.stop_time:g} s, "
          f"solve_ivp {args.method} rtol {args.rtol:g}", flush=True)
    wall = time.perf_counter()
    result = run_monolithic(scenario, output_interval=args.output_interval, rtol=args.rtol,
                            method=args.method)
    wall = time.perf_counter() - wall
    metrics = scenario_metrics(result.signals)
    metadata = {
        "title": f"monolithic, preset {scenario.preset}",
        "mode": "monolithic", "preset": scenario.preset, "overrides": dict(scenario.overrides),
        "stop_time_s": scenario.stop_time, "solver": result.info, "wall_time_s": wall,
        "parameters": scenario.parameters(), "metrics": metrics,
    }
    out = Path(args.output)
    written = write_results(result.signals, out, metadata, figures=not args.no_figures)
    print(f"done in {wall:.1f} s ({result.info['nfev']} evaluations); wrote {len(written)} files "
          f"to {out}/")
    print(format_metrics(metrics))
    return 0


def _cmd_build(args: argparse.Namespace) -> int:
    from .fmu_build import build_fmus
    from .fmu_info import fmus_readme, write_examples

    out = Path(args.output_dir)
    built = build_fmus(out)
    for name, path in built.items():
        print(f"built {path} ({path.stat().st_size // 1024} KiB)")
    (out / "README.md").write_text(fmus_readme(out))
    for path in write_examples(out):
        print(f"wrote {path}")
    print(f"wrote {out / 'README.md'}")
    return 0


def _cmd_inspect(args: argparse.Namespace) -> int:
    from .fmu_info import format_variables

    for i, path in enumerate(args.files):
        if i:
            print()
        print(format_variables(path))
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="robocosim", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run the paper scenario")
    run.add_argument("--monolithic", action="store_true",
                     help="plant and controller as one ODE (solve_ivp), the reference solution")
    run.add_argument("--preset", default="default", help="controller gains: default | paper-table1")
    run.add_argument("--set", action="append", default=[], metavar="MODEL.NAME=VALUE",
                     help="change a parameter, e.g. --set controller.w_delta=0 (repeatable)")
    run.add_argument("--stop-time", type=float, default=None, help="end time, s (default 80)")
    run.add_argument("--output", default="results", help="output folder (default results/)")
    run.add_argument("--output-interval", type=float, default=0.01,
                     help="spacing of recorded rows, s (default 0.01)")
    run.add_argument("--rtol", type=float, default=1e-8, help="solve_ivp rtol (default 1e-8)")
    run.add_argument("--method", default="LSODA", choices=["LSODA", "Radau", "BDF"])
    run.add_argument("--no-figures", action="store_true", help="write CSV and JSON only")
    run.set_defaults(func=_cmd_run)
    build = sub.add_parser("build", help="build RobotPlant.fmu and CooperativeController.fmu")
    build.add_argument("--output-dir", default="fmus", help="where to write the FMUs (default fmus/)")
    build.set_defaults(func=_cmd_build)
    insp = sub.add_parser("inspect", help="list an FMU's variables")
    insp.add_argument("files", nargs="+", metavar="FILE.fmu")
    insp.set_defaults(func=_cmd_inspect)
    return ap


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ParameterError, UsageError, FmuFileError) as exc:
        print(f"robocosim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("robocosim: interrupted", file=sys.stderr)
        return 130
    except (RuntimeError, FloatingPointError, OSError) as exc:  # BuildError is a RuntimeError
        print(f"robocosim: run failed: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
