"""What a wheel gets: pyproject declares every package that exists, the C sources as package data,
the license as SPDX text."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_pyproject_declares_what_exists():
    from setuptools import find_packages

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert isinstance(meta["project"]["license"], str)  # SPDX, not the deprecated table
    # every folder of .py files under the three packages is a package the wheel gets (else a
    # wheel lacks it, or setuptools warns); the C source the FMU build compiles is package data
    found = set(
        find_packages(ROOT, include=meta["tool"]["setuptools"]["packages"]["find"]["include"])
    )
    for top in ("plant_src", "controller_src", "orchestration"):
        for f in (ROOT / top).rglob("*.py"):
            if "__pycache__" not in f.parts:
                assert ".".join(f.parent.relative_to(ROOT).parts) in found, f
    assert "fmi2.c" in meta["tool"]["setuptools"]["package-data"]["orchestration.fmu_runtime"]
