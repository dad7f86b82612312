"""``robocosim inspect``: an FMU's variables, or a system's instances, connections and the
variables of its FMUs."""

from __future__ import annotations

import argparse
from pathlib import Path

from orchestration.cli.common import load_any_system

__all__ = ["add_parser", "cmd_inspect"]


def add_parser(subparsers) -> None:
    """Register ``inspect`` on ``subparsers`` (an argparse sub-parsers action)."""
    p = subparsers.add_parser(
        "inspect",
        help="list an FMU's variables, or a system's instances, variables and connections",
    )
    p.add_argument(
        "files",
        nargs="+",
        metavar="FILE.fmu|SYSTEM.toml|SYSTEM.json|SYSTEM.ssp",
        help="FMUs (their variables) or system files (instances, connections and the variables "
        "of their FMUs), one after the other",
    )
    p.set_defaults(func=cmd_inspect)


def cmd_inspect(args: argparse.Namespace) -> int:
    """Print each file of ``args.files``; the exit status."""
    from orchestration.fmi.inspect import format_variables

    for i, path in enumerate(args.files):
        if i:
            print()
        if Path(path).suffix.lower() in (".toml", ".json", ".ssp"):
            _print_system(path)
        else:
            print(format_variables(path))
    return 0


def _print_system(path: str) -> None:
    from orchestration.fmi.inspect import format_variables

    resolved = load_any_system(path).resolve()
    print(
        f"system {path}: {len(resolved.infos)} instances, {len(resolved.connections)} connections"
    )
    for name, info in resolved.infos.items():
        print(
            f"  instance {name}: {info.instance.fmu} (rate {info.instance.rate}, "
            f"{'direct feedthrough' if info.feedthrough else 'no direct feedthrough'})"
        )
    for si, sv, ti, tv in resolved.connections:
        print(f"  connection {si}.{sv} -> {ti}.{tv}")
    if resolved.system.error_signals:
        print(f"  error signals (adaptive): {', '.join(resolved.system.error_signals)}")
    for name, info in resolved.infos.items():
        print()
        print(format_variables(info.instance.fmu))
