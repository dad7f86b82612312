"""Read an FMU's variables (``robocosim inspect``) and write ``fmus/README.md`` from the built FMUs.

The README is generated from the model descriptions by ``robocosim build``, so it cannot drift from
the FMUs; a test rebuilds and compares it with the committed copy. ``build`` also writes the two
example input files the README's standalone commands use.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["FmuFileError", "check_fmu_archive", "variable_rows", "format_variables", "fmus_readme",
           "write_examples"]


class FmuFileError(ValueError):
    """A missing or unreadable FMU file (the message names it)."""


def _build_hint(p: Path) -> str:
    """For a missing paper FMU: how to build it (relative paths count from the current folder)."""
    if p.name not in ("RobotPlant.fmu", "CooperativeController.fmu"):
        return ""
    d = str(p.parent)
    return (f" (seen from {Path.cwd()}): build the paper FMUs with paper_system({d!r}, "
            f"build=True) or `robocosim build --output-dir {d}`")


def _model_description(path: str | Path):
    from fmpy import read_model_description

    p = Path(path)
    if not p.is_file():
        raise FmuFileError(f"FMU file '{p}' does not exist{_build_hint(p)}")
    try:
        return read_model_description(str(p))
    except Exception as exc:  # noqa: BLE001 - FMPy raises many kinds for a corrupt archive
        # one line: FMPy's validation lists one problem per line
        lines = [x.strip(" -") for x in str(exc).splitlines() if x.strip(" -")] or [repr(exc)]
        text = " ".join(lines[:1] + ["; ".join(lines[1:])] if len(lines) > 1 else lines)
        raise FmuFileError(f"'{p}' is not a readable FMU: {text}") from None


_ELF_MACHINES = {"x86_64": 62, "amd64": 62, "aarch64": 183, "arm64": 183, "i686": 3, "i386": 3}
_CHECKED: dict[tuple, None] = {}


def _unsafe_entry(name: str) -> bool:
    """An archive entry that would be written outside the folder it is extracted into."""
    import re
    from pathlib import PurePosixPath

    n = name.replace("\\", "/")
    return n.startswith("/") or bool(re.match(r"^[A-Za-z]:", n)) or ".." in PurePosixPath(n).parts


def _elf_problem(data: bytes) -> str | None:
    """Why ``data`` is not a loadable ELF shared library for this machine (None if it looks
    whole): its header, word size, machine, and program and section tables within the file."""
    import platform
    import struct

    if len(data) < 64 or data[:4] != b"\x7fELF":
        return "not an ELF shared library"
    if data[4] != 2 or data[5] != 1:
        return "not a 64-bit little-endian ELF library"
    machine = struct.unpack_from("<H", data, 18)[0]
    want = _ELF_MACHINES.get(platform.machine().lower())
    if want is not None and machine != want:
        return f"built for another processor (ELF machine {machine})"
    phoff, shoff = struct.unpack_from("<QQ", data, 0x20)
    phentsize, phnum, shentsize, shnum = struct.unpack_from("<HHHH", data, 0x36)
    if phoff + phnum * phentsize > len(data) or shoff + shnum * shentsize > len(data):
        return "truncated (its headers point past the end of the file)"
    for k in range(phnum):
        base = phoff + k * phentsize
        off, filesz = struct.unpack_from("<Q", data, base + 8)[0], \
            struct.unpack_from("<Q", data, base + 32)[0]
        if off + filesz > len(data):
            return "truncated (a segment extends past the end of the file)"
    return None


def check_fmu_archive(path: str | Path, model_identifier: str, label: str | None = None) -> None:
    """Check what FMPy would trip over only when the FMU is opened, with a one-line
    :class:`FmuFileError` naming ``label`` (default: the path): an archive entry with an absolute
    path or ``..`` (it would be written outside the extraction folder), no co-simulation binary for
    this platform, or a binary that is damaged (on Linux: not a whole ELF library for this
    processor)."""
    import sys
    import zipfile

    from fmpy import platform as fmi_platform
    from fmpy import sharedLibraryExtension

    p = Path(path)
    name = label or str(p)
    try:
        st = p.stat()
        key = (str(p.resolve()), st.st_mtime_ns, st.st_size, model_identifier)
    except OSError:
        raise FmuFileError(f"FMU file '{name}' does not exist{_build_hint(p)}") from None
    if key in _CHECKED:
        return
    try:
        with zipfile.ZipFile(p) as z:
            names = z.namelist()
            bad = [n for n in names if _unsafe_entry(n)]
            if bad:
                raise FmuFileError(f"'{name}' is not a usable FMU: archive entry '{bad[0]}' lies "
                                   f"outside the FMU (an absolute path or '..')")
            binary = f"binaries/{fmi_platform}/{model_identifier}{sharedLibraryExtension}"
            if binary not in names:
                have = sorted({n.split("/")[1] for n in names
                               if n.startswith("binaries/") and n.count("/") >= 2})
                raise FmuFileError(f"'{name}' has no binary for this platform: '{binary}' is "
                                   f"missing (binaries for: {', '.join(have) or 'none'})")
            if sys.platform.startswith("linux"):
                why = _elf_problem(z.read(binary))
                if why:
                    raise FmuFileError(f"'{name}': its binary '{binary}' is damaged: {why}")
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise FmuFileError(f"'{name}' is not a readable FMU: {exc}") from None
    _CHECKED[key] = None


def variable_rows(path: str | Path) -> list[tuple[str, str, str, str, str]]:
    """(name, causality, unit, start, description) of every variable, in model-description order."""
    md = _model_description(path)
    return [(v.name, v.causality or "local", v.unit or "1", "" if v.start is None else str(v.start),
             (v.description or "").rsplit(" [", 1)[0]) for v in md.modelVariables]


def format_variables(path: str | Path) -> str:
    """Plain-text table for ``robocosim inspect``."""
    md = _model_description(path)
    types = [v.type + (f" {v.declaredType.name}" if v.type == "Enumeration" and v.declaredType
                       else "") for v in md.modelVariables]
    rows = [r[:3] + (t,) + r[3:] for r, t in zip(variable_rows(path), types)]
    head = (f"{md.modelName}  (FMI {md.fmiVersion} co-simulation, GUID {md.guid}, "
            f"{len(rows)} variables; {_default_experiment(md.defaultExperiment)})")
    cols = ("name", "causality", "unit", "type", "start")
    widths = [max(len(r[i]) for r in rows + [cols]) for i in range(len(cols))]
    lines = [head, "  ".join(h.ljust(w) for h, w in zip(cols, widths)) + "  description"]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r[:5], widths)) + "  " + r[5] for r in rows]
    return "\n".join(lines)


def _default_experiment(de) -> str:
    """"default experiment 0 .. 10 s, step 0.1 s", leaving out what the FMU does not declare."""
    if de is None or (de.startTime, de.stopTime, de.stepSize) == (None, None, None):
        return "no default experiment"
    text = f"default experiment {de.startTime or 0} .. {de.stopTime} s" if de.stopTime is not None \
        else f"default experiment from {de.startTime or 0} s (no stop time)"
    return text + (f", step {de.stepSize} s" if de.stepSize is not None else ", no step size")


def _markdown(path: Path) -> str:
    md = _model_description(path)
    out = [f"## {md.modelName}", "", md.description or "", ""]
    flags = md.coSimulation
    out += ["Capabilities: "
            f"canHandleVariableCommunicationStepSize={flags.canHandleVariableCommunicationStepSize}, "
            f"canGetAndSetFMUstate={flags.canGetAndSetFMUstate}, "
            f"canSerializeFMUstate={flags.canSerializeFMUstate}. Default experiment: 0 .. "
            f"{md.defaultExperiment.stopTime} s, step {md.defaultExperiment.stepSize} s.", ""]
    deps = {o.variable.name: o.dependencies for o in md.outputs}
    any_dep = any(deps.values())
    out.append("Outputs " + ("depend directly on every input (direct feedthrough)." if any_dep
                             else "depend on no input (no direct feedthrough)."))
    out += ["", "| name | causality | unit | start | description |", "|---|---|---|---|---|"]
    out += [f"| `{r[0]}` | {r[1]} | {r[2]} | {r[3]} | {r[4]} |" for r in variable_rows(path)]
    return "\n".join(out) + "\n"


STANDALONE = """## Running each FMU on its own

