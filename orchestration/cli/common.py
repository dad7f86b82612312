"""What the subcommands share: the parser class, the flags (each declared once, here, and given
to the subcommands as parent parsers), and the parsing of the paper system or a system file."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Mapping

from orchestration.errors import UsageError

__all__ = [
    "Parser",
    "flags",
    "OUTPUT",
    "COSIM",
    "parse_sets",
    "parse_rates",
    "load_any_system",
    "ensure_fmus",
    "check_positive",
    "system_of",
]


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``robocosim run: error: ...``), status 2."""

    #: the top-level parser's subcommands, by name (set by cli.main)
    subcommands: Mapping[str, Parser]

    def error(self, message: str):
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        sys.exit(2)


_FLAGS: dict[str, dict] = {
    # the run folder and its files
    "--output": dict(default="results", help="output folder (default results/)"),
    "--format": dict(
        default="csv",
        choices=["csv", "npz", "parquet"],
        help="results file: csv (default), npz (NumPy, compact and fast) or parquet "
        "(needs pyarrow)",
    ),
    "--figure-format": dict(
        default="png",
        choices=["png", "pdf", "svg"],
        help="figure files (default png; pdf and svg are vector graphics)",
    ),
    "--no-figures": dict(action="store_true", help="write results and JSON only"),
    # the system
    "--system": dict(
        default=None,
        metavar="FILE",
        help="a system description (.toml, .json or .ssp) instead of the paper system",
    ),
    "--fmu-dir": dict(
        default="fmus",
        help="where the paper FMUs are, built if missing or stale (default fmus/)",
    ),
    "--fmi-version": dict(
        default=None,
        choices=["2", "3"],
        help="the paper FMUs' FMI version: 2 (in --fmu-dir) or 3 (in its fmi3/, as "
        "'robocosim build' writes them; default 2)",
    ),
    "--preset": dict(
        default="default", help="controller gains: default | paper-table1 (default: default)"
    ),
    "--set": dict(
        action="append",
        default=[],
        metavar="MODEL.NAME=VALUE",
        help="change a parameter, e.g. --set controller.w_delta=0 (repeatable)",
    ),
    # the run
    "--stop-time": dict(
        type=float,
        default=None,
        help="end time, s (default: the FMUs' default experiment, 80 s)",
    ),
    "--timeout": dict(
        type=float,
        default=None,
        metavar="SECONDS",
        help="stop the run after this wall-clock time, s, and keep its rows (exit status 1; "
        "default: no limit)",
    ),
    "--progress": dict(
        action=argparse.BooleanOptionalAction,
        default=None,
        help="draw a progress bar on stderr (default: only when it is a terminal)",
    ),
    # the coupling
    "--scheme": dict(
        default="gauss-seidel",
        choices=["jacobi", "gauss-seidel"],
        help="coupling scheme (default gauss-seidel)",
    ),
    "--order": dict(
        default=None,
        metavar="A,B,...",
        help="explicit Gauss-Seidel order of instances (default: from the connections "
        "and the declared feedthrough)",
    ),
    "--record": dict(
        action="append",
        default=[],
        metavar="PATTERN",
        help="record outputs matching instance.variable patterns, e.g. 'plant.*' "
        "(repeatable; default all)",
    ),
}

#: the run folder's flags: every subcommand that writes results
OUTPUT = ("--output", "--format", "--figure-format", "--no-figures")
#: the flags of both co-simulations (fixed and adaptive steps)
COSIM = (
    "--system",
    "--fmu-dir",
    "--fmi-version",
    "--preset",
    "--set",
    "--stop-time",
    "--timeout",
    "--progress",
    "--scheme",
    "--order",
    "--record",
)


def flags(*names: str, configured: bool = False, output: str | None = None) -> Parser:
    """A parent parser with the flags ``names`` (keys of the table above). ``configured``: every
    default is None, for a subcommand whose defaults come from a configuration file; ``output``:
    the subcommand's own default output folder."""
    parent = Parser(add_help=False)
    for name in names:
        spec = dict(_FLAGS[name])
        if name == "--output" and output is not None:
            spec.update(default=output, help=f"output folder (default {output}/)")
        if configured and spec.get("action") != "append":
            spec["default"] = None
        parent.add_argument(name, **spec)
    return parent


