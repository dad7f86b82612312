"""``fmus/README.md`` and the example input files, written from the built paper FMUs by ``robocosim build``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orchestration.fmi.inspect import _model_description, variable_rows
from orchestration.paper.connections import sources_of
from orchestration.paper.fmus import PAPER_FMUS


def _markdown(path: Path) -> str:
    md = _model_description(path)
    out = [f"## {md.modelName}", "", md.description or "", ""]
    flags = md.coSimulation
    out += [
        "Capabilities: "
        f"canHandleVariableCommunicationStepSize={flags.canHandleVariableCommunicationStepSize}, "
        f"canGetAndSetFMUstate={flags.canGetAndSetFMUstate}, "
        f"canSerializeFMUstate={flags.canSerializeFMUstate}. Default experiment: 0 .. "
        f"{md.defaultExperiment.stopTime} s, step {md.defaultExperiment.stepSize} s.",
        "",
    ]
    deps = {o.variable.name: o.dependencies for o in md.outputs}
    any_dep = any(deps.values())
    out.append(
        "Outputs "
        + (
            "depend directly on every input (direct feedthrough)."
            if any_dep
            else "depend on no input (no direct feedthrough)."
        )
    )
    out += ["", "| name | causality | unit | start | description |", "|---|---|---|---|---|"]
    out += [f"| `{r[0]}` | {r[1]} | {r[2]} | {r[3]} | {r[4]} |" for r in variable_rows(path)]
    return "\n".join(out) + "\n"


STANDALONE = """## Running each FMU on its own

`robocosim build` also writes two input files recorded from a 2 s closed-loop run (the sampled loop
at 1 ms): `RobotPlant_input.csv` (the joint moments `u1..u3`, their slopes to the next sample
`du1..du3` and `ddu1..ddu3` = 0) and `CooperativeController_input.csv`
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

* The FMU's binary is robocosim's own (`orchestration/fmu_runtime/fmi2.c` on the
  version-independent core `cosim_core.c`, compiled by `robocosim build`); the model description comes from pythonfmu 0.7.0. The binary links no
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
fmi2Discard (with fmi2Terminated) for as long as the cause stands. Before a call reaches the
model, the binary checks the instance pointer, the call against the FMI state machine and a step's
start against the instance's time, and refuses with fmi2Error and one logged line (the last rows):

| case | logged at | status |
|---|---|---|
| invalid parameter value (negative stiffness, NaN gain, non-positive internal step, ...); the value is not taken | `fmi2SetReal` / `fmi2SetInteger` | every `fmi2DoStep`: fmi2Discard |
| a parameter set after initialization | `fmi2SetReal` / `fmi2SetInteger` | every `fmi2DoStep`: fmi2Discard |
| inconsistent parameters (e.g. `lc2 > l2`); outputs read NaN | `fmi2ExitInitializationMode` | every `fmi2DoStep`: fmi2Discard |
| a non-finite input | `fmi2DoStep` | fmi2Discard (stepping resumes once the input is finite) |
| a non-positive or non-finite communication step | `fmi2DoStep` | fmi2Discard |
| a failure inside the model (traceback logged) | `fmi2DoStep` | fmi2Discard |
| a call the instance's state does not allow (`fmi2DoStep` before `fmi2ExitInitializationMode` or after `fmi2Terminate`, values read before `fmi2EnterInitializationMode`, ...) | that call | fmi2Error, nothing changed |
| `fmi2DoStep` from another time than where the last step ended (backwards or ahead; rounding of the time is accepted) | `fmi2DoStep` | fmi2Error, nothing changed |
| a NULL or freed instance pointer | (nothing to log to) | fmi2Error, never dereferenced |
| an exception out of a step (a slave script that does not catch it; these adapters do) | `fmi2DoStep` | fmi2Error; then only `fmi2SetFMUstate`, `fmi2Reset`, reads and `fmi2FreeInstance` |
| an `fmi2Reset` that fails | `fmi2Reset` | fmi2Error; then only `fmi2FreeInstance` |
| serialized bytes of another FMU or build | `fmi2DeSerializeFMUstate` | fmi2Error |

Note for FMPy users with several FMUs in one process: `fmpy.logging.addLoggerProxy` (used by
`simulate_fmu`) is process-global and delivers every instance's messages to the logger of the last
one instantiated; pass plain `fmi2CallbackFunctions` to keep messages apart.
"""


FMI3 = """## FMI 3.0 variants (`fmi3/`)

