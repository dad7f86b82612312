"""Every benchmark writes its record (benchmarks/record.py): a quick smoke run of each, through
benchmarks/run_all.py, into a temporary folder (never into docs/measurements)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "benchmarks"
sys.path.insert(0, str(BENCH))

import record  # noqa: E402
import run_all  # noqa: E402

#: benchmarks that must exist (a renamed or lost one fails here, not silently)
KNOWN = {
    "adaptive_work_precision",
    "compiled_speed",
    "fmu_overhead",
    "integrator_accuracy",
    "master_overhead",
    "model_cost",
    "output_speed",
    "recording_memory",
    "ssp_vs_fmpy",
    "startup",
    "stability_limits",
    "study_parallel",
}
DATE = re.compile(r"^- Date: \d{4}-\d\d-\d\d \d\d:\d\d:\d\d UTC$", re.M)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """All benchmarks, quick, 3 at a time, into a temporary folder: (folder, process)."""
    out = tmp_path_factory.mktemp("measurements")
    env = {k: v for k, v in os.environ.items() if k != record.ENV_DIR}
    proc = subprocess.run(
        [sys.executable, str(BENCH / "run_all.py"), "--quick", "--jobs", "3"]
        + ["--measurements-dir", str(out)],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=600,
    )
    return out, proc


def test_every_benchmark_is_run():
    assert KNOWN <= set(run_all.benchmarks())


@pytest.mark.slow
def test_run_all_succeeds(quick_run):
    out, proc = quick_run
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


@pytest.mark.parametrize("name", run_all.benchmarks())
@pytest.mark.slow
def test_benchmark_writes_its_record(quick_run, name):
    out, _ = quick_run
    md = (out / f"{name}.md").read_text()
    data = json.loads((out / f"{name}.json").read_text())
    assert DATE.search(md), md[:500]
    assert re.search(r"^- Machine: .+, \d+ cores, .+; Python 3\.\d+", md, re.M), md[:500]
    assert f"- Command: `python benchmarks/{name}.py " in md
    assert "--quick" in data["command"] and data["quick"] is True
    assert "Quick smoke run" in md
    header, rows = data["table"]["header"], data["table"]["rows"]
    assert header and rows and all(len(r) == len(header) for r in rows)
    assert record.markdown_table(header, rows[:0]).splitlines()[0] in md  # the table's header
    for key in ("cpu_model", "cores", "os", "python", "numpy", "fmpy"):
        assert data["machine"][key], key
    for r in data["ratios"]:
        assert f"- {r['name']} = " in md
        assert r["verdict"] in ("met", "NOT met", "no target", "not measured")


@pytest.mark.slow
def test_index_lists_every_record(quick_run):
    out, _ = quick_run
    index = (out / "README.md").read_text()
    for name in run_all.benchmarks():
        assert f"[{name}]({name}.md) (quick)" in index


def test_docs_measurements_are_real_runs():
    """The committed records come from full runs (make bench), one per benchmark."""
    folder = ROOT / "docs" / "measurements"
    index = (folder / "README.md").read_text()
    for name in run_all.benchmarks():
        path = folder / f"{name}.json"
        assert path.is_file(), f"no {path}: run 'python benchmarks/{name}.py' and commit its record"
        data = json.loads(path.read_text())
        assert data["quick"] is False, name
        assert f"[{name}]({name}.md)" in index and f"[{name}]({name}.md) (quick)" not in index


def test_quick_needs_a_folder(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != record.ENV_DIR}
    proc = subprocess.run(
        [sys.executable, str(BENCH / "ssp_vs_fmpy.py"), "--quick"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "--measurements-dir" in proc.stderr


def test_record_write(tmp_path, monkeypatch):
    monkeypatch.setenv(record.ENV_DIR, str(tmp_path))
    monkeypatch.setattr(sys, "argv", [str(BENCH / "x.py"), "--flag"])
    ratios = [
        record.Ratio("a / b", 1.2, 1.5),
        record.Ratio("c / d", 1.2, 1.5, ">="),
        record.Ratio("e / f", 3.0),
    ]
    path = record.write("x", "Title", ["item", "value"], [["one | two", 1.23456789]], ratios)
    md = path.read_text()
    assert md.startswith("# Title\n")
    assert "- Command: `python benchmarks/x.py --flag`" in md
    assert "| one \\| two | 1.235 |" in md
    assert "- a / b = 1.2 (target <= 1.5): met" in md
    assert "- c / d = 1.2 (target >= 1.5): NOT met" in md
    assert "- e / f = 3 : no target" not in md and "- e / f = 3: no target" in md
    data = json.loads((tmp_path / "x.json").read_text())
    assert [r["met"] for r in data["ratios"]] == [True, False, None]
    assert run_all.headline(data) == ("a / b = 1.2", "<= 1.5", "met")
    with pytest.raises(ValueError, match="cells"):
        record.write("x", "Title", ["a", "b"], [[1]])
    with pytest.raises(ValueError, match="compare"):
        record.Ratio("g", 1.0, 2.0, "<")
