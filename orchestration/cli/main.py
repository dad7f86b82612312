"""Command-line interface: ``robocosim`` (also ``python -m orchestration``).

Errors in the user's input are printed as one line naming the offending item, without a traceback,
and the exit status is non-zero (2 for bad input, 1 for a failed run).
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from orchestration.cosim.control import RunControl
from orchestration.errors import FmuFileError, FormatUnavailable, InputError, UsageError
from orchestration.output.folder import RunFolder
from orchestration.system.files import load_system_file
from plant_src.parameters import ParameterError


def _parse_sets(items: list[str]) -> dict[str, str]:
    from orchestration.paper.scenario import parse_assignment

    out = {}
    for item in items:
        model, name, value = parse_assignment(item)
        out[f"{model}.{name}"] = value
    return out


def write_results(
    signals: np.ndarray,
    out_dir: Path,
    metadata: dict,
    figures: bool = True,
    fmt: str = "csv",
    figure_format: str = "png",
    shown_as: Path | None = None,
) -> list[Path]:
    """Write ``results.<fmt>`` (csv, npz or parquet), ``metadata.json`` and (optionally) the
    figures (``figure_format``: png, pdf or svg) into ``out_dir``; print their sizes, naming the
    folder ``shown_as`` (default ``out_dir``: a run writes into a new folder that then replaces
    the output folder)."""
    from orchestration.output.tables import write_table

    out_dir.mkdir(parents=True, exist_ok=True)
    names = signals.dtype.names
    meta = out_dir / "metadata.json"
    metadata = dict(metadata, results_file=f"results.{fmt}")
    meta.write_text(json.dumps(metadata, indent=2, default=float) + "\n")
    tables: list[Path] = []

    def table() -> None:
        tables.append(write_table(signals, out_dir, fmt))

    figs: list[Path] = []
    if figures and len(signals) > 1:
        from orchestration.paper.figures import (
            REQUIRED,
            caption_from_metadata,
            write_figures,
        )

        if {f for fields in REQUIRED.values() for f in fields} <= set(names):
            # a child process draws a share of the figures while this one writes the table
            figs = write_figures(
                signals,
                out_dir / "figures",
                title=metadata.get("title", ""),
                caption=caption_from_metadata(metadata),
                fmt=figure_format,
                processes=2,
                meanwhile=table,
            )
    if not tables:
        table()
    written = [tables[0], meta]
    sizes = [f"{p.name} {_size(p.stat().st_size)}" for p in written]
    if figs:
        sizes.append(
            f"{len(figs)} figures ({figure_format}) {_size(sum(p.stat().st_size for p in figs))}"
        )
    print(f"outputs in {shown_as or out_dir}/: {', '.join(sizes)}", flush=True)
    return written + figs


def _size(n: int) -> str:
    """Bytes in B, kB, MB or GB (powers of 1000)."""
    if n < 1000:
        return f"{n} B"
    for unit in ("kB", "MB", "GB"):
        n /= 1000
        if n < 1000 or unit == "GB":
            return f"{n:.1f} {unit}"
    raise AssertionError


def _ensure_fmus(fmu_dir: Path) -> None:
    """Build the paper's FMUs into ``fmu_dir`` if they are missing or older than the sources."""
    from orchestration.paper.fmus import ensure_fmus

    ensure_fmus(fmu_dir, lambda text: print(text, flush=True))


def _parse_rates(items: list[str]) -> dict[str, int]:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            k = int(value)
        except ValueError:
            k = 0
        if not sep or k < 1:
            raise UsageError(f"--rate '{item}' must be instance=k with an integer k >= 1")
        out[name.strip()] = k
    return out


class _Progress:
    """A one-line progress bar on stderr (only when attached to a terminal)."""

    def __init__(self) -> None:
        self.start = time.perf_counter()

    def __call__(self, done: int, total: int) -> None:
        frac = done / total
        elapsed = time.perf_counter() - self.start
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r[{bar:30s}] {100 * frac:5.1f} %  {elapsed:6.1f} s, {eta:6.1f} s left")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _cmd_export_ssp(args: argparse.Namespace) -> int:
    from orchestration.paper.wiring import paper_system
    from orchestration.system.ssp import export_ssp

    if args.system:
        system = load_system_file(args.system)
        for k, v in _parse_sets(args.set).items():
            system.set(k, v)
    else:
        fmu_dir = Path(args.fmu_dir)
        _ensure_fmus(fmu_dir)
        system = paper_system(fmu_dir, args.preset, _parse_sets(args.set))
    out = export_ssp(system, args.file, Path(args.file).stem)
    print(
        f"wrote {out} ({out.stat().st_size // 1024} KiB, {len(system.instances)} components, "
        f"{len(system.connections)} connections)"
    )
    return 0


