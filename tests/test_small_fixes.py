"""Small things of issue 13: the README's Jacobi example, paper_system from another folder, a
closed pipe, the printed metrics, pyproject's package list."""

from __future__ import annotations

import shlex
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from cli_helpers import robocosim

ROOT = Path(__file__).resolve().parent.parent


def test_paper_system_from_another_folder_says_how_to_build(tmp_path, monkeypatch):
    from orchestration import cosimulate
    from orchestration.errors import InputError
    from orchestration.paper.wiring import paper_system

    monkeypatch.chdir(tmp_path)
    system = paper_system("fmus")  # a description: nothing read yet (studies use this)
    with pytest.raises(InputError) as info:
        cosimulate(system, "1/1000", stop_time=0.01)
    msg = str(info.value)
    assert "FMU file 'fmus/RobotPlant.fmu' does not exist" in msg
    assert f"seen from {tmp_path}" in msg
    assert "paper_system('fmus', build=True)" in msg and "robocosim build --fmu-dir fmus" in msg
    assert "\n" not in msg


def test_paper_system_builds_what_is_missing(tmp_path, monkeypatch, built_fmus):
    from orchestration.paper.wiring import paper_system

    monkeypatch.chdir(tmp_path)
    (tmp_path / "fmus").mkdir()
    shutil.copy(built_fmus["RobotPlant"], tmp_path / "fmus")
    system = paper_system("fmus", build=True)
    assert (tmp_path / "fmus" / "CooperativeController.fmu").is_file()
    assert [i.name for i in system.instances] == ["plant", "controller"]
    system.resolve()  # both FMUs readable


def test_inspect_into_a_closed_pipe_is_quiet(built_fmus):
    fmu = str(built_fmus["RobotPlant"])
    # far more than a pipe buffer, so the writer meets the closed pipe
    cmd = [sys.executable, "-m", "orchestration", "inspect"] + [fmu] * 60
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read().decode()
    code = proc.wait(timeout=120)
    assert first.startswith(b"RobotPlant")
    assert err == "" and code == 141


def test_printed_metrics_name_their_window_and_units():
    from orchestration.paper.metrics import format_metrics

    text = format_metrics(
        {
            "max_abs_force_error": 9.74,
            "mean_delta_in_defect": 5.01e-4,
            "max_tangential_error": 8.4e-4,
            "defect_time_s": 12.39,
        }
    )
    lines = {ln.split()[0]: ln for ln in text.splitlines()}
    assert (
        "t >= 3 s" in lines["max_abs_force_error"] and "transient" in lines["max_abs_force_error"]
    )
    assert lines["mean_delta_in_defect"].split()[1:3] == ["0.501", "mm"]
    assert lines["max_tangential_error"].split()[1:3] == ["0.84", "mm"]
    assert "shorter than the tool's whole passage" in lines["defect_time_s"]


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
