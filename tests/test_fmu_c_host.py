"""A non-Python host (C, compiled with gcc here) runs both FMUs and exits cleanly."""

from __future__ import annotations

import shutil
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from c_fmus import host_environment
from fmpy import extract, read_model_description

from orchestration.paper.sampled import run_sampled
from orchestration.paper.scenario import Scenario

HERE = Path(__file__).resolve().parent
N_STEPS = 200
STEP = Fraction(1, 1000)

pytestmark = pytest.mark.skipif(
    shutil.which("gcc") is None or not sys.platform.startswith("linux"), reason="needs gcc on Linux"
)


@pytest.mark.gcc
def test_c_host_runs_both_fmus_matches_fmpy_and_exits_cleanly(built_fmus, tmp_path):
    exe = tmp_path / "host"
    subprocess.run(
        ["gcc", "-O1", "-o", str(exe), str(HERE / "c_host" / "host.c"), "-ldl"], check=True
    )
    dirs, guids, vr = {}, {}, {}
    for name, path in built_fmus.items():
        md = read_model_description(str(path))
        dirs[name] = extract(str(path), unzipdir=str(tmp_path / name))
        guids[name] = md.guid
        vr[name] = {v.name: v.valueReference for v in md.modelVariables}
        vr[name + ".outputs"] = [v.name for v in md.modelVariables if v.causality == "output"]
        vr[name + ".inputs"] = [v.name for v in md.modelVariables if v.causality == "input"]
    pout = vr["RobotPlant.outputs"]
    cin = vr["CooperativeController.inputs"]
    args = [
        str(exe),
        dirs["RobotPlant"],
        guids["RobotPlant"],
        dirs["CooperativeController"],
        guids["CooperativeController"],
        str(N_STEPS),
        str(STEP.denominator),
        ",".join(str(vr["RobotPlant"][n]) for n in pout),
        ",".join(str(pout.index(n)) for n in cin),
        ",".join(str(vr["CooperativeController"][n]) for n in cin),
        ",".join(str(vr["CooperativeController"][f"u{i}"]) for i in (1, 2, 3)),
        ",".join(str(vr["RobotPlant"][f"u{i}"]) for i in (1, 2, 3)),
    ]
    r = subprocess.run(
        args, capture_output=True, text=True, env=host_environment(), timeout=300, cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert (
        "running the plain Python" not in r.stderr
    )  # the compiled models load without Python's libs
    rows = np.array([[float(v) for v in line.split(",")] for line in r.stdout.splitlines()])
    ref = run_sampled(Scenario.paper(), STEP, stop_time=float(N_STEPS * STEP))
    expected = np.column_stack([ref[f"plant.{n}"] for n in pout])[1:]
    assert rows.shape == (N_STEPS, len(pout))
    assert np.array_equal(rows, expected)  # the same interpreter code: bit for bit
