"""Fault injection (issue 11): bad input is one line with exit status 2, algebraic loops are
reported, SSP sources stay inside the archive; a study's FMU copies, cache and workers hold only
honest results, and nothing in a study runs for ever.

Every test here failed on the code before the fix it covers.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import one_line_exit_2
from script_fmus import build_test_fmus, rewrite_archive
from system_files import loop_toml

from orchestration.cli.main import main
from orchestration.fmi.build import build_script_fmu
from orchestration.study import StudyConfig, executors, prepare, run_study, runner
from orchestration.system.files import load_system
from orchestration.system.ssp import export_ssp

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("fault_fmus")
    out = build_test_fmus(d)
    gain = out["gain"]
    so = "binaries/linux64/TestGain.so"

    def absolute(e):
        e["/tmp/robocosim-planted.txt"] = b"x"

    def no_binary(e):
        for n in [n for n in e if n.startswith("binaries/linux64/")]:
            del e[n]

    def damaged(e):
        e[so] = e[so][: len(e[so]) // 2]  # a truncated library

    out["absolute"] = rewrite_archive(gain, d / "AbsoluteGain.fmu", absolute)
    out["no_binary"] = rewrite_archive(gain, d / "NoBinaryGain.fmu", no_binary)
    out["damaged"] = rewrite_archive(gain, d / "DamagedGain.fmu", damaged)
    out["dir"] = d
    return out


# ---------------------------------------------------------------------- point 9: one line, exit 2
@pytest.mark.parametrize("stop", ["nan", "inf"])
def test_run_stop_time_nan_or_inf(fmus, tmp_path, capsys, stop):
    system = loop_toml(tmp_path / "s.toml", fmus["integrator"].name, fmus["gain"].name)
    shutil.copy(fmus["integrator"], tmp_path)
    shutil.copy(fmus["gain"], tmp_path)
    line = one_line_exit_2(
        capsys, "run", "--system", str(system), "--stop-time", stop, "--output", str(tmp_path / "o")
    )
    assert "--stop-time" in line and stop in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "head, needle",
    [
        ("stop_time = nan", "stop_time nan must be finite"),
        ('stop_time = "abc"', "stop_time 'abc' is not a number"),
    ],
)
def test_system_file_bad_stop_time(fmus, tmp_path, capsys, head, needle):
    system = loop_toml(tmp_path / "s.toml", str(fmus["integrator"]), str(fmus["gain"]), head)
    line = one_line_exit_2(capsys, "run", "--system", str(system), "--output", str(tmp_path / "o"))
    assert needle in line and "s.toml" in line


def test_system_file_fmu_not_a_string(fmus, tmp_path, capsys):
    system = loop_toml(tmp_path / "s.toml", str(fmus["integrator"]), "X")
    system.write_text(system.read_text().replace('fmu = "X"', "fmu = 3"))
    line = one_line_exit_2(capsys, "run", "--system", str(system), "--output", str(tmp_path / "o"))
    assert "instance 'gain'" in line and "fmu = 3" in line


@pytest.mark.parametrize(
    "which, needle",
    [
        ("absolute", "archive entry '/tmp/robocosim-planted.txt' lies outside the FMU"),
        ("no_binary", "no binary for this platform: 'binaries/linux64/TestGain.so' is missing"),
        ("damaged", "binary 'binaries/linux64/TestGain.so' is damaged: truncated"),
    ],
)
def test_unusable_fmu_archives(fmus, tmp_path, capsys, which, needle):
    system = loop_toml(tmp_path / "s.toml", str(fmus["integrator"]), str(fmus[which]))
    line = one_line_exit_2(
        capsys,
        "run",
        "--system",
        str(system),
        "--stop-time",
        "0.1",
        "--output",
        str(tmp_path / "o"),
    )
    assert needle in line and fmus[which].name in line and "instance 'gain'" in line
    assert not Path("/tmp/robocosim-planted.txt").exists() or which != "absolute"


def test_damaged_binary_inside_an_ssp_is_named_by_its_entry(fmus, tmp_path, capsys):
    ssp = export_ssp(
        load_system(loop_toml(tmp_path / "s.toml", str(fmus["integrator"]), str(fmus["gain"]))),
        tmp_path / "s.ssp",
    )
    bad = rewrite_archive(
        ssp,
        tmp_path / "bad.ssp",
        lambda e: e.__setitem__("resources/gain_TestGain.fmu", fmus["damaged"].read_bytes()),
    )
    line = one_line_exit_2(capsys, "run", "--system", str(bad), "--output", str(tmp_path / "o"))
    assert "component 'gain'" in line and "bad.ssp:resources/gain_TestGain.fmu" in line
    assert "is damaged" in line and "robocosim_ssp_" not in line


def test_inspect_fmu_without_default_experiment(fmus, capsys):
    # TestGain declares no DefaultExperiment (a valid FMI 2.0 FMU)
    with zipfile.ZipFile(fmus["gain"]) as z:
        assert "DefaultExperiment" not in z.read("modelDescription.xml").decode()
    assert main(["inspect", str(fmus["gain"])]) == 0
    out = capsys.readouterr().out
    assert "no default experiment" in out.splitlines()[0]


# ---------------------------------------------------------------------- point 12: messages
def test_header_is_not_printed_before_the_step_is_checked(fmus, tmp_path, capsys):
    system = loop_toml(tmp_path / "s.toml", str(fmus["integrator"]), str(fmus["gain"]))
    code = main(["run", "--system", str(system), "--step", "abc", "--output", str(tmp_path / "o")])
    out, err = capsys.readouterr()
    assert code == 2 and "step abc s" not in out, out
    assert "communication step 'abc'" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "edit, needle",
    [
        (('from = "integ.y"', 'from = "integ.u"'), "source 'integ.u' is an input, not an output"),
        (('to = "gain.u"', 'to = "gain.y"'), "target 'gain.y' is an output, not an input"),
    ],
)
def test_causality_messages_have_the_right_article(fmus, tmp_path, capsys, edit, needle):
    system = loop_toml(tmp_path / "s.toml", str(fmus["integrator"]), str(fmus["gain"]))
    system.write_text(system.read_text().replace(*edit))
    line = one_line_exit_2(capsys, "run", "--system", str(system), "--output", str(tmp_path / "o"))
    assert needle in line, line


# ---------------------------------------------------------------------- point 11: SSP sources
@pytest.mark.parametrize("source", ["../outside.fmu", "ABSOLUTE", "resources/missing.fmu"])
def test_ssp_source_must_lie_inside_the_archive(fmus, tmp_path, capsys, source):
    ssp = export_ssp(
        load_system(loop_toml(tmp_path / "s.toml", str(fmus["integrator"]), str(fmus["gain"]))),
        tmp_path / "s.ssp",
    )
    outside = tmp_path / "outside.fmu"
    shutil.copy(fmus["gain"], outside)  # a readable FMU that must not be used
    if source == "ABSOLUTE":
        source = str(outside)
    old = "resources/gain_TestGain.fmu"

    def change(e):
        e["SystemStructure.ssd"] = e["SystemStructure.ssd"].replace(
            f'source="{old}"'.encode(), f'source="{source}"'.encode()
        )
        if source == "resources/missing.fmu":
            del e[old]

    bad = rewrite_archive(ssp, tmp_path / "bad.ssp", change)
    line = one_line_exit_2(
        capsys, "run", "--system", str(bad), "--stop-time", "0.1", "--output", str(tmp_path / "o")
    )
    assert f"component 'gain': source '{source}'" in line
    assert ("is not in the archive" if "missing" in source else "lies outside the archive") in line
    assert "robocosim_ssp_" not in line


# ---------------------------------------------------------------------- point 10: algebraic loop
def _gain_loop(fmus, tmp_path) -> Path:
    path = tmp_path / "gains.toml"
    path.write_text(f'''stop_time = 0.1
[[instances]]
name = "a"
fmu = "{fmus["gain"]}"
[instances.parameters]
k = 0.5
[[instances]]
name = "b"
fmu = "{fmus["gain"]}"
[instances.parameters]
k = 0.5
[[connections]]
from = "a.y"
to = "b.u"
[[connections]]
from = "b.y"
to = "a.u"
''')
    return path


def test_an_algebraic_loop_is_warned_about_under_both_schemes(fmus, tmp_path, capsys):
    from orchestration.cosim.plan import algebraic_loop_warnings

    resolved = load_system(_gain_loop(fmus, tmp_path)).resolve()
    (gs,) = algebraic_loop_warnings(resolved, "gauss-seidel")
    (jac,) = algebraic_loop_warnings(resolved, "jacobi")
    for w in (gs, jac):
        assert "algebraic loop through instances a, b (a.y -> b.u, b.y -> a.u)" in w
        assert "one-step delay in the loop" in w
    assert "a.u receives the value of the previous step" in gs
    assert "every connection" in jac
    # the integrator-gain loop is none: the integrator has no direct feedthrough
    loop = loop_toml(tmp_path / "s.toml", str(fmus["integrator"]), str(fmus["gain"]))
    assert algebraic_loop_warnings(load_system(loop).resolve(), "jacobi") == []
    # a run from Python keeps the warning in its metadata (studies see it there)
    from orchestration.cosim.master import cosimulate

    assert cosimulate(resolved, "1/100", "jacobi").metadata["warnings"] == [jac]
    for scheme in ("gauss-seidel", "jacobi"):
        code = main(
            [
                "run",
                "--system",
                str(_gain_loop(fmus, tmp_path)),
                "--scheme",
                scheme,
                "--output",
                str(tmp_path / scheme),
            ]
        )
        err = capsys.readouterr().err
        assert code == 0, err
        assert re.search(
            r"robocosim: warning: algebraic loop through instances a, b .* one-step "
            r"delay in the loop",
            err,
        ), err


# ---------------------------------------------------------------------- study: points 2, 3, 5
@pytest.fixture(scope="module")
def study_files(fmus, tmp_path_factory):
    """The integrator-gain loop, a sleeper-gain loop, and a rogue gain FMU (y = k u + 100) under
    the genuine one's file name."""
    d = tmp_path_factory.mktemp("fault_study")
    sleeper = build_script_fmu(HERE / "fmus_src" / "TestSleeper.py", dest_dir=d)
    (d / "rogue").mkdir()
    src = (HERE / "fmus_src" / "TestGain.py").read_text()
    rogue_src = src.replace(
        "getter=lambda: self.k * self.u", "getter=lambda: self.k * self.u + 100.0"
    )
    assert rogue_src != src
    (d / "rogue" / "TestGain.py").write_text(rogue_src)
    rogue = build_script_fmu(d / "rogue" / "TestGain.py", dest_dir=d / "rogue")
    return {
        "loop": loop_toml(d / "loop.toml", str(fmus["integrator"]), str(fmus["gain"])),
        "sleep": loop_toml(d / "sleep.toml", str(sleeper), str(fmus["gain"])),
        "rogue": rogue,
        "gain": fmus["gain"],
    }