def _cmd_cosim(args: argparse.Namespace) -> int:
    from orchestration.cosim.master import cosimulate
    from orchestration.cosim.plan import Scheme, algebraic_loop_warnings
    from orchestration.errors import CoSimError
    from orchestration.paper.wiring import paper_system

    sets = _parse_sets(args.set)
    if args.system:
        system = load_system_file(args.system)
        for k, v in sets.items():
            system.set(k, v)
        title = f"co-simulation of {args.system}"
    else:
        fmu_dir = Path(args.fmu_dir)
        _ensure_fmus(fmu_dir)
        system = paper_system(fmu_dir, args.preset, sets)
        title = f"co-simulation, preset {args.preset}"
    for name, k in _parse_rates(args.rate).items():
        system.instance(name).rate = k
    resolved = system.resolve()
    scheme = Scheme.parse(args.scheme)
    progress = _Progress() if sys.stderr.isatty() else None
    if args.adaptive and args.step is not None:
        raise UsageError(
            "--step applies to fixed steps; with --adaptive give --min-step, "
            "--max-step (and --initial-step)"
        )
    step = "0.001" if args.step is None else args.step
    if not args.adaptive:
        from orchestration.cosim.grid import parse_step

        parse_step(step)  # a bad step is one line before anything is printed
    if args.stop_time is not None and not (np.isfinite(args.stop_time) and args.stop_time > 0):
        raise UsageError(f"--stop-time {args.stop_time!r} must be finite and > 0 s")
    for w in algebraic_loop_warnings(
        resolved, scheme, args.order and [s.strip() for s in args.order.split(",")]
    ):
        print(f"robocosim: warning: {w}", file=sys.stderr)
    print(
        f"co-simulation: {len(resolved.infos)} instances, "
        f"{'adaptive step' if args.adaptive else f'step {step} s'}, {scheme.value}",
        flush=True,
    )
    if resolved.start_inputs:
        print(
            f"note: unconnected inputs at their start values: {', '.join(resolved.start_inputs)}",
            flush=True,
        )
    out = Path(args.output)
    adaptive = None
    if args.adaptive:
        from orchestration.cosim.adaptive import cosimulate_adaptive

        if args.decimation != 1:
            raise UsageError("--decimation applies to fixed steps, not --adaptive")
        if args.extrapolation:
            raise UsageError(
                f"--adaptive holds inputs over a step: --extrapolation "
                f"{args.extrapolation} is not supported with it"
            )
        adaptive = dict(
            rtol=1e-3 if args.rtol is None else args.rtol,
            atol=1e-4 if args.atol is None else args.atol,
            min_step=args.min_step,
            max_step=args.max_step,
            initial_step=args.initial_step,
            error_signals=args.error_signal or None,
        )
    elif args.atol is not None or args.rtol is not None:
        raise UsageError("--rtol and --atol apply to --adaptive (or --monolithic)")
    order = [s.strip() for s in args.order.split(",")] if args.order else None
    if args.timeout is not None and not (np.isfinite(args.timeout) and args.timeout > 0):
        raise UsageError(f"--timeout {args.timeout!r} must be finite and > 0 s")
    step_text = (
        f"adaptive H {args.min_step} .. {args.max_step} s"
        if adaptive is not None
        else f"H = {step} s"
    )
    with RunFolder(out) as folder:  # checked and locked before the first step

        def finish(result, figures: bool) -> list[Path]:
            meta = dict(result.metadata, title=title + f", {step_text}, {scheme.value}")
            if adaptive is not None:  # the per-trial log goes to its own CSV
                a = meta["adaptive"] = dict(meta["adaptive"])
                trials = a.pop("log")
            written = write_results(
                result.signals,
                folder.path,
                meta,
                figures=figures and not args.no_figures,
                fmt=args.format,
                figure_format=args.figure_format,
                shown_as=out,
            )
            if adaptive is not None:
                written.append(_write_trials(folder.path / "adaptive_steps.csv", trials))
            new = folder.path
            folder.commit()
            return [out / p.relative_to(new) for p in written]

        def on_hang(ctl: RunControl) -> None:  # the watchdog's thread: an FMU call hangs
            partial = ctl.partial() if ctl.partial is not None else None
            if partial is not None:
                t = partial.signals["time"][-1] if len(partial.signals) else None
                partial.metadata["interrupted"] = {
                    "reason": ctl.reason,
                    "time_s": t,
                    "signal": ctl.signum,
                    "hung": True,
                }
                partial.metadata["error"] = f"{ctl.reason}; an FMU call did not return"
                finish(partial, figures=False)  # no plotting outside the main thread
            for d in ctl.unzip_dirs():
                shutil.rmtree(d, ignore_errors=True)
            folder.release()
            print(
                f"robocosim: {ctl.reason}, but an FMU call did not return within "
                f"{ctl.grace:g} s: ended; kept {len(partial.signals) if partial else 0} rows "
                f"in {out}/",
                file=sys.stderr,
                flush=True,
            )

        def abandon(ctl: RunControl) -> None:  # a second signal while the results are written
            folder.release()

        control = RunControl(timeout=args.timeout, on_hang=on_hang)
        try:
            with warnings.catch_warnings(record=True) as caught, control:
                warnings.simplefilter("always")
                if adaptive is not None:
                    result = cosimulate_adaptive(
                        resolved,
                        scheme=scheme,
                        stop_time=args.stop_time,
                        record=args.record or None,
                        order=order,
                        progress=progress,
                        control=control,
                        **adaptive,
                    )
                else:
                    result = cosimulate(
                        resolved,
                        step,
                        scheme,
                        args.stop_time,
                        record=args.record or None,
                        decimation=args.decimation,
                        order=order,
                        progress=progress,
                        extrapolation=args.extrapolation,
                        control=control,
                    )
            for w in caught:
                print(f"robocosim: warning: {w.message}", file=sys.stderr)
            failed = None
        except CoSimError as exc:
            result, failed = exc.result, exc
        # a signal while the results are written is answered once they are complete
        with RunControl(grace=math.inf, on_hang=abandon) as writing:
            written = finish(result, figures=True)
    if control.reason is not None or writing.reason is not None:
        stop = control if control.reason is not None else writing
        rows = len(result.signals)
        when = (
            f" at t = {result.signals['time'][-1]:g} s"
            if rows and stop is control
            else " while the results were written (they are complete)"
        )
        print(f"robocosim: {stop.reason}{when}; kept {rows} rows in {out}/", file=sys.stderr)
        return stop.exit_status
    if failed is not None:
        print(f"robocosim: run failed: {failed}", file=sys.stderr)
        if len(result.signals):
            print(
                f"kept {len(result.signals)} rows up to t = {result.signals['time'][-1]:g} s in "
                f"{out}/",
                file=sys.stderr,
            )
        else:
            print(
                f"no rows were kept (the run failed before its first recorded point); "
                f"metadata in {out}/",
                file=sys.stderr,
            )
        return 1
    m = result.metadata
    if adaptive is not None:
        a = m["adaptive"]
        print(
            f"done: {a['accepted']} steps accepted, {a['rejected']} rejected ({a['trials']} "
            f"trials, {a['rollbacks']} rollbacks; H {a['smallest_accepted_step_s']:.3g} .. "
            f"{a['largest_accepted_step_s']:.3g} s; doStep calls "
            f"{sum(m['do_step_calls'].values())}) in {m['wall_time_s']:.1f} s; wrote "
            f"{len(written)} files to {out}/"
        )
        return 0
    print(
        f"done: {m['base_steps']} steps in {m['wall_time_s']:.1f} s (real-time factor "
        f"{m['real_time_factor']:.1f}); wrote {len(written)} files to {out}/"
    )
    return 0


