"""``robocosim export-ssp``: the paper system (or a system file) as an SSP 1.0 archive."""

from __future__ import annotations

import argparse
from pathlib import Path

from orchestration.cli.common import flags, system_of

__all__ = ["add_parser", "cmd_export_ssp"]


def add_parser(subparsers) -> None:
    """Register ``export-ssp`` on ``subparsers`` (an argparse sub-parsers action)."""
    p = subparsers.add_parser(
        "export-ssp",
        parents=[flags("--system", "--fmu-dir", "--preset", "--set")],
        help="write the paper system (or --system FILE) as an SSP 1.0 archive",
    )
    p.add_argument("file", metavar="FILE.ssp")
    p.set_defaults(func=cmd_export_ssp)


def cmd_export_ssp(args: argparse.Namespace) -> int:
    """Write the archive ``args.file``; the exit status."""
    from orchestration.system.ssp import export_ssp

    system = system_of(args)
    out = export_ssp(system, args.file, Path(args.file).stem)
    print(
        f"wrote {out} ({out.stat().st_size // 1024} KiB, {len(system.instances)} components, "
        f"{len(system.connections)} connections)"
    )
    return 0