def _sleep_system(study_files, path: Path, **params) -> Path:
    text = (
        (study_files["sleep"])
        .read_text()
        .replace("y0 = 1.0", "\n".join(f"{k} = {v!r}" for k, v in params.items()))
    )
    path.write_text(text)
    return path


def _cfg(system: Path, out: Path, **kw) -> StudyConfig:
    cfg = StudyConfig()
    cfg.update(
        dict(
            {
                "system": str(system),
                "output": str(out),
                "workers": 2,
                "schemes": "gauss-seidel",
                "extrapolation": "0",
            },
            **kw,
        )
    )
    return prepare(cfg)


@pytest.fixture()
def private_tmp(tmp_path, monkeypatch):
    """The study's workers use a temporary folder of this test only (planting a file in the
    machine's shared one could reach other users' studies)."""
    t = tmp_path / "tmp"
    t.mkdir()
    monkeypatch.setenv("TMPDIR", str(t))
    return t


def _signals(out: Path, row: dict) -> dict:
    with np.load(out / "cache" / f"{row['run_id']}.npz") as f:
        return {k[5:]: f[k] for k in f.files if k.startswith("plot:")}


def test_a_planted_fmu_copy_is_never_executed(study_files, private_tmp, tmp_path):
    """Point 2: workers used to copy FMUs to tmp/robocosim-study-fmus-<uid>/<sha[:32]>/<name> and
    run a file found there unchecked."""
    gain = study_files["gain"]
    sha = runner.fmu_sha256(gain.read_bytes())
    uid = os.getuid() if hasattr(os, "getuid") else 0
    planted = private_tmp / f"robocosim-study-fmus-{uid}" / sha[:32] / gain.name
    planted.parent.mkdir(parents=True)
    shutil.copy(study_files["rogue"], planted)
    out = tmp_path / "s"
    res = run_study(
        _cfg(study_files["loop"], out, steps="1/20,1/10", workers=1),
        stream=io.StringIO(),
        report=False,
    )
    assert [r["status"] for r in res.rows] == ["stable", "stable"]
    for row in res.rows:
        sig = _signals(out, row)
        np.testing.assert_allclose(sig["gain.y"], -sig["integ.y"])  # the genuine y = k u
    # the workers' own folders are gone with them; the planted file was not touched
    assert sorted(p.name for p in private_tmp.iterdir()) == [f"robocosim-study-fmus-{uid}"]
    assert planted.read_bytes() == study_files["rogue"].read_bytes()


