"""``robocosim build``: the paper's FMUs, their README and example input files."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_parser", "cmd_build"]


def add_parser(subparsers) -> None:
    """Register ``build`` on ``subparsers`` (an argparse sub-parsers action)."""
    # the FMUs' names are in their registry (orchestration.paper.fmus), not imported for --help
    p = subparsers.add_parser("build", help="build the paper's FMUs (robot plant and controller)")
    p.add_argument("--fmu-dir", default="fmus", help="where to write the FMUs (default fmus/)")
    # the flag's old name, kept for scripts that use it
    p.add_argument("--output-dir", dest="fmu_dir", help=argparse.SUPPRESS)
    p.add_argument(
        "--fmi-version",
        choices=("2", "3", "all"),
        default="all",
        help="FMI 2.0 FMUs in the output folder, FMI 3.0 ones in its fmi3/ (default all)",
    )
    p.add_argument(
        "--pure-python",
        action="store_true",
        help="plain-Python FMUs: do not compile the models with Cython (default: compile them)",
    )
    p.set_defaults(func=cmd_build)


def cmd_build(args: argparse.Namespace) -> int:
    """Build the FMUs into ``args.fmu_dir``; the exit status."""
    from orchestration.paper.fmu_docs import fmus_readme, write_examples
    from orchestration.paper.fmus import build_fmus, fmu_folder

    out = Path(args.fmu_dir)
    versions = (2, 3) if args.fmi_version == "all" else (int(args.fmi_version),)
    options = {"pure_python": args.pure_python, "note": print}
    for version in versions:  # FMI 3.0 FMUs beside the FMI 2.0 ones, in <dir>/fmi3/
        built = build_fmus(fmu_folder(out, version), fmi_version=version, **options)
        options["note"] = None  # the one line on a missing compiler, once
        for path in built.values():
            print(f"built {path} ({path.stat().st_size // 1024} KiB)")
    (out / "README.md").write_text(fmus_readme(out))
    for path in write_examples(out):
        print(f"wrote {path}")
    print(f"wrote {out / 'README.md'}")
    return 0
