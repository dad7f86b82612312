"""The project's C test FMUs (tests/c_fmu/): compiled with gcc and packed into FMI 2.0
co-simulation FMUs (Linux only)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import pytest

HERE = Path(__file__).resolve().parent
SRC = HERE / "c_fmu"

#: the numbers the Resource FMU reads from resources/data.txt
RESOURCE_DATA = [3.0, -1.25, 0.5, 42.0]


def needs_gcc() -> None:
    if shutil.which("gcc") is None or not sys.platform.startswith("linux"):
        pytest.skip("needs gcc on Linux")


def compile_c(name: str, dest: Path) -> Path:
    """``tests/c_fmu/<name>.c`` compiled into ``dest/<name>.so`` (once per folder)."""
    lib = dest / f"{name}.so"
    if not lib.exists():
        include = Path(fmpy.__file__).parent / "c-code"
        subprocess.run(
            [
                "gcc",
                "-shared",
                "-fPIC",
                "-O1",
                "-Wall",
                "-I",
                str(include),
                "-I",
                str(SRC),
                "-o",
                str(lib),
                str(SRC / f"{name}.c"),
            ],
            check=True,
        )
    return lib


def build_c_fmu(
    name: str,
    dest: Path,
    model_description: str | None = None,
    resources: dict[str, str] | None = None,
    fmu_name: str | None = None,
) -> Path:
    """An FMU of ``tests/c_fmu/<name>.c`` with the model description ``<name>.xml`` (or the text
    given) and ``resources`` (file name -> content) in ``dest``."""
    lib = compile_c(name, dest)
    fmu = dest / f"{fmu_name or name}.fmu"
    md = model_description if model_description is not None else (SRC / f"{name}.xml").read_text()
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", md)
        z.write(lib, f"binaries/linux64/{name}.so")
        for fname, text in (resources or {}).items():
            z.writestr(f"resources/{fname}", text)
    return fmu


def build_all(dest: Path) -> dict[str, Path]:
    """Counter, Passthrough and Resource (with its data file) in ``dest``."""
    return {
        "counter": build_c_fmu("Counter", dest),
        "passthrough": build_c_fmu("Passthrough", dest),
        "resource": build_c_fmu(
            "Resource",
            dest,
            resources={"data.txt": " ".join(repr(x) for x in RESOURCE_DATA) + "\n"},
        ),
    }


LEAKY_MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Leaky" guid="{{5b1e8e59-0c55-4d0e-9d56-4c0ffee00001}}"
    generationTool="robocosim tests" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Leaky" canHandleVariableCommunicationStepSize="true"
      canGetAndSetFMUstate="{state}" canNotUseMemoryManagementFunctions="true"/>
  <DefaultExperiment startTime="0" stopTime="1"/>
  <ModelVariables>
    <ScalarVariable name="y0" valueReference="0" causality="parameter" variability="fixed" initial="exact"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="h_discard" valueReference="1" causality="parameter" variability="fixed" initial="exact"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="2" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="3" causality="output" variability="continuous" initial="exact"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="t" valueReference="4" causality="output" variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="discards" valueReference="5" causality="output" variability="discrete" initial="exact"><Real start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies=""/>
      <Unknown index="6" dependencies=""/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
"""


def leaky_fmu(dest: Path, state: bool = True) -> Path:
    lib = dest / "Leaky.so"
    if not lib.exists():
        include = Path(fmpy.__file__).parent / "c-code"
        subprocess.run(
            [
                "gcc",
                "-shared",
                "-fPIC",
                "-O1",
                "-I",
                str(include),
                "-o",
                str(lib),
                str(HERE / "c_fmu" / "Leaky.c"),
            ],
            check=True,
        )
    fmu = dest / f"Leaky{'' if state else '_nostate'}.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", LEAKY_MD.format(state="true" if state else "false"))
        z.write(lib, "binaries/linux64/Leaky.so")
    return fmu


def host_environment() -> dict[str, str]:
    """A plain C process: no Python variables, nothing preloaded (the FMU finds Python itself)."""
    return {
        k: v
        for k, v in os.environ.items()
        if not k.startswith("PYTHON") and k not in ("LD_PRELOAD", "LD_LIBRARY_PATH")
    }