`robocosim build` also writes two input files recorded from a 2 s closed-loop run (the sampled loop
at 1 ms): `RobotPlant_input.csv` (the joint moments `u1..u3`) and `CooperativeController_input.csv`
(the measurements `q1 .. dF_n`). FMPy drives each FMU with them:

    fmpy simulate fmus/RobotPlant.fmu --input-file fmus/RobotPlant_input.csv \\
        --stop-time 2 --step-size 0.001 --output-file plant_out.csv
    fmpy simulate fmus/CooperativeController.fmu --input-file fmus/CooperativeController_input.csv \\
        --stop-time 2 --step-size 0.001 --output-file controller_out.csv

(or `fmpy.simulate_fmu(..., input=numpy.genfromtxt(file, delimiter=",", names=True))` from Python).
FMPy interpolates inputs linearly between the recorded points, so the plant driven open loop only
approximates the closed-loop trajectory.

## What a host needs

Any FMI 2.0 co-simulation host on Linux x86-64 (FMPy, libcosim, a C/C++ importer, an out-of-process
FMU proxy), and on the machine an installation of the Python version that built the FMUs (3.11
or newer, recorded in the FMU's `resources/robocosim_build.json`) with its shared library (`libpython3.X.so.1.0`). Nothing else: no Python packages, no `LD_PRELOAD`, no
`PYTHONPATH`, no call of any function of this project.

* The FMU's binary is robocosim's own (`orchestration/fmu_runtime/fmi2.c`, compiled by
  `robocosim build`); the model description comes from pythonfmu 0.7.0. The binary links no
  Python: in a Python host it uses the host's interpreter, otherwise it loads the libpython whose
  path was recorded at build time, else the one its soname finds, and starts an interpreter with
  the building Python's prefix as home (else the first folder above libpython that holds the
  standard library, or `PYTHONHOME` if set). It installs no signal handlers and never finalizes
  that interpreter; nothing of it runs at exit.
