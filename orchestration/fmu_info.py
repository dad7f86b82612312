"""Read an FMU's variables (``robocosim inspect``) and write ``fmus/README.md`` from the built FMUs.

The README is generated from the model descriptions by ``robocosim build``, so it cannot drift from
the FMUs; a test rebuilds and compares it with the committed copy. ``build`` also writes the two
example input files the README's standalone commands use.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["FmuFileError", "variable_rows", "format_variables", "fmus_readme", "write_examples"]


class FmuFileError(ValueError):
    """A missing or unreadable FMU file (the message names it)."""


def _model_description(path: str | Path):
    from fmpy import read_model_description

    p = Path(path)
    if not p.is_file():
        raise FmuFileError(f"FMU file '{p}' does not exist")
    try:
        return read_model_description(str(p))
    except Exception as exc:  # noqa: BLE001 - FMPy raises many kinds for a corrupt archive
        # one line: FMPy's validation lists one problem per line
        lines = [x.strip(" -") for x in str(exc).splitlines() if x.strip(" -")] or [repr(exc)]
        text = " ".join(lines[:1] + ["; ".join(lines[1:])] if len(lines) > 1 else lines)
        raise FmuFileError(f"'{p}' is not a readable FMU: {text}") from None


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

These are pythonfmu FMUs: the binary embeds the host's Python 3.11 interpreter, and the model code
runs in it (plain Python, no NumPy/SciPy at run time). A Python host (FMPy) needs nothing more. A
non-Python host (C/C++ importer, other tools) on Linux needs:

* `libpython3.11.so` loaded before the FMU (`LD_PRELOAD=$(python3 -c 'import sysconfig; print(sysconfig.get_config_var("LIBDIR"))')/libpython3.11.so`),
* `PYTHONHOME` pointing to that interpreter's prefix if it is not the system's,
* a call of each FMU library's exported `finalizePythonInterpreter()` after its last
  `fmi2FreeInstance` and before the process exits (see below), and
* nothing else: pythonfmu and the model packages travel in `resources/`.

`tests/test_fmu_c_host.py` proves it: `tests/c_host/host.c` (compiled with gcc in the test) loads both
FMUs with `dlopen`, runs 200 Gauss-Seidel steps of the closed loop, matches the FMPy run and exits
with status 0. Platforms: linux64 and win64 binaries are included; no macOS.

pythonfmu 0.7.0's library cannot be unloaded (`dlclose` keeps it), and at process exit it writes
into freed memory: its C++ static destructor frees the interpreter state first, then its ELF
destructor `finalizePythonInterpreter` decrements a reference count inside the freed block
(valgrind shows it for every process that instantiated one of these FMUs). Now and then that
corrupts glibc's free lists and the process aborts at exit with "corrupted double-linked list".
In a Python host the adapters avoid it themselves: each instance registers its library's
`finalizePythonInterpreter` as a Python exit handler, which runs before the C exit handlers while
the state is still valid (`plant_src.fmi_support.reset_native_state_at_exit`). In a non-Python host
the library itself runs the interpreter and finalizes it from that destructor, so the host has to
make the call, as `host.c` does.

## Status of refused input

pythonfmu 0.7 turns an exception in any callback into fmi2Fatal, and freeing such an instance
crashes the host at its next FMU call (measured here), so these adapters never raise. Every refusal
is logged at once through the FMI logger with status fmi2Error, naming the variable and the value,
and `fmi2DoStep`, the one call that can return a non-OK status without an exception, returns
fmi2Discard (with fmi2Terminated) for as long as the cause stands:

| case | logged at | status |
|---|---|---|
| invalid parameter value (negative stiffness, NaN gain, non-positive internal step, ...); the value is not taken | `fmi2SetReal` / `fmi2SetInteger` | every `fmi2DoStep`: fmi2Discard |
| a parameter set after initialization | `fmi2SetReal` / `fmi2SetInteger` | every `fmi2DoStep`: fmi2Discard |
| inconsistent parameters (e.g. `lc2 > l2`); outputs read NaN | `fmi2ExitInitializationMode` | every `fmi2DoStep`: fmi2Discard |
| a bundled package already imported in this process from a different source | `fmi2Instantiate` | every `fmi2DoStep`: fmi2Discard |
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
             "`CooperativeController.fmu`, FMI 2.0 co-simulation, built with pythonfmu 0.7.0 from "
             "`plant_src/` and `controller_src/`. This file is generated from their model "
             "descriptions by the same command; do not edit it.", "",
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