def _write_trials(path: Path, trials: list[dict]) -> Path:
    """The adaptive run's trials: start time, step, error estimate, accepted, reason."""
    import csv

    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "H", "error", "accepted", "reason"])
        for e in trials:
            w.writerow(
                [repr(e["t"]), repr(e["H"]), repr(e["error"]), int(e["accepted"]), e["reason"]]
            )
    return path


def _cmd_run(args: argparse.Namespace) -> int:
    if not args.monolithic:
        return _cmd_cosim(args)
    # only here: the monolithic reference imports SciPy (solve_ivp), which co-simulation never needs
    from orchestration.paper.scenario import Scenario

    if (
        args.system
        or args.rate
        or args.record
        or args.order
        or args.extrapolation
        or args.adaptive
        or args.atol is not None
    ):
        raise UsageError(
            "--system, --rate, --record, --order, --extrapolation, --adaptive and "
            "--atol apply to co-simulation, not --monolithic"
        )
    if args.output_interval <= 0 or not np.isfinite(args.output_interval):
        raise UsageError(f"--output-interval {args.output_interval!r} must be finite and > 0")
    if args.timeout is not None:
        raise UsageError("--timeout applies to co-simulation, not --monolithic")
    scenario = Scenario.paper(args.preset, _parse_sets(args.set), args.stop_time)
    out = Path(args.output)
    with RunFolder(out) as folder:  # checked and locked before the run
        return _monolithic(args, scenario, folder, out)


