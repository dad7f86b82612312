"""What robocosim owns on disk (orchestration/output/ownership.py, orchestration/durable.py): each
case a user saw destroy or lose files, injected, and what happens now. Each test fails without the
handling it names."""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import pytest
from cli_helpers import robocosim

from orchestration.errors import FmuFileError, OutputError, OutputMoved
from orchestration.output.ownership import MARKER, OutputFolder, check_output_path

linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals as on Linux")


def _write_run(target: Path, files=("results.csv", "metadata.json"), text="new") -> Path:
    """A run's output into ``target`` through its OutputFolder."""
    with OutputFolder(target, "run") as f:
        for name in files:
            (f.path / name).parent.mkdir(parents=True, exist_ok=True)
            (f.path / name).write_text(text)
        return f.commit()


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def _unzip_folders() -> list[str]:
    return [
        p.name for p in Path(tempfile.gettempdir()).iterdir() if p.name.startswith("robocosim_fmu_")
    ]


def _fmu_dir(built_fmus) -> str:
    return str(Path(built_fmus["RobotPlant"]).parent)


# ------------------------------------------------------------------ foreign folders
@pytest.mark.parametrize(
    "planted, named",
    [("figures/chapter1.pdf", "figures/chapter1.pdf"), ("results.csv", "results.csv")],
)
def test_a_users_folder_is_refused_before_any_work_and_kept(built_fmus, tmp_path, planted, named):
    """The thesis folder (figures/chapter1.pdf) or a user's results.csv: once taken for an earlier
    run (their names are a run's) and deleted; now refused in one line, exit 2."""
    f = tmp_path / "out" / "thesis" / planted
    f.parent.mkdir(parents=True)
    f.write_text("mine")
    r = robocosim(
        "run",
        "--fmu-dir",
        _fmu_dir(built_fmus),
        "--stop-time",
        "0.002",
        "--no-figures",
        "--output",
        "out/thesis",
        cwd=tmp_path,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr == (
        f"robocosim run: error: --output 'out/thesis' holds {named}, which robocosim did not write; "
        f"choose another --output (or empty it)\n"
    )
    assert "co-simulation" not in r.stdout  # before the system is loaded
    assert f.read_text() == "mine"
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["thesis"]


def test_an_earlier_runs_own_files_are_replaced_and_an_empty_folder_used(tmp_path):
    (tmp_path / "o").mkdir()  # empty: may be used
    _write_run(tmp_path / "o", ("results.csv", "figures/a.png"), "old")
    marker = json.loads((tmp_path / "o" / MARKER).read_text())
    assert marker["kind"] == "run" and marker["files"] == ["figures/a.png", "results.csv"]
    assert marker["folders"] == ["figures"]
    _write_run(tmp_path / "o", ("results.npz",))
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == [MARKER, "results.npz"]
    assert _hidden(tmp_path) == []


def test_a_file_appearing_at_the_target_while_a_run_steps_keeps_both(tmp_path):
    """A user's notes.txt created at the target during the run: once deleted at commit; now the
    complete results go to a named sibling and notes.txt stays."""
    target = tmp_path / "o"
    with OutputFolder(target, "run") as f:
        (f.path / "results.csv").write_text("new")
        target.mkdir()
        (target / "notes.txt").write_text("mine")
        with pytest.raises(OutputMoved) as moved:
            f.commit()
    kept = tmp_path / f"o.robocosim-{os.getpid()}"
    assert str(moved.value) == (
        f"the results are complete but were kept in {kept}/, because --output '{target}' holds "
        f"notes.txt, which robocosim did not write (it appeared while robocosim ran)"
    )
    assert (target / "notes.txt").read_text() == "mine" and os.listdir(target) == ["notes.txt"]
    assert (kept / "results.csv").read_text() == "new"
    assert _hidden(tmp_path) == []  # no lock, no private folder


def test_a_file_appearing_in_the_old_results_is_kept(tmp_path):
    """Between the last check and the swap: the old folder's listed files go, the rest stays."""
    from orchestration.output import ownership

    target = _write_run(tmp_path / "o", text="old")
    real = ownership.check_usable
    with OutputFolder(target, "run") as f:
        (f.path / "results.csv").write_text("new")
        ownership.check_usable = lambda *a: (real(*a), (target / "notes.txt").write_text("x"))
        try:
            f.commit()
        finally:
            ownership.check_usable = real
    assert (target / "results.csv").read_text() == "new"
    assert (tmp_path / "o.kept" / "notes.txt").read_text() == "x"
    assert sorted(os.listdir(tmp_path / "o.kept")) == ["notes.txt"]


def test_a_symlinked_lock_is_never_followed(tmp_path):
    (tmp_path / "important.txt").write_text("keep")
    (tmp_path / ".o.lock").symlink_to("important.txt")
    with pytest.raises(OutputError, match="is a symbolic link; robocosim does not follow it"):
        _write_run(tmp_path / "o")
    os.unlink(tmp_path / ".o.lock")
    os.link(tmp_path / "important.txt", tmp_path / ".o.lock")  # a hard link: not taken either
    with pytest.raises(OutputError, match="not a plain file of its own"):
        _write_run(tmp_path / "o")
    assert (tmp_path / "important.txt").read_text() == "keep"
    assert not (tmp_path / "o").exists()


def test_an_output_symlink_is_written_through_and_stays_a_link(tmp_path):
    """--output a link to an earlier run: the link was replaced by a folder and a dangling
    .NAME.old-PID left; now the run goes into the linked folder and the link stays."""
    _write_run(tmp_path / "run1", text="old")
    (tmp_path / "link").symlink_to("run1")
    _write_run(tmp_path / "link")
    assert (tmp_path / "link").is_symlink() and os.readlink(tmp_path / "link") == "run1"
    assert (tmp_path / "run1" / "results.csv").read_text() == "new"
    assert _hidden(tmp_path) == []


@pytest.mark.parametrize("given", [".", "CWD", "..", "/"])
def test_the_current_folder_its_parents_and_root_are_refused(tmp_path, monkeypatch, given):
    cwd = tmp_path / "a" / "b"
    cwd.mkdir(parents=True)
    monkeypatch.chdir(cwd)
    given = str(cwd) if given == "CWD" else given
    with pytest.raises(OutputError) as refused:
        check_output_path(given)
    assert str(refused.value) == (
        f"--output '{given}' is the current folder, one of its parents or /; give a folder of "
        f"its own, e.g. --output results"
    )


def test_run_output_dot_is_refused_in_one_line_before_the_run(built_fmus, tmp_path):
    """``run --output .`` stepped the whole run, then failed ('has an empty name'), exit 1."""
    (tmp_path / "mine.txt").write_text("x")
    r = robocosim(
        "run", "--fmu-dir", _fmu_dir(built_fmus), "--stop-time", "60", "--output", ".", cwd=tmp_path
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "--output '.' is the current folder" in r.stderr and r.stdout == ""
    assert sorted(os.listdir(tmp_path)) == ["mine.txt"]


# ------------------------------------------------------------------ leftovers of dead processes
def test_an_unfinished_folder_of_a_dead_process_is_removed_with_a_note(tmp_path, capsys):
    pid = _dead_pid()
    left = tmp_path / ".o.ab12cd34"
    left.mkdir()
    (left / MARKER).write_text(json.dumps({"kind": "run", "pid": pid, "state": "writing"}))
    (left / "results.csv").write_text("partial")
    (tmp_path / ".o.lock").write_text(f"{pid}\n")  # its stale lock
    _write_run(tmp_path / "o")
    err = capsys.readouterr().err.splitlines()
    assert err == [
        f"robocosim: note: took over .o.lock, left by process {pid}, which is not running",
        f"robocosim: note: removed .o.ab12cd34/, the unfinished output of process {pid}, "
        f"which is not running",
    ]
    assert _hidden(tmp_path) == [] and (tmp_path / "o" / "results.csv").read_text() == "new"


def test_results_left_between_the_two_commit_renames_are_restored(tmp_path, capsys):
    """A kill between the renames of a commit left the previous results only in .NAME.old-PID;
    the next run puts them back (here it then fails, so they are what remains)."""
    pid = _dead_pid()
    _write_run(tmp_path / "o", text="previous")
    os.rename(tmp_path / "o", tmp_path / f".o.old-{pid}")
    marker = json.loads((tmp_path / f".o.old-{pid}" / MARKER).read_text())
    marker.update(pid=pid, started=None)
    (tmp_path / f".o.old-{pid}" / MARKER).write_text(json.dumps(marker))
    with pytest.raises(RuntimeError, match="run failed"):
        with OutputFolder(tmp_path / "o", "run"):
            raise RuntimeError("run failed")
    err = capsys.readouterr().err
    assert err == (
        f"robocosim: note: restored {tmp_path / 'o'}/ from .o.old-{pid}/ (left by process "
        f"{pid}, which is not running)\n"
    )
    assert (tmp_path / "o" / "results.csv").read_text() == "previous"
    assert _hidden(tmp_path) == []


def test_the_commit_renames_fall_back_where_there_is_no_exchange(tmp_path, monkeypatch):
    from orchestration.output import ownership

    monkeypatch.setattr(ownership, "_RENAMEAT2", None)
    _write_run(tmp_path / "o", text="old")
    _write_run(tmp_path / "o")
    assert (tmp_path / "o" / "results.csv").read_text() == "new" and _hidden(tmp_path) == []


@linux
def test_renameat2_is_found_without_running_ldconfig_and_else_by_find_library(monkeypatch):
    import ctypes
    import ctypes.util

    from orchestration.output import ownership

    def no_ldconfig(name):
        raise AssertionError("find_library runs ldconfig at every start")

    monkeypatch.setattr(ctypes.util, "find_library", no_ldconfig)
    assert ownership._renameat2() is not None  # glibc's libc.so.6, loaded by its name
    real, asked = ctypes.CDLL, []

    def no_glibc(name, *args, **kwargs):  # another libc: found by find_library, as before
        if name == "libc.so.6":
            raise OSError("libc.so.6: cannot open shared object file")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(ctypes, "CDLL", no_glibc)
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: asked.append(name) or None)
    assert ownership._renameat2() is None and asked == ["c"]


@linux
def test_after_kill_9_the_next_run_removes_the_dead_runs_folder(built_fmus, tmp_path):
    args = ["--fmu-dir", _fmu_dir(built_fmus), "--no-figures", "--output", "o"]
    before = set(_unzip_folders())
    p = subprocess.Popen(
        [sys.executable, "-m", "orchestration", "run", *args, "--stop-time", "60"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert p.stdout.readline().startswith("co-simulation:")
    end = time.monotonic() + 60
    while not [n for n in _hidden(tmp_path) if not n.endswith(".lock")]:
        assert time.monotonic() < end
        time.sleep(0.02)
    left = [n for n in _hidden(tmp_path) if not n.endswith(".lock")]
    time.sleep(0.3)
    p.kill()
    p.communicate()
    for d in set(_unzip_folders()) - before:  # its FMU unzip folders: not this test's subject
        shutil.rmtree(Path(tempfile.gettempdir()) / d, ignore_errors=True)
    r = robocosim("run", *args, "--stop-time", "0.002", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (
        f"robocosim: note: removed {left[0]}/, the unfinished output of process {p.pid}, which "
        f"is not running" in r.stderr
    )
    assert _hidden(tmp_path) == []


# ------------------------------------------------------------------ studies
def _study(fmu_dir: str, out: str, cwd: Path):
    return robocosim(
        "study",
        "--fmu-dir",
        fmu_dir,
        "--output",
        out,
        "--steps",
        "0.001",
        "--stop-time",
        "0.01",
        "--schemes",
        "jacobi",
        "--extrapolation",
        "0",
        "--reference",
        "finest",
        "--workers",
        "1",
        "--no-report",
        cwd=cwd,
    )


@pytest.mark.parametrize("planted", ["report.md", "runs.csv", "examples/a.toml"])
def test_a_study_into_a_users_folder_is_refused(built_fmus, tmp_path, planted):
    f = tmp_path / "s" / planted
    f.parent.mkdir(parents=True)
    f.write_text("mine")
    r = _study(_fmu_dir(built_fmus), "s", tmp_path)
    assert r.returncode == 2, r.stderr
    assert r.stderr == (
        f"robocosim study: error: --output 's' holds {planted}, which robocosim did not write; "
        f"choose another --output (or empty it)\n"
    )
    assert f.read_text() == "mine" and r.stdout == ""


def test_a_study_into_a_run_folder_is_refused(built_fmus, tmp_path):
    _write_run(tmp_path / "s")
    r = _study(_fmu_dir(built_fmus), "s", tmp_path)
    assert r.returncode == 2
    assert r.stderr == (
        "robocosim study: error: 's' is robocosim's run output, not study output; choose another folder\n"
    )


def test_two_studies_into_one_folder_cannot_both_write(built_fmus, tmp_path):
    """Both said "done" and one's rows were lost; now the second is refused, naming the first,
    and a finished study's folder is resumed from."""
    fmu_dir = _fmu_dir(built_fmus)
    with OutputFolder(tmp_path / "s", "study", in_place=True, trees=("cache",)):
        r = _study(fmu_dir, "s", tmp_path)
    assert r.returncode == 2, r.stderr
    assert r.stderr == (
        f"robocosim study: error: --output 's' is being written by process {os.getpid()}; wait for "
        f"it or choose another --output\n"
    )
    first = _study(fmu_dir, "s", tmp_path)
    again = _study(fmu_dir, "s", tmp_path)
    assert first.returncode == again.returncode == 0, first.stderr + again.stderr
    assert "1 from the cache" in again.stdout
    marker = json.loads((tmp_path / "s" / MARKER).read_text())
    assert marker["kind"] == "study" and marker["trees"] == ["cache"]
    assert {"runs.csv", "config.json", "study.json"} <= set(marker["files"])


# ------------------------------------------------------------------ defaults
def test_each_subcommand_has_its_own_default_output():
    """``reference`` wrote into results/ and replaced the demo's co-simulation results."""
    from orchestration.cli.main import build_parser

    p = build_parser()
    outputs = {c: p.parse_args([c]).output for c in ("run", "adaptive", "reference")}
    assert outputs == {"run": "results", "adaptive": "results-adaptive", "reference": "reference"}


# ------------------------------------------------------------------ FMUs and files
def _fake_fmu(path: Path, version: str) -> bytes:
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", f'<fmiModelDescription fmiVersion="{version}"/>')
    return path.read_bytes()


def test_build_never_rebuilds_a_foreign_fmu_or_one_of_another_version(tmp_path):
    """``run --fmu-dir fmus/fmi3`` rebuilt the FMI 3.0 FMUs there as FMI 2.0, overwriting them."""
    from orchestration.paper.fmus import ensure_fmus

    d = tmp_path / "fmi3"
    d.mkdir()
    plant = _fake_fmu(d / "RobotPlant.fmu", "3.0")
    with pytest.raises(FmuFileError) as refused:
        ensure_fmus(d)
    assert str(refused.value) == (
        f"{d / 'RobotPlant.fmu'} is an FMI 3.0 FMU, not rebuilt as FMI 2.0; for the FMI 3.0 pair "
        f"give --fmi-version 3 --fmu-dir {tmp_path}"
    )
    (d / "RobotPlant.fmu").unlink()
    (d / "CooperativeController.fmu").write_bytes(b"someone else's")
    with pytest.raises(FmuFileError, match="was not built there by robocosim"):
        ensure_fmus(d)
    assert (d / "CooperativeController.fmu").read_bytes() == b"someone else's"
    assert os.listdir(d) == ["CooperativeController.fmu"] and plant


def test_build_never_rebuilds_an_fmu_changed_since_it_built_it(tmp_path):
    """Listed in the folder's marker, but its bytes are no longer those robocosim wrote."""
    import hashlib

    from orchestration.paper.fmus import ensure_fmus, record_files

    built = _fake_fmu(tmp_path / "RobotPlant.fmu", "2.0")
    entry = {"fmi_version": 2, "sources": "x", "sha256": hashlib.sha256(built).hexdigest()}
    record_files(tmp_path, ["RobotPlant.fmu"], {"RobotPlant.fmu": entry})
    (tmp_path / "RobotPlant.fmu").unlink()
    mine = _fake_fmu(tmp_path / "RobotPlant.fmu", "2.0 ")  # the user's own FMU
    with pytest.raises(FmuFileError) as refused:
        ensure_fmus(tmp_path)
    assert str(refused.value) == (
        f"{tmp_path / 'RobotPlant.fmu'} was changed since robocosim built it there and is not "
        f"rebuilt; remove it or choose another folder"
    )
    assert (tmp_path / "RobotPlant.fmu").read_bytes() == mine


def test_a_failed_fmu_write_keeps_the_old_fmu(tmp_path, monkeypatch):
    from orchestration import durable

    old = tmp_path / "RobotPlant.fmu"
    old.write_bytes(b"old fmu")
    monkeypatch.setattr(durable.os, "fsync", _full_disk)
    with pytest.raises(OSError, match="No space left"):
        durable.write_bytes(old, b"new fmu" * 1000)
    assert old.read_bytes() == b"old fmu" and os.listdir(tmp_path) == ["RobotPlant.fmu"]


def _full_disk(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_export_ssp_on_a_full_disk_keeps_the_old_archive(built_fmus, tmp_path, monkeypatch):
    """The old .ssp was destroyed and a partial archive left."""
    from orchestration.paper.wiring import paper_system
    from orchestration.system.ssp import export_ssp

    system = paper_system(Path(built_fmus["RobotPlant"]).parent)
    path = export_ssp(system, tmp_path / "paper.ssp")
    before = path.read_bytes()
    monkeypatch.setattr(zipfile.ZipFile, "write", _full_disk)
    with pytest.raises(OSError, match="No space left"):
        export_ssp(system, path)
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["paper.ssp"]


@pytest.mark.parametrize(
    "command, rows, size", [("run", 1001, "1.3 MB"), ("adaptive", 101, "131 KB")]
)
def test_no_room_for_the_results_is_refused_before_the_first_step(
    built_fmus, tmp_path, capsys, monkeypatch, command, rows, size
):
    """A full disk was found after 11.5 s of stepping, with no path; now before the first step."""
    import shutil
    from collections import namedtuple

    from orchestration.cli.main import main

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**9, 10**9 - 20000, 20000))
    args = ["--fmu-dir", _fmu_dir(built_fmus), "--no-figures", "--output", str(tmp_path / "o")]
    status = main([command, *args, "--stop-time", "1"])
    err = capsys.readouterr().err
    assert status == 2, err
    assert err == (
        f"robocosim {command}: error: the results ({rows} rows) need about {size} in '{tmp_path / 'o'}', "
        f"but its file system has 20 KB free; free some space or choose another place\n"
    )
    assert _hidden(tmp_path) == [] and not (tmp_path / "o").exists()


# ------------------------------------------------------------------ signals and --timeout
@linux
def test_reference_sigterm_leaves_nothing_and_says_so(tmp_path):
    p = subprocess.Popen(
        [sys.executable, "-m", "orchestration", "reference", "--no-figures", "--output", "ref"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert p.stdout.readline().startswith("monolithic run:")
    time.sleep(0.3)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143, err
    (line,) = err.splitlines()
    assert line.startswith("robocosim: interrupted by SIGTERM at t = ")
    assert line.endswith(" s; the reference was not written, ref/ was left as it was")
    assert os.listdir(tmp_path) == []  # no hidden folder, no lock


def test_reference_timeout_stops_it(tmp_path):
    r = robocosim("reference", "--no-figures", "--output", "ref", "--timeout", "0.5", cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    assert r.stderr.startswith("robocosim: stopped by --timeout 0.5 s at t = ")
    assert os.listdir(tmp_path) == []


def test_build_timeout_stops_between_fmus(tmp_path, monkeypatch, capsys):
    """The build answers a stop between FMUs; what it did not build is as it was."""
    from orchestration.cli.main import main
    from orchestration.paper import fmus

    def slow_build(out_dir, names, fmi_version=2, pure_python=False, note=None):
        time.sleep(0.3)
        Path(out_dir).mkdir(exist_ok=True)
        (Path(out_dir) / f"{names[0]}.fmu").write_bytes(b"built")
        return {names[0]: Path(out_dir) / f"{names[0]}.fmu"}

    monkeypatch.setattr(fmus, "build_fmus", slow_build)
    d = tmp_path / "f"
    status = main(["build", "--fmu-dir", str(d), "--fmi-version", "2", "--timeout", "0.1"])
    err = capsys.readouterr().err
    assert status == 1
    assert err == (
        f"robocosim: stopped by --timeout 0.1 s; built 1 FMU(s) ({d / 'RobotPlant.fmu'}), every "
        f"other file is as it was\n"
    )
    assert os.listdir(d) == ["RobotPlant.fmu"]


def test_export_ssp_timeout_writes_nothing(built_fmus, tmp_path, monkeypatch, capsys):
    from orchestration.cli import ssp
    from orchestration.cli.main import main

    real = ssp.system_of
    monkeypatch.setattr(ssp, "system_of", lambda args: (time.sleep(0.3), real(args))[1])
    out = tmp_path / "x.ssp"
    status = main(["export-ssp", str(out), "--fmu-dir", _fmu_dir(built_fmus), "--timeout", "0.1"])
    assert status == 1
    assert (
        capsys.readouterr().err == f"robocosim: stopped by --timeout 0.1 s; {out} was not written\n"
    )
    assert os.listdir(tmp_path) == []


def test_a_failure_to_write_the_results_names_the_folder(built_fmus, tmp_path, capsys, monkeypatch):
    """A full disk at the end: one line naming the folder, nothing half written kept."""
    from orchestration.cli import cosim
    from orchestration.cli.main import main

    def full(signals, folder, *args, **kwargs):
        (Path(folder) / "results.csv").write_text("part")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(Path(folder) / "results.csv"))

    monkeypatch.setattr(cosim, "write_results", full)
    out = tmp_path / "o"
    status = main(
        ["run", "--fmu-dir", _fmu_dir(built_fmus), "--stop-time", "0.002", "--output", str(out)]
    )
    err = capsys.readouterr().err.splitlines()
    assert status == 1
    assert err[-1] == (
        f"robocosim: run failed: the results could not be written to {out}/: No space left on "
        f"device ({out / 'results.csv'}); nothing was kept"
    )
    assert os.listdir(tmp_path) == []


def test_a_marker_naming_files_outside_its_folder_removes_nothing_there(tmp_path):
    (tmp_path / "victim.txt").write_text("keep")
    target = _write_run(tmp_path / "o", text="old")
    marker = json.loads((target / MARKER).read_text())
    marker["files"] += ["../victim.txt", str(tmp_path / "victim.txt")]
    (target / MARKER).write_text(json.dumps(marker))
    _write_run(target)
    assert (tmp_path / "victim.txt").read_text() == "keep"
    assert (target / "results.csv").read_text() == "new"


def test_export_ssp_on_a_full_disk_says_which_file(built_fmus, tmp_path, monkeypatch, capsys):
    from orchestration.cli.main import main

    out = tmp_path / "paper.ssp"
    out.write_bytes(b"old archive")
    monkeypatch.setattr(zipfile.ZipFile, "write", _full_disk)
    assert main(["export-ssp", str(out), "--fmu-dir", _fmu_dir(built_fmus)]) == 1
    assert capsys.readouterr().err == (
        f"robocosim: run failed: {out} could not be written (No space left on device); an "
        f"existing paper.ssp is as it was\n"
    )
    assert out.read_bytes() == b"old archive" and os.listdir(tmp_path) == ["paper.ssp"]


def test_a_study_without_room_for_its_cache_is_refused_before_its_runs(
    built_fmus, tmp_path, capsys, monkeypatch
):
    import shutil
    from collections import namedtuple

    from orchestration.cli.main import main

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**9, 10**9 - 20000, 20000))
    out = tmp_path / "s"
    argv = ["study", "--fmu-dir", _fmu_dir(built_fmus), "--output", str(out), "--steps", "0.001"]
    status = main([*argv, "--stop-time", "0.01", "--reference", "finest", "--no-report"])
    err = capsys.readouterr().err
    assert status == 2, err
    assert err.startswith(
        "robocosim study: error: the cache files of the study's 4 runs need about "
    )
    assert err.endswith(
        f" in '{out}', but its file system has 20 KB free; free some space or choose another "
        f"place\n"
    )
    assert not (out / "cache").exists()


def test_a_refused_lock_is_the_only_line_a_run_prints(built_fmus, tmp_path):
    """The run's first lines come once its folder is taken: a refused one is one line alone."""
    (tmp_path / "important.txt").write_text("mine")
    (tmp_path / ".v.lock").symlink_to("important.txt")
    r = robocosim(
        "run", "--fmu-dir", _fmu_dir(built_fmus), "--stop-time", "0.002", "--no-figures",
        "--output", "v", cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode == 2 and r.stdout == "", r.stdout + r.stderr
    assert len(r.stderr.splitlines()) == 1 and "is a symbolic link" in r.stderr
    assert (tmp_path / "important.txt").read_text() == "mine"
