"""A non-Python host (C, compiled with gcc here) runs both FMUs and exits cleanly; of each FMI
version ([fmi2], [fmi3])."""

from __future__ import annotations

import shutil
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from c_fmus import host_environment
from c_hosts import host_args
from fmpy import read_model_description

from orchestration.paper.sampled import run_sampled
from orchestration.paper.scenario import Scenario

HERE = Path(__file__).resolve().parent
N_STEPS = 200
STEP = Fraction(1, 1000)

pytestmark = pytest.mark.skipif(
    shutil.which("gcc") is None or not sys.platform.startswith("linux"), reason="needs gcc on Linux"
)


@pytest.mark.gcc
def test_c_host_runs_both_fmus_matches_fmpy_and_exits_cleanly(fmi, host, tmp_path):
    """The C host of each FMI version runs the pair bit for bit like the sampled reference, and
    the plant refuses a model description of another build (its GUID or instantiation token)."""
    run = dict(capture_output=True, text=True, env=host_environment(), timeout=300, cwd=tmp_path)
    r = subprocess.run(host_args(host, fmi.fmus, tmp_path, N_STEPS), **run)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (
        "running the plain Python" not in r.stderr
    )  # the compiled models load without Python's libs
    rows = np.array([[float(v) for v in line.split(",")] for line in r.stdout.splitlines()])
    md = read_model_description(str(fmi.fmus["RobotPlant"]))
    pout = [v.name for v in md.modelVariables if v.causality == "output"]
    ref = run_sampled(Scenario.paper(), STEP, stop_time=float(N_STEPS * STEP))
    expected = np.column_stack([ref[f"plant.{n}"] for n in pout])[1:]
    assert rows.shape == (N_STEPS, len(pout))
    assert np.array_equal(rows, expected)  # the same interpreter code: bit for bit
    r = subprocess.run(host_args(host, fmi.fmus, tmp_path / "t", 0, "{not-this-build}"), **run)
    token = "fmuGUID" if fmi.version == 2 else "instantiationToken"
    assert r.returncode == fmi.refused, r.stderr
    assert f"{token} {{not-this-build}} does not match" in r.stderr, r.stderr
