"""``robocosim build``: the paper's FMUs, their README and example input files.

Only files robocosim built into the folder (listed in its marker) are replaced; each is written
whole under a temporary name and renamed, so a failure or a signal keeps the old file."""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

from orchestration.cli.common import check_positive, flags
from orchestration.cosim.control import RunControl

__all__ = ["add_parser", "cmd_build"]

#: how long a build may take to stop after a signal (it stops between FMUs), s
GRACE_S = 60.0


def add_parser(subparsers) -> None:
    """Register ``build`` on ``subparsers`` (an argparse sub-parsers action)."""
    # the FMUs' names are in their registry (orchestration.paper.fmus), not imported for --help
    p = subparsers.add_parser(
        "build",
        parents=[flags("--timeout")],
        help="build the paper's FMUs (robot plant and controller)",
    )
    p.add_argument("--fmu-dir", default="fmus", help="where to write the FMUs (default fmus/)")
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
    from orchestration.paper.fmus import FMU_NAMES, check_rebuildable, fmu_folder

    check_positive("--timeout", args.timeout)
    out = Path(args.fmu_dir)
    versions = (2, 3) if args.fmi_version == "all" else (int(args.fmi_version),)
    for version in versions:  # refused before anything is built
        check_rebuildable(fmu_folder(out, version), FMU_NAMES, version)
    built: list[Path] = []

    def abandon(ctl: RunControl) -> None:  # the watchdog: the build does not stop
        print(f"robocosim: {_stopped(ctl, built)}", file=sys.stderr, flush=True)

    control = RunControl(timeout=args.timeout, grace=GRACE_S, on_hang=abandon)
    with control:
        try:
            _build(out, versions, control, built, args.pure_python)
        except OSError as exc:  # a full disk, say: every file written is whole
            raise RuntimeError(
                f"{exc.filename or out} could not be written ({exc.strerror or exc}); built "
                f"{len(built)} FMU(s), every other file is as it was"
            ) from None
    if control.reason is not None:
        print(f"robocosim: {_stopped(control, built)}", file=sys.stderr)
        return control.exit_status
    return 0


def _stopped(ctl: RunControl, built: list[Path]) -> str:
    return (
        f"{ctl.reason}; built {len(built)} FMU(s) ({', '.join(map(str, built)) or 'none'}), "
        f"every other file is as it was"
    )


def _build(out: Path, versions, control: RunControl, built: list[Path], pure_python: bool) -> None:
    """The FMUs, one at a time (a stop request is answered between them), then the docs;
    ``pure_python``: their models uncompiled."""
    from orchestration.paper.fmus import FMU_NAMES, build_fmus, fmu_folder

    options: dict[str, Any] = {"pure_python": pure_python, "note": print}
    for version in versions:  # FMI 3.0 FMUs beside the FMI 2.0 ones, in <dir>/fmi3/
        for name in FMU_NAMES:
            if control.reason is not None:
                return
            path = build_fmus(fmu_folder(out, version), [name], fmi_version=version, **options)[
                name
            ]
            options["note"] = None  # the one line on a missing compiler, once
            built.append(path)
            print(f"built {path} ({path.stat().st_size // 1024} KiB)", flush=True)
    if control.reason is None:
        _write_docs(out)


def _write_docs(out: Path) -> None:
    """The README and the example inputs, each replacing only a file robocosim wrote (listed in
    the folder's marker, or with the same content); any other is left as it is, with a note."""
    from orchestration.durable import write_bytes
    from orchestration.paper.fmu_docs import fmus_readme, write_examples
    from orchestration.paper.fmus import fmu_manifest, record_files

    owned = set(fmu_manifest(out)["files"])
    with tempfile.TemporaryDirectory(prefix="robocosim_docs_") as tmp:
        new = {p.name: p.read_bytes() for p in write_examples(Path(tmp))}
    new["README.md"] = fmus_readme(out).encode()
    written = []
    for name, data in new.items():
        path = out / name
        if path.exists() and name not in owned and path.read_bytes() != data:
            print(
                f"robocosim: note: {path} was not written by robocosim: left as it is",
                file=sys.stderr,
            )
            continue
        write_bytes(path, data)
        written.append(name)
        print(f"wrote {path}")
    record_files(out, written)
