"""The project's C test FMUs (tests/c_fmu/): compiled with gcc and packed into FMI 2.0
co-simulation FMUs (Linux only)."""

from __future__ import annotations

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
        subprocess.run(["gcc", "-shared", "-fPIC", "-O1", "-Wall", "-I", str(include), "-I",
                        str(SRC), "-o", str(lib), str(SRC / f"{name}.c")], check=True)
    return lib


def build_c_fmu(name: str, dest: Path, model_description: str | None = None,
                resources: dict[str, str] | None = None, fmu_name: str | None = None) -> Path:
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
    return {"counter": build_c_fmu("Counter", dest),
            "passthrough": build_c_fmu("Passthrough", dest),
            "resource": build_c_fmu("Resource", dest, resources={
                "data.txt": " ".join(repr(x) for x in RESOURCE_DATA) + "\n"})}
