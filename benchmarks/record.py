"""Where a benchmark's measured numbers go: ``docs/measurements/<name>.md`` and ``<name>.json``.

Every benchmark ends with :func:`write`. The Markdown file says when (UTC) and on which machine
the numbers were measured, the command that produced them, the table, and each ratio against its
target with the word ``met`` or ``NOT met``; the JSON file beside it holds the same, for programs
(``benchmarks/run_all.py`` builds the index ``docs/measurements/README.md`` from them). Tables of
measured numbers in the docs come from these files, never copied by hand.

The folder is ``--measurements-dir`` if given, else ``$ROBOCOSIM_MEASUREMENTS_DIR``, else
``docs/measurements``. A ``--quick`` run is a smoke test of the benchmark, not a measurement: it
must be given a folder explicitly, so it never replaces the committed numbers.

Speed and memory targets are ratios measured side by side in one run (the machines are shared and
noisy), never absolute times.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import shlex
import sys
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_DIR = ROOT / "docs" / "measurements"
ENV_DIR = "ROBOCOSIM_MEASUREMENTS_DIR"
#: a folder of the paper's FMUs built already: benchmarks use it instead of building their own
#: (``run_all.py`` builds them once for all)
FMUS_ENV = "ROBOCOSIM_BENCH_FMU_DIR"
PAPER_FMUS = ("RobotPlant", "CooperativeController")
FORMAT = 1  # version of the JSON layout
_COMPARE = {"<=": lambda v, t: v <= t, ">=": lambda v, t: v >= t}


@dataclass(frozen=True)
class Ratio:
    """A ratio measured side by side, against its target (``target`` None: no target set).

    ``compare`` is ``"<="`` or ``">="``: the target is met when ``value compare target``.
    """

    name: str
    value: float
    target: float | None = None
    compare: str = "<="
    note: str = ""

    def __post_init__(self) -> None:
        if self.compare not in _COMPARE:
            raise ValueError(f"Ratio {self.name!r}: compare {self.compare!r} is not <= or >=")

    @property
    def met(self) -> bool | None:
        """True or False against the target; None without a target or without a value."""
        if self.target is None or not math.isfinite(self.value):
            return None
        return _COMPARE[self.compare](self.value, self.target)

    def verdict(self) -> str:
        if self.target is None:
            return "no target"
        if self.met is None:
            return "not measured"
        return "met" if self.met else "NOT met"

    def line(self) -> str:
        target = "" if self.target is None else f" (target {self.compare} {self.target:g})"
        note = f"; {self.note}" if self.note else ""
        return f"{self.name} = {self.value:.3g}{target}: {self.verdict()}{note}"


def add_options(ap: argparse.ArgumentParser) -> None:
    """The two options every benchmark has: ``--quick`` and ``--measurements-dir``."""
    ap.add_argument(
        "--quick",
        action="store_true",
        help="a fast smoke run (not a measurement); needs --measurements-dir or $" + ENV_DIR,
    )
    ap.add_argument(
        "--measurements-dir",
        type=Path,
        default=None,
        help=f"where to write <name>.md and <name>.json (default ${ENV_DIR}, else "
        "docs/measurements)",
    )


def output_dir(args: argparse.Namespace | None = None) -> Path:
    """The folder of the records; a quick run without an explicit folder stops (exit 2)."""
    given = getattr(args, "measurements_dir", None) or os.environ.get(ENV_DIR)
    if given:
        return Path(given)
    if getattr(args, "quick", False):
        print(
            f"--quick: give --measurements-dir or ${ENV_DIR} (a smoke run does not replace "
            f"{DEFAULT_DIR.relative_to(ROOT)})",
            file=sys.stderr,
        )
        sys.exit(2)
    return DEFAULT_DIR


def check_quick(args: argparse.Namespace) -> None:
    """Call right after parsing: stops a ``--quick`` run without a folder before it measures."""
    output_dir(args)


def prebuilt_fmus() -> Path | None:
    """The folder ``$ROBOCOSIM_BENCH_FMU_DIR`` (None if unset); a folder without the FMUs stops
    the benchmark (exit 2)."""
    given = os.environ.get(FMUS_ENV)
    if not given:
        return None
    for name in PAPER_FMUS:
        if not (Path(given) / f"{name}.fmu").is_file():
            print(f"${FMUS_ENV}: {given}/{name}.fmu does not exist", file=sys.stderr)
            sys.exit(2)
    return Path(given)


def paper_fmus(folder: str | Path) -> Path:
    """The folder of the paper's FMUs: :func:`prebuilt_fmus`, else built into ``folder``."""
    pre = prebuilt_fmus()
    if pre is not None:
        return pre
    from orchestration.paper.fmus import build_fmus

    build_fmus(folder)
    return Path(folder)


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict:
    """CPU model, cores, OS, Python, NumPy and FMPy versions, and the load just before writing."""
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {
        "cpu_model": cpu_model(),
        "cores": os.cpu_count(),
        "os": platform.platform(),
        "python": platform.python_version(),
        "numpy": _version("numpy"),
        "fmpy": _version("fmpy"),
        "load_average_1_5_15_min": load,
    }