def _monolithic(args: argparse.Namespace, scenario, folder: RunFolder, out: Path) -> int:
    from orchestration.paper.metrics import format_metrics, scenario_metrics
    from orchestration.paper.monolithic import run_monolithic

    print(
        f"monolithic run: preset '{scenario.preset}', 0 .. {scenario.stop_time:g} s, "
        f"solve_ivp {args.method} rtol {1e-8 if args.rtol is None else args.rtol:g}",
        flush=True,
    )
    wall = time.perf_counter()
    rtol = 1e-8 if args.rtol is None else args.rtol
    result = run_monolithic(
        scenario, output_interval=args.output_interval, rtol=rtol, method=args.method
    )
    wall = time.perf_counter() - wall
    metrics = scenario_metrics(result.signals)
    metadata = {
        "title": f"monolithic, preset {scenario.preset}",
        "mode": "monolithic",
        "preset": scenario.preset,
        "overrides": dict(scenario.overrides),
        "stop_time_s": scenario.stop_time,
        "solver": result.info,
        "wall_time_s": wall,
        "parameters": scenario.parameters(),
        "metrics": metrics,
    }
    written = write_results(
        result.signals,
        folder.path,
        metadata,
        figures=not args.no_figures,
        fmt=args.format,
        figure_format=args.figure_format,
        shown_as=out,
    )
    folder.commit()
    print(
        f"done in {wall:.1f} s ({result.info['nfev']} evaluations); wrote {len(written)} files "
        f"to {out}/"
    )
    print(format_metrics(metrics))
    return 0