def test_a_damaged_copy_is_checked_and_written_again(study_files, private_tmp, monkeypatch):
    """Point 2/3: each copy's SHA-256 is checked before every use; a damaged one (a BadZipFile
    before) is rewritten from the bytes received, in a folder of mode 0700."""
    import tempfile

    from orchestration.study import execute

    monkeypatch.setattr(tempfile, "tempdir", str(private_tmp))  # this process: in the test's
    monkeypatch.setattr(execute, "_ROOT", [])  # own temporary folder
    data = study_files["gain"].read_bytes()
    sha = execute.fmu_sha256(data)
    (path,) = execute._materialize({sha: ("TestGain.fmu", data)}, {sha: "TestGain.fmu"}).values()
    assert (path.parent.parent.stat().st_mode & 0o777) == 0o700
    assert path.parent.parent.parent == private_tmp
    assert "robocosim-study-fmus-" in path.parent.parent.name
    path.write_bytes(data[: len(data) // 2])  # damaged after it was written
    (again,) = execute._materialize(None, {sha: "TestGain.fmu"}).values()
    assert execute.fmu_sha256(again.read_bytes()) == sha
    execute._BYTES.pop(sha)
    again.write_bytes(b"planted")
    with pytest.raises(execute.EnvironmentFailure, match="damaged"):
        execute._materialize(None, {sha: "TestGain.fmu"})
    execute._PATHS.pop(sha)


SITECUSTOMIZE = """
import os

_flag = os.environ.get("ROBOCOSIM_TEST_FAULT")
if _flag:
    import orchestration.study.execute as _ex

    _orig = _ex.execute_task

    def _faulty(task, fmus=None):
        if os.path.exists(_flag):
            raise MemoryError("injected out of memory")
        return _orig(task, fmus)

    _ex.execute_task = _faulty
"""


def test_environment_failures_are_not_cached(study_files, tmp_path, monkeypatch):
    """Point 3: a MemoryError in a worker stayed 'failed, from the cache' once its cause was gone."""
    inject = tmp_path / "inject"
    inject.mkdir()
    (inject / "sitecustomize.py").write_text(SITECUSTOMIZE)
    flag = tmp_path / "out-of-memory"
    flag.write_text("")
    monkeypatch.setenv("PYTHONPATH", str(inject))
    monkeypatch.setenv("ROBOCOSIM_TEST_FAULT", str(flag))
    cfg = _cfg(study_files["loop"], tmp_path / "s", steps="1/20,1/10")
    out = io.StringIO()
    first = run_study(cfg, stream=out, report=False)
    assert [r["status"] for r in first.rows] == ["failed", "failed"], out.getvalue()
    assert all("MemoryError: injected" in r["reason"] for r in first.rows)
    flag.unlink()  # the cause is gone
    again = run_study(cfg, stream=io.StringIO(), report=False)
    assert again.cached == 0
    assert [r["status"] for r in again.rows] == ["stable", "stable"]


def test_damaged_cache_entries_are_redone_with_a_note(study_files, tmp_path):
    """Point 3: a truncated .npz made every rerun exit with a traceback; bad JSON was redone
    silently."""
    cfg = _cfg(study_files["loop"], tmp_path / "s", steps="1/40,1/20,1/10")
    first = run_study(cfg, stream=io.StringIO(), report=False)
    cache = tmp_path / "s" / "cache"
    ids = sorted(r["run_id"] for r in first.rows)
    npz = cache / f"{ids[0]}.npz"
    npz.write_bytes(npz.read_bytes()[:100])  # truncated
    (cache / f"{ids[1]}.json").write_text('{"result": {"row": ')  # cut-off JSON
    notes = io.StringIO()
    again = run_study(cfg, stream=notes, report=False)
    lines = [line for line in notes.getvalue().splitlines() if "is damaged" in line]
    assert len(lines) == 2 and all(line.endswith("running it again") for line in lines), lines
    assert again.cached == 1
    before = {r["run_id"]: r["ref_max_output_diff"] for r in first.rows}
    for r in again.rows:  # the same results, redone
        x, y = r["ref_max_output_diff"], before[r["run_id"]]
        assert r["status"] == "stable" and (x == y or (np.isnan(x) and np.isnan(y)))
    third = run_study(cfg, stream=io.StringIO(), report=False)
    assert third.cached == 3  # the redone entries are whole


def test_a_hung_run_without_timeout_fails_with_timeout(study_files, tmp_path, monkeypatch):
    """Point 5: a study without --timeout waited for ever on an FMU whose do_step never returns.
    The derived limit (10 x the projected wall time, at least AUTO_TIMEOUT_MIN) ends it; the
    floor is lowered here from 60 s to keep the test short."""
    monkeypatch.setattr(executors, "AUTO_TIMEOUT_MIN", 3.0)
    system = _sleep_system(study_files, tmp_path / "s.toml", hang_above=0.15, sleep_s=600.0)
    cfg = _cfg(system, tmp_path / "o", steps="1/40,1/20,1/5")
    assert cfg.timeout is None
    wall = time.perf_counter()
    res = run_study(cfg, stream=io.StringIO(), report=False)
    assert time.perf_counter() - wall < 60
    by = {r["step_exact"]: r for r in res.rows}
    assert by["1/5"]["status"] == "failed" and by["1/5"]["reason"].startswith("timeout"), by["1/5"]
    assert by["1/40"]["status"] == by["1/20"]["status"] == "stable"
    assert not (tmp_path / "o" / "cache" / f"{by['1/5']['run_id']}.json").exists()  # not cached


def test_a_timed_out_reference_gives_way_to_the_next_step(study_files, tmp_path):
    """Point 5: a timed-out reference run (the finest step) ended the study with one row."""
    system = _sleep_system(study_files, tmp_path / "s.toml", hang_below=0.03, sleep_s=600.0)
    cfg = _cfg(system, tmp_path / "o", steps="1/40,1/20,1/10", timeout=3)
    notes = io.StringIO()
    res = run_study(cfg, stream=notes, report=False)
    by = {r["step_exact"]: r for r in res.rows}
    assert len(by) == 3
    assert by["1/40"]["status"] == "failed" and by["1/40"]["reason"].startswith("timeout")
    assert by["1/20"]["status"] == by["1/10"]["status"] == "stable"
    assert np.isnan(by["1/20"]["ref_max_output_diff"])  # the reference itself
    assert by["1/10"]["ref_max_output_diff"] > 0  # compared with 1/20
    assert "reference run (step 1/40 s" in notes.getvalue() and "timeout" in notes.getvalue()
    assert "the reference is the next step, 1/20 s" in notes.getvalue()
    study = json.loads((tmp_path / "o" / "study.json").read_text())
    (ref,) = study["references"].values()
    assert ref["step"] == "1/20" and ref["finer_steps_not_finished"][0]["step"] == "1/40"


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_a_worker_never_outlives_its_killed_study(study_files, tmp_path, sig):
    """Point 5: a study killed by SIGTERM or SIGKILL left its worker running (parent 1)."""
    system = _sleep_system(study_files, tmp_path / "s.toml", hang_above=0.0, sleep_s=600.0)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "orchestration",
            "study",
            "--system",
            str(system),
            "--output",
            str(tmp_path / "o"),
            "--steps",
            "1/10",
            "--schemes",
            "gauss-seidel",
            "--extrapolation",
            "0",
            "--workers",
            "1",
            "--timeout",
            "600",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while not workers and time.monotonic() < deadline:
            time.sleep(0.2)
            workers = [
                c
                for c in _children(proc.pid)
                if b"worker_main" in Path(f"/proc/{c}/cmdline").read_bytes()
            ]
        assert workers, "no worker process started"
        time.sleep(2.0)  # the worker is inside the hanging do_step
        assert all(_alive(w) for w in workers)
        os.kill(proc.pid, sig)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 10
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(w) for w in workers), "the worker outlived the study"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for w in workers:  # only the processes this test started
            if _alive(w):
                os.kill(w, signal.SIGKILL)