def command(argv: list[str] | None = None) -> str:
    """The command line that ran this benchmark; paths inside the repository relative to it."""
    argv = sys.argv if argv is None else argv

    def shown(arg: str, script: bool = False) -> str:
        path = Path(arg)
        if not (script or path.is_absolute()):
            return arg
        try:
            return str(path.resolve().relative_to(ROOT))
        except (ValueError, OSError):
            return arg

    return shlex.join(["python", shown(argv[0], script=True), *map(shown, argv[1:])])


def markdown_table(header: list[str], rows: list[list]) -> str:
    """A Markdown table; floats keep 4 significant digits, other cells their str()."""

    def cell(x) -> str:
        if isinstance(x, float):
            return f"{x:.4g}"
        return str(x).replace("|", "\\|")

    if not header or any(len(r) != len(header) for r in rows):
        raise ValueError(f"table: every row needs {len(header)} cells, as the header")
    lines = ["| " + " | ".join(cell(h) for h in header) + " |"]
    lines.append("|" + "---|" * len(header))
    lines += ["| " + " | ".join(cell(x) for x in r) + " |" for r in rows]
    return "\n".join(lines)


def _jsonable(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):  # a NumPy scalar
        return _jsonable(x.item())
    return x


def write(
    name: str,
    title: str,
    header: list[str],
    rows: list[list],
    ratios: list[Ratio] = (),
    *,
    args: argparse.Namespace | None = None,
    notes: str = "",
    headline: int = 0,
) -> Path:
    """Write ``<name>.md`` and ``<name>.json`` into :func:`output_dir`; return the .md path.

    ``header``/``rows``: the table of measured numbers. ``ratios``: the side-by-side ratios
    against their targets; ``ratios[headline]`` is the one the index shows. ``notes``: Markdown
    text after the table (how it was measured, what the ratios mean).
    """
    if not name.isidentifier():
        raise ValueError(f"record name {name!r} is not a plain file stem")
    out = output_dir(args)
    out.mkdir(parents=True, exist_ok=True)
    quick = bool(getattr(args, "quick", False))
    when = datetime.datetime.now(datetime.UTC).replace(microsecond=0)
    mach = machine()
    cmd = command()
    table = markdown_table(header, rows)
    md = [f"# {title}", ""]
    if quick:
        md += ["**Quick smoke run (`--quick`): these numbers are not a measurement.**", ""]
    md += [
        f"- Date: {when.strftime('%Y-%m-%d %H:%M:%S')} UTC",
        f"- Machine: {mach['cpu_model']}, {mach['cores']} cores, {mach['os']}; Python "
        f"{mach['python']}, NumPy {mach['numpy']}, FMPy {mach['fmpy']}; load average "
        f"{mach['load_average_1_5_15_min']} (1, 5, 15 min) when written",
        f"- Command: `{cmd}`",
        "",
        table,
        "",
    ]
    if ratios:
        md += ["Ratios against their targets:", ""]
        md += [f"- {r.line()}" for r in ratios]
        md.append("")
    if notes:
        md += [notes.strip(), ""]
    md += ["Written by the benchmark (`benchmarks/record.py`); do not edit by hand.", ""]
    path = out / f"{name}.md"
    path.write_text("\n".join(md))
    data = {
        "format": FORMAT,
        "name": name,
        "title": title,
        "quick": quick,
        "date_utc": when.isoformat(),
        "machine": mach,
        "command": cmd,
        "table": {"header": list(header), "rows": [list(r) for r in rows]},
        "ratios": [asdict(r) | {"met": r.met, "verdict": r.verdict()} for r in ratios],
        "headline": headline if ratios else None,
    }
    (out / f"{name}.json").write_text(json.dumps(_jsonable(data), indent=1) + "\n")
    print(f"\nwritten: {path} and {name}.json")
    return path