* The model code runs from the FMU's own `resources/` (`plant_src/`, `controller_src/`,
  pythonfmu's Python package and the slave base), read into memory at `fmi2Instantiate` and
  imported under module names private to the FMU's content. Modules of the same names in the host
  (a checkout, another build of the FMU) are neither used nor touched; two different builds run side
  by side in one process; the unzip folder may be deleted after instantiation. Plain Python only
  (no NumPy/SciPy at run time).
* Instantiate, run and free any number of times in one process.
* Refused at `fmi2Instantiate` with one logged message that names what is missing: no libpython of
  the build's Python version, a host process running another Python version, a GUID of another
  build, model exchange.

Tests that prove it (`tests/test_fmu_hosts.py`, `tests/test_fmu_c_host.py`): `fmpy.simulate_fmu`
three times in a venv with only fmpy and pythonfmu; host packages of the same names that fail on
import; `tests/c_host/host.c`, a plain C program that loads both FMUs with `dlopen`, runs the
closed loop bit for bit equal to the Python run and exits 0, also under valgrind without an invalid
access in the FMUs' libraries.

## Status of refused input

The binary turns an exception in a callback into fmi2Error with the traceback logged, but these
adapters never raise: every refusal
is logged at once through the FMI logger with status fmi2Error, naming the variable and the value,
and `fmi2DoStep`, the one call that can return a non-OK status without an exception, returns
fmi2Discard (with fmi2Terminated) for as long as the cause stands:

| case | logged at | status |
|---|---|---|
| invalid parameter value (negative stiffness, NaN gain, non-positive internal step, ...); the value is not taken | `fmi2SetReal` / `fmi2SetInteger` | every `fmi2DoStep`: fmi2Discard |
| a parameter set after initialization | `fmi2SetReal` / `fmi2SetInteger` | every `fmi2DoStep`: fmi2Discard |
| inconsistent parameters (e.g. `lc2 > l2`); outputs read NaN | `fmi2ExitInitializationMode` | every `fmi2DoStep`: fmi2Discard |
| a non-finite input | `fmi2DoStep` | fmi2Discard (stepping resumes once the input is finite) |
| a non-positive or non-finite communication step | `fmi2DoStep` | fmi2Discard |
| a failure inside the model (traceback logged) | `fmi2DoStep` | fmi2Discard |

Note for FMPy users with several FMUs in one process: `fmpy.logging.addLoggerProxy` (used by
`simulate_fmu`) is process-global and delivers every instance's messages to the logger of the last
one instantiated; pass plain `fmi2CallbackFunctions` to keep messages apart.
"""


def fmus_readme(fmu_dir: str | Path) -> str:
    d = Path(fmu_dir)
    parts = ["# FMUs", "",
             "Build output of `robocosim build` (or `make fmus`): `RobotPlant.fmu` and "
             "`CooperativeController.fmu`, FMI 2.0 co-simulation, from `plant_src/` and "
             "`controller_src/`. This file is generated from their model descriptions by the "
             "same command; do not edit it.", "",
             "Connect plant outputs to the controller's inputs of the same names (`q1 .. dq3`, "
             "`F_x`, `F_y`, `F_n`, `dF_n`) and the controller's `u1..u3` to the plant's inputs.", "",
             STANDALONE]
    for name in ("RobotPlant", "CooperativeController"):
        parts.append(_markdown(d / f"{name}.fmu"))
    return "\n".join(parts)


def write_examples(fmu_dir: str | Path, stop_time: float = 2.0) -> list[Path]:
    """Input CSVs for the standalone runs, recorded from the in-process sampled loop."""
    from controller_src import INPUT_NAMES

    from .inprocess import run_sampled
    from .scenario import Scenario

    r = run_sampled(Scenario.paper(), 1e-3, stop_time=stop_time)
    d = Path(fmu_dir)
    written = []
    for fname, cols in (("RobotPlant_input.csv", [f"controller.u{i}" for i in (1, 2, 3)]),
                        ("CooperativeController_input.csv", [f"plant.{n}" for n in INPUT_NAMES])):
        data = np.column_stack([r["time"]] + [r[c] for c in cols])
        header = ",".join(["time"] + [c.split(".", 1)[1] for c in cols])
        np.savetxt(d / fname, data, delimiter=",", header=header, comments="", fmt="%.17g")
        written.append(d / fname)
    return written
