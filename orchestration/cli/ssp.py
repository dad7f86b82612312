"""``robocosim export-ssp``: the paper system (or a system file) as an SSP 1.0 archive."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from orchestration.cli.common import check_positive, flags, system_of
from orchestration.cosim.control import RunControl
from orchestration.errors import UsageError

__all__ = ["add_parser", "cmd_export_ssp"]


def add_parser(subparsers) -> None:
    """Register ``export-ssp`` on ``subparsers`` (an argparse sub-parsers action)."""
    p = subparsers.add_parser(
        "export-ssp",
        parents=[flags("--system", "--fmu-dir", "--preset", "--set", "--timeout")],
        help="write the paper system (or --system FILE) as an SSP 1.0 archive",
    )
    p.add_argument("file", metavar="FILE.ssp")
    p.set_defaults(func=cmd_export_ssp)


def cmd_export_ssp(args: argparse.Namespace) -> int:
    """Write the archive ``args.file``; the exit status."""
    from orchestration.system.ssp import export_ssp

    check_positive("--timeout", args.timeout)
    path = Path(args.file)
    if path.is_dir():
        raise UsageError(f"'{path}' is a folder, not an .ssp file")
    control = RunControl(timeout=args.timeout, on_hang=lambda ctl: _stopped(ctl, path))
    with control:  # the archive is written whole or not at all: a stop keeps any old file
        system = system_of(args)
        try:
            out = None if control.reason else export_ssp(system, path, path.stem)
        except OSError as exc:  # a full disk, say
            raise RuntimeError(
                f"{path} could not be written ({exc.strerror or exc}); an existing {path.name} "
                f"is as it was"
            ) from None
    if control.reason is not None or out is None:
        _stopped(control, path if out is None else None)
        return control.exit_status
    print(
        f"wrote {out} ({out.stat().st_size // 1024} KiB, {len(system.instances)} components, "
        f"{len(system.connections)} connections)"
    )
    return 0


def _stopped(ctl: RunControl, path: Path | None) -> None:
    """The line of a stopped export (``path``: the archive it did not write)."""
    what = f"{path} was not written" if path is not None else "the archive was written whole"
    print(f"robocosim: {ctl.reason}; {what}", file=sys.stderr, flush=True)