def _cmd_build(args: argparse.Namespace) -> int:
    from orchestration.paper.fmu_docs import fmus_readme, write_examples
    from orchestration.paper.fmus import build_fmus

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
    from orchestration.fmi.inspect import format_variables

    for i, path in enumerate(args.files):
        if i:
            print()
        if Path(path).suffix.lower() in (".toml", ".json", ".ssp"):
            resolved = load_system_file(path).resolve()
            print(
                f"system {path}: {len(resolved.infos)} instances, "
                f"{len(resolved.connections)} connections"
            )
            for name, info in resolved.infos.items():
                print(
                    f"  instance {name}: {info.instance.fmu} (rate {info.instance.rate}, "
                    f"{'direct feedthrough' if info.feedthrough else 'no direct feedthrough'})"
                )
            for si, sv, ti, tv in resolved.connections:
                print(f"  connection {si}.{sv} -> {ti}.{tv}")
            if resolved.system.error_signals:
                print(f"  error signals (--adaptive): {', '.join(resolved.system.error_signals)}")
            for name, info in resolved.infos.items():
                print()
                print(format_variables(info.instance.fmu))
        else:
            print(format_variables(path))
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="robocosim", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser(
        "run",
        help="co-simulate the paper system (or --system FILE) through the "
        "FMUs, or run the monolithic reference",
    )
    run.add_argument(
        "--monolithic",
        action="store_true",
        help="plant and controller as one ODE (solve_ivp), the reference solution",
    )
    run.add_argument(
        "--step",
        default=None,
        help="communication step H, s; exact decimals or fractions like 1/60 (default 0.001)",
    )
    run.add_argument(
        "--scheme",
        default="gauss-seidel",
        choices=["jacobi", "gauss-seidel"],
        help="coupling scheme (default gauss-seidel)",
    )
    run.add_argument(
        "--extrapolation",
        type=int,
        default=0,
        choices=[0, 1, 2],
        help="default input extrapolation order over a step: 0 hold, 1 linear, "
        "2 quadratic (needs input-rate ports; default 0)",
    )
    run.add_argument(
        "--order",
        default=None,
        metavar="A,B,...",
        help="explicit Gauss-Seidel order of instances (default: from the connections "
        "and the declared feedthrough)",
    )
    run.add_argument(
        "--rate",
        action="append",
        default=[],
        metavar="INSTANCE=K",
        help="instance steps K base steps at a time (repeatable)",
    )
    run.add_argument(
        "--system",
        default=None,
        metavar="FILE",
        help="a system description (.toml, .json or .ssp) instead of the paper system",
    )
    run.add_argument(
        "--record",
        action="append",
        default=[],
        metavar="PATTERN",
        help="record outputs matching instance.variable patterns, e.g. 'plant.*' "
        "(repeatable; default all)",
    )
    run.add_argument(
        "--decimation",
        type=int,
        default=1,
        help="record every K-th communication point (default 1)",
    )
    run.add_argument(
        "--fmu-dir", default="fmus", help="where the paper FMUs are (built if missing)"
    )
    run.add_argument("--preset", default="default", help="controller gains: default | paper-table1")
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="MODEL.NAME=VALUE",
        help="change a parameter, e.g. --set controller.w_delta=0 (repeatable)",
    )
    run.add_argument(
        "--stop-time",
        type=float,
        default=None,
        help="end time, s (default: the FMUs' default experiment, 80 s)",
    )
    run.add_argument("--output", default="results", help="output folder (default results/)")
    run.add_argument(
        "--output-interval",
        type=float,
        default=0.01,
        help="--monolithic: spacing of recorded rows, s (default 0.01)",
    )
    run.add_argument(
        "--adaptive",
        action="store_true",
        help="error-controlled communication step: step doubling with rollback "
        "(needs FMU state support in every FMU)",
    )
    run.add_argument(
        "--rtol",
        type=float,
        default=None,
        help="relative tolerance: of the adaptive step's error estimate (default "
        "1e-3), or of solve_ivp with --monolithic (default 1e-8)",
    )
    run.add_argument(
        "--atol",
        type=float,
        default=None,
        help="--adaptive: absolute tolerance in the error signals' units (default 1e-4)",
    )
    run.add_argument(
        "--min-step",
        default="1e-5",
        metavar="H0",
        help="--adaptive: smallest step, s; every step is a multiple of it (default 1e-5)",
    )
    run.add_argument(
        "--max-step",
        default="0.01",
        metavar="H1",
        help="--adaptive: largest step, s (default 0.01)",
    )
    run.add_argument(
        "--initial-step",
        default=None,
        metavar="H",
        help="--adaptive: first step tried, s (default: the minimum step)",
    )
    run.add_argument(
        "--error-signal",
        action="append",
        default=[],
        metavar="PATTERN",
        help="--adaptive: output whose error controls the step (repeatable; default: "
        "the system's error_signals, for the paper system F_n and x_D, y_D, z_D)",
    )
    run.add_argument("--method", default="LSODA", choices=["LSODA", "Radau", "BDF"])
    run.add_argument("--no-figures", action="store_true", help="write results and JSON only")
    run.add_argument(
        "--format",
        default="csv",
        choices=["csv", "npz", "parquet"],
        help="results file: csv (default), npz (NumPy, compact and fast) or parquet "
        "(needs pyarrow)",
    )
    run.add_argument(
        "--figure-format",
        default="png",
        choices=["png", "pdf", "svg"],
        help="figure files (default png; pdf and svg are vector graphics)",
    )
    run.add_argument(
        "--timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help="stop a co-simulation after this wall-clock time and keep its rows (exit status 1)",
    )
    run.set_defaults(func=_cmd_run)
    build = sub.add_parser("build", help="build RobotPlant.fmu and CooperativeController.fmu")
    build.add_argument(
        "--output-dir", default="fmus", help="where to write the FMUs (default fmus/)"
    )
    build.set_defaults(func=_cmd_build)
    exp = sub.add_parser(
        "export-ssp", help="write the paper system (or --system FILE) as an SSP 1.0 archive"
    )
    exp.add_argument("file", metavar="FILE.ssp")
    exp.add_argument("--system", default=None, metavar="FILE")
    exp.add_argument("--preset", default="default")
    exp.add_argument("--set", action="append", default=[], metavar="INSTANCE.NAME=VALUE")
    exp.add_argument("--fmu-dir", default="fmus")
    exp.set_defaults(func=_cmd_export_ssp)
    insp = sub.add_parser(
        "inspect",
        help="list an FMU's variables, or a system's instances, variables and connections",
    )
    insp.add_argument("files", nargs="+", metavar="FILE.fmu|SYSTEM.toml|SYSTEM.json|SYSTEM.ssp")
    insp.set_defaults(func=_cmd_inspect)
    from orchestration.cli.study import add_study_parser

    add_study_parser(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if getattr(args, "format", None):
            from orchestration.output.tables import check_format

            check_format(args.format)  # before the run: a missing package is bad input
        return args.func(args)
    except (ParameterError, UsageError, FmuFileError, InputError, FormatUnavailable) as exc:
        print(f"robocosim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("robocosim: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader left (``robocosim inspect ... | head``): quiet, as a tool killed by SIGPIPE;
        # stdout to /dev/null so that the interpreter's last flush does not complain either
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except (RuntimeError, FloatingPointError, OSError) as exc:  # BuildError is a RuntimeError
        print(f"robocosim: run failed: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
