"""The examples run as a user runs them (short stop times), the notebook is executed, and
``CoSimResult.to_pandas`` gives the signals bit for bit."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"


def _fmus_in(folder: Path, built_fmus) -> Path:
    d = folder / "fmus"
    d.mkdir(parents=True, exist_ok=True)
    for path in built_fmus.values():
        shutil.copy2(path, d / path.name)
    return d


def _example(name: str, cwd: Path, *args: str) -> str:
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 0, f"{name} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


def test_every_example_has_a_test():
    scripts = sorted(p.name for p in EXAMPLES.iterdir() if p.suffix in (".py", ".ipynb"))
    assert scripts == [
        "cosimulation.py",
        "export_fmus.py",
        "step_size_study.ipynb",
        "step_size_study.py",
    ]


@pytest.mark.fmus
@pytest.mark.slow
def test_export_fmus(tmp_path):
    out = _example("export_fmus.py", tmp_path, "out", "--stop-time", "0.2")
    d = tmp_path / "out"
    for name in (
        "RobotPlant.fmu",
        "CooperativeController.fmu",
        "README.md",
        "RobotPlant_input.csv",
        "CooperativeController_input.csv",
        "paper.ssp",
    ):
        assert (d / name).is_file() and f"wrote out/{name}" in out
    assert "FMPy ran RobotPlant.fmu open loop to 0.2 s" in out
    # fmus/README.md's stand-alone command: every input of the plant has a column (no warnings)
    fmpy = subprocess.run(
        [str(Path(sys.executable).parent / "fmpy"), "simulate", "RobotPlant.fmu"]
        + ["--input-file", "RobotPlant_input.csv", "--stop-time", "0.2", "--step-size", "0.001"]
        + ["--output-file", "plant_out.csv"],
        cwd=d,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert fmpy.returncode == 0 and "missing input" not in fmpy.stdout + fmpy.stderr, fmpy.stdout
    assert (d / "plant_out.csv").stat().st_size > 0
    # the archive is a system robocosim (and any SSP tool) reads back
    from orchestration import load_ssp

    system = load_ssp(d / "paper.ssp")
    assert sorted(i.name for i in system.instances) == ["controller", "plant"]


@pytest.mark.slow
def test_cosimulation(tmp_path, built_fmus):
    _fmus_in(tmp_path, built_fmus)
    out = _example("cosimulation.py", tmp_path, "--stop-time", "0.5")
    assert "co-simulation: 501 rows to t = 0.5 s, 1000 doStep calls (both FMUs)" in out
    diff = float(out.split("max |F_n - F_n monolithic| = ")[1].split()[0])
    assert 0 < diff < 1.0  # N: the first contact's coupling error at H = 1 ms
    assert "after the start-up transient:" in out and "controller.F_d" in out


@pytest.mark.fmus
def test_cosimulation_builds_missing_fmus(tmp_path):
    """From a folder without FMUs, as a new user runs it: paper_system(build=True) builds them."""
    out = _example("cosimulation.py", tmp_path, "--stop-time", "0.01", "--fmu-dir", "new")
    assert "co-simulation: 11 rows" in out
    assert sorted(p.name for p in (tmp_path / "new").glob("*.fmu")) == [
        "CooperativeController.fmu",
        "RobotPlant.fmu",
    ]


@pytest.mark.slow
def test_step_size_study_script(tmp_path, built_fmus):
    _fmus_in(tmp_path, built_fmus)
    out = _example(
        "step_size_study.py", tmp_path, "s", "--stop-time", "0.4", "--steps", "1/2000,1/1000"
    )
    table = [ln.split() for ln in out.splitlines() if ln.startswith(("gauss-seidel ", "jacobi "))]
    assert [(r[0], r[1], r[2]) for r in table] == [
        ("gauss-seidel", "0.500", "stable"),
        ("gauss-seidel", "1.000", "stable"),
        ("jacobi", "0.500", "stable"),
        ("jacobi", "1.000", "stable"),
    ]
    assert all(float(r[3]) > 0 for r in table)
    assert len(table[1]) == 5 and len(table[0]) == 4  # an order only against a finer step
    assert (tmp_path / "s" / "runs.csv").is_file() and (tmp_path / "s" / "report.md").is_file()


@pytest.mark.slow
def test_step_size_study_notebook(tmp_path, built_fmus):
    """The notebook runs by the command README.md gives, from a repository's root, writing only
    into examples/out/ (ignored by git)."""
    nbformat = pytest.importorskip("nbformat")
    pytest.importorskip("nbclient")
    _fmus_in(tmp_path, built_fmus)
    (tmp_path / "examples" / "out").mkdir(parents=True)  # a clone has it (its .gitkeep)
    shutil.copy2(EXAMPLES / "step_size_study.ipynb", tmp_path / "examples")
    nb = nbformat.read(EXAMPLES / "step_size_study.ipynb", as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), (
        "the notebook is kept without outputs"
    )
    readme = (ROOT / "README.md").read_text()
    command = re.search(r"`(jupyter execute examples/step_size_study\.ipynb[^`]*)`", readme)
    assert command, "README.md gives the notebook's command"
    argv = shlex.split(command.group(1))
    argv[0] = str(Path(sys.executable).parent / argv[0])  # this environment's jupyter
    r = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "examples").iterdir()) == [
        "out",
        "step_size_study.ipynb",
    ]
    ignored = subprocess.run(
        ["git", "check-ignore", "-q", "examples/out/study-notebook/runs.csv"], cwd=ROOT
    )
    assert ignored.returncode == 0 and (EXAMPLES / "out" / ".gitkeep").is_file()
    assert (tmp_path / "examples" / "out" / "study-notebook" / "runs.csv").is_file()
    nb = nbformat.read(tmp_path / "examples" / "out" / "step_size_study.ipynb", as_version=4)
    text = "".join(
        o.get("text", "") + str(o.get("data", {}).get("text/plain", ""))
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.outputs
    )
    assert "gauss-seidel  H =  0.25 ms  stable" in text
    assert "jacobi        H =  1.00 ms  stable" in text
    images = [o for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
    assert len(images) == 1  # the error-against-step plot
    assert (tmp_path / "examples" / "out" / "study-notebook" / "report.md").is_file()


# ------------------------------------------------------------------ CoSimResult.to_pandas


def _result():
    from orchestration import CoSimResult

    sig = np.zeros(4, dtype=[("time", "f8"), ("plant.F_n", "f8"), ("plant.mode", "i4")])
    sig["time"] = [0.0, 0.1, 0.2, 0.30000000000000004]
    sig["plant.F_n"] = [1 / 3, np.pi, -0.0, 1e-300]
    sig["plant.mode"] = [0, 1, 2, 3]
    return CoSimResult(sig, {"scheme": "jacobi", "step": "1/10"})


def test_to_pandas_keeps_every_bit():
    pd = pytest.importorskip("pandas")
    res = _result()
    frame = res.to_pandas()
    assert isinstance(frame, pd.DataFrame)
    assert frame.index.name == "time" and list(frame.columns) == ["plant.F_n", "plant.mode"]
    assert frame.index.to_numpy().tobytes() == res.signals["time"].tobytes()
    assert frame["plant.F_n"].to_numpy().tobytes() == res.signals["plant.F_n"].tobytes()
    assert frame["plant.mode"].dtype == np.int32
    assert frame.attrs["scheme"] == "jacobi"
    assert res.to_dataframe().equals(frame)


def test_to_pandas_without_pandas_says_so(monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas raises ImportError
    with pytest.raises(ImportError) as info:
        _result().to_pandas()
    msg = str(info.value)
    assert "\n" not in msg and "pandas" in msg and "pip install pandas" in msg