#: the garbage collector's state before :func:`pause_collection` ("enabled"; empty: not paused)
_COLLECTOR: dict[str, bool] = {}


def pause_collection() -> None:
    """No garbage collection while a run starts: its imports, the model descriptions and the
    system allocate much and free next to nothing, and each full collection would walk all of
    it again. :func:`resume_collection` turns the collector back on when the run steps."""
    import gc

    if not _COLLECTOR:
        _COLLECTOR["enabled"] = gc.isenabled()
        gc.disable()


def resume_collection() -> None:
    """The collector on again (if it was), what start-up made frozen: never walked again by a
    collection while the run steps (:func:`end_collection_pause` unfreezes it)."""
    import gc

    if _COLLECTOR and not _COLLECTOR.get("frozen"):
        gc.freeze()
        _COLLECTOR["frozen"] = True
        if _COLLECTOR["enabled"]:
            gc.enable()


def end_collection_pause() -> None:
    """The collector as it was before :func:`pause_collection` (the command ends)."""
    import gc

    if _COLLECTOR:
        if _COLLECTOR.pop("frozen", False):
            gc.unfreeze()
        if _COLLECTOR.pop("enabled"):
            gc.enable()


def parse_sets(items: list[str]) -> dict[str, str]:
    """``--set`` items as {"model.name": "value"}."""
    from orchestration.paper.scenario import parse_assignment

    out = {}
    for item in items:
        model, name, value = parse_assignment(item)
        out[f"{model}.{name}"] = value
    return out


def parse_rates(items: list[str]) -> dict[str, int]:
    """``--rate`` items as {"instance": k}."""
    out: dict[str, int] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            k = int(value)
        except ValueError:
            k = 0
        if not sep or k < 1:
            raise UsageError(f"--rate '{item}' must be instance=k with an integer k >= 1")
        if name.strip() in out:
            raise UsageError(
                f"--rate: instance '{name.strip()}' is given twice "
                f"({name.strip()}={out[name.strip()]} and {item.strip()})"
            )
        out[name.strip()] = k
    return out


def check_positive(flag: str, value: float | None) -> None:
    """A given ``flag`` value must be finite and > 0 (None: not given)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise UsageError(f"{flag} {value!r} must be finite and > 0 s")


def load_any_system(path: str):
    """The system of a .toml, .json or .ssp file."""
    from orchestration.system.files import load_system_file

    return load_system_file(path)


def ensure_fmus(fmu_dir: Path, fmi_version: int = 2) -> None:
    """Build the paper's FMUs (of ``fmi_version``, 3: in ``fmu_dir/fmi3/``) if they are missing
    or older than the sources (only those robocosim built there)."""
    from orchestration.paper.fmus import ensure_fmus, fmu_folder

    folder = fmu_folder(fmu_dir, fmi_version)
    ensure_fmus(folder, lambda text: print(text, flush=True), fmi_version=fmi_version)


def system_of(args: argparse.Namespace):
    """The system of ``--system FILE`` or the paper system (``--fmu-dir``, ``--preset``), with
    the ``--set`` changes."""
    from orchestration.paper.wiring import paper_system

    sets = parse_sets(args.set)
    version = getattr(args, "fmi_version", None)
    if args.system:
        if version is not None:
            raise UsageError("--fmi-version chooses the paper FMUs; a --system file names its own")
        system = load_any_system(args.system)
        for k, v in sets.items():
            system.set(k, v)
        return system
    fmu_dir, version = Path(args.fmu_dir), int(version or 2)
    ensure_fmus(fmu_dir, version)
    return paper_system(
        fmu_dir, args.preset, sets, fmi_version=version, stop_time=getattr(args, "stop_time", None)
    )