`robocosim build` (`--fmi-version all`, the default) also writes `fmi3/RobotPlant.fmu` and
`fmi3/CooperativeController.fmu`: FMI 3.0 co-simulation FMUs of the same slave classes, with the
same parameters, units (`UnitDefinitions`), ports, default experiment, output dependencies and
`canGetAndSetFMUState` / `canSerializeFMUState` (the complete state). Their model description is
the FMI 2.0 one translated (`orchestration/fmi/build3.py`: Real -> Float64, Integer -> Int32, the
independent variable `time` added, dependencies by value reference), their binary is
`orchestration/fmu_runtime/fmi3.c` on the same Python embedding and loader as the FMI 2.0 one, and
their `instantiationToken` is derived from the content; the binary refuses any other token, model
exchange and scheduled execution with one logged message. Ports are scalars (no FMI 3.0 arrays).
Everything said above of the FMI 2.0 FMUs holds for them (own code, any number of runs in one
process, refusals logged with fmi3Error and `fmi3DoStep` returning fmi3Discard with
`terminateSimulation`), and their numbers are the same bit for bit: the closed loop through them,
or through one of each version, equals the FMI 2.0 run (`tests/test_fmi3.py`, 10 s at 1 ms).
Hosts tried: FMPy (`simulate_fmu` twice in one process, the robocosim master) and a plain C program
against the standard's headers (`tests/c_host/host3.c`).

Which to pick: the FMI 2.0 FMUs for hosts that only import FMI 2.0 (libcosim, which this project
tests, and older tools) and SSP 1.0 files; the FMI 3.0 ones for hosts that expect FMI 3.0. The
robocosim master runs either, or both mixed in one system, at the same cost.

pythonfmu3 0.3.4, the FMI 3.0 sibling of pythonfmu, is not used, and its native binary shares two
of pythonfmu 0.7's three native defects (read in its C++ source): every Python exception in a
callback becomes fmi3Fatal (`handle_py_exception` throws a FatalError), and its library finalizes
Python from an ELF destructor (`finalizePythonInterpreter`) at process exit; the dropped module
reference is not in its constructor (the imported module's reference is released once). It also puts the FMU's resources on the host's `sys.path`.
This project's binary has none of these.
"""


def fmus_readme(fmu_dir: str | Path) -> str:
    d = Path(fmu_dir)
    parts = [
        "# FMUs",
        "",
        "Build output of `robocosim build` (or `make fmus`): `RobotPlant.fmu` and "
        "`CooperativeController.fmu`, FMI 2.0 co-simulation, from `plant_src/` and "
        "`controller_src/`. This file is generated from their model descriptions by the "
        "same command; do not edit it.",
        "",
        "Connect plant outputs to the controller's inputs of the same names (`q1 .. dq3`, "
        "`F_x`, `F_y`, `F_n`, `dF_n`) and the controller's `u1..u3` to the plant's inputs.",
        "",
        STANDALONE,
        FMI3,
    ]
    for fmu in PAPER_FMUS.values():
        parts.append(_markdown(d / fmu.file_name))
    return "\n".join(parts)


def write_examples(fmu_dir: str | Path, stop_time: float = 2.0) -> list[Path]:
    """Input CSVs for the standalone runs, recorded from the in-process sampled loop."""
    from orchestration.paper.sampled import run_sampled
    from orchestration.paper.scenario import Scenario

    r = run_sampled(Scenario.paper(), 1e-3, stop_time=stop_time)
    d = Path(fmu_dir)
    t = r["time"]
    u = [r[c] for c in sources_of("plant")]  # the moments u1..u3
    # the plant's rate ports: the slope to the next sample, so that inside each step the plant
    # follows the ramp FMPy interpolates between the samples (and FMPy has a value for every input)
    du = [np.r_[np.diff(x) / np.diff(t), 0.0] if len(t) > 1 else np.zeros_like(x) for x in u]
    plant = [f"u{i}" for i in (1, 2, 3)] + [f"du{i}" for i in (1, 2, 3)]
    plant += [f"ddu{i}" for i in (1, 2, 3)]
    written = []
    for fmu in PAPER_FMUS.values():
        fname, cols = f"{fmu.name}_input.csv", sources_of(fmu.instance)
        names = [c.split(".", 1)[1] for c in cols]
        values = [r[c] for c in cols]
        if fmu.instance == "plant":  # and its rate ports (second derivatives zero)
            names, values = names + plant[3:], values + du + [np.zeros_like(t)] * 3
        data = np.column_stack([t, *values])
        header = ",".join(["time", *names])
        np.savetxt(d / fname, data, delimiter=",", header=header, comments="", fmt="%.17g")
        written.append(d / fname)
    return written
