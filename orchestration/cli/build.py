"""``robocosim build``: the paper's FMUs, their README and example input files."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_parser", "cmd_build"]


def add_parser(subparsers) -> None:
    """Register ``build`` on ``subparsers`` (an argparse sub-parsers action)."""
    p = subparsers.add_parser("build", help="build RobotPlant.fmu and CooperativeController.fmu")
    p.add_argument("--output-dir", default="fmus", help="where to write the FMUs (default fmus/)")
    p.set_defaults(func=cmd_build)


def cmd_build(args: argparse.Namespace) -> int:
    """Build the FMUs into ``args.output_dir``; the exit status."""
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
