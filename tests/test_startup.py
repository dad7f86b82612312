"""What a short run's start-up skips or does ahead, and that it changes nothing: a command line
parsed by its command's parser alone, an FMU archive's members checked once per file, the paper
FMUs unpacked ahead in threads (taken only while the FMU file is the one unpacked), no garbage
collection while a run starts, a run folder's markers without fsync."""

from __future__ import annotations

import errno
import os
import zipfile
from pathlib import Path

import pytest

from orchestration.fmi import unzip


def _archive(path: Path, text: str) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", "<fmiModelDescription/>")
        z.writestr("resources/data.txt", text)
    return path


def _ahead(path: Path, ready: bool = True, cancelled: list | None = None) -> tuple[str, str]:
    """Unpack ``path`` as a worker would and offer the folder; (folder, its fmu/)."""
    ident = unzip.identity(path)
    top, inner = unzip.new_folder()
    unzip.unpack(path, inner, str(path), ident)
    cancel = (lambda: cancelled.append(top)) if cancelled is not None else (lambda: None)
    unzip.offer(path, top, inner, ident, lambda: ready, cancel)
    return top, inner


def test_a_folder_unpacked_ahead_is_taken_while_the_fmu_is_the_same(tmp_path):
    fmu = _archive(tmp_path / "a.fmu", "one")
    top, inner = _ahead(fmu)
    try:
        assert unzip.unzip_fmu(fmu, "a.fmu") == (top, inner)
        assert Path(inner, "resources", "data.txt").read_text() == "one"
    finally:
        unzip.shutil.rmtree(top, ignore_errors=True)


@pytest.mark.parametrize("how", ["rewritten", "failed"])
def test_an_fmu_changed_or_failed_ahead_is_unpacked_again(tmp_path, how):
    fmu = _archive(tmp_path / "a.fmu", "one")
    old, _ = _ahead(fmu, ready=how != "failed")
    if how == "rewritten":
        _archive(fmu, "two")  # another file by then (a rebuild): the folder holds the old one
    top, inner = unzip.unzip_fmu(fmu, "a.fmu")
    try:
        assert top != old and not os.path.exists(old)
        expected = "two" if how == "rewritten" else "one"
        assert Path(inner, "resources", "data.txt").read_text() == expected
    finally:
        unzip.shutil.rmtree(top, ignore_errors=True)


def test_a_worker_refuses_a_file_that_changed_before_it_opened_it(tmp_path):
    fmu = _archive(tmp_path / "a.fmu", "one")
    ident = unzip.identity(fmu)
    _archive(fmu, "two")
    top, inner = unzip.new_folder()
    try:
        with pytest.raises(unzip.FmuFileError, match="changed while it was being unpacked"):
            unzip.unpack(fmu, inner, "a.fmu", ident)
    finally:
        unzip.shutil.rmtree(top, ignore_errors=True)


def test_folders_no_instance_took_are_removed_and_their_workers_stopped(tmp_path):
    cancelled: list[str] = []
    tops = [_ahead(_archive(tmp_path / f"{n}.fmu", n), cancelled=cancelled)[0] for n in "ab"]
    unzip.discard_offers()
    assert sorted(cancelled) == sorted(tops)
    assert not any(os.path.exists(t) for t in tops)


def test_a_run_unpacks_the_paper_fmus_ahead_and_leaves_no_folder(built_fmus, tmp_path, monkeypatch):
    import tempfile

    from orchestration.cli.main import main

    taken = []
    take = unzip._take
    monkeypatch.setattr(unzip, "_take", lambda fmu: taken.append(take(fmu)) or taken[-1])
    before = {p for p in os.listdir(tempfile.gettempdir()) if p.startswith(unzip.PREFIX)}
    fmu_dir = str(Path(built_fmus["RobotPlant"]).parent)
    argv = ["run", "--stop-time", "0.002", "--no-figures", "--fmu-dir", fmu_dir]
    import gc

    assert main([*argv, "--output", str(tmp_path / "o")]) == 0
    assert len(taken) == 2 and all(t is not None for t in taken)  # both unpacked ahead
    assert gc.isenabled() and gc.get_freeze_count() == 0  # the collector as it was
    assert main([*argv, "--step", "0.0007", "--output", str(tmp_path / "p")]) == 2  # bad step
    assert main([*argv, "--order", "nobody", "--output", str(tmp_path / "p")]) == 2  # after
    after = {p for p in os.listdir(tempfile.gettempdir()) if p.startswith(unzip.PREFIX)}
    assert after <= before


def test_members_are_checked_once_per_file_and_again_once_it_changed(tmp_path, monkeypatch):
    from orchestration.fmi import inspect

    checked = []
    original = inspect._check_member_list
    monkeypatch.setattr(
        inspect, "_check_member_list", lambda z, n: checked.append(n) or original(z, n)
    )
    fmu = _archive(tmp_path / "a.fmu", "one")
    inspect.check_members(fmu)
    inspect.check_members(fmu)
    assert checked == [str(fmu)]
    _archive(fmu, "a longer text")
    inspect.check_members(fmu)
    assert len(checked) == 2


@pytest.mark.parametrize(
    "name,unsafe",
    [
        ("resources/a.txt", False),
        ("a..b/c", False),
        ("./resources/a", False),
        ("/etc/passwd", True),
        ("resources/../../x", True),
        ("..", True),
        ("c:/x", True),
        ("Z:x", True),
        ("1:x", False),
        ("resources\\..\\x", True),
    ],
)
def test_unsafe_archive_names_are_those_of_a_path_outside_the_folder(name, unsafe):
    from orchestration.fmi.inspect import _unsafe_entry

    assert _unsafe_entry(name) is unsafe


def test_a_command_line_is_parsed_by_its_commands_parser_as_by_the_whole(tmp_path):
    from orchestration.cli.main import build_parser

    argv = ["run", "--stop-time", "1", "--step", "1/500", "--rate", "controller=2", "--no-fig"]
    whole, alone = build_parser(), build_parser("run")
    assert list(alone.subcommands) == ["run"]
    assert vars(alone.parse_known_args(argv)[0]) == vars(whole.parse_known_args(argv)[0])
    assert alone.subcommands["run"].format_help() == whole.subcommands["run"].format_help()


def test_a_private_folder_whose_marker_cannot_be_written_is_removed(tmp_path, monkeypatch):
    from orchestration.errors import OutputError
    from orchestration.output import ownership

    owner = ownership.OutputFolder._owner

    def full(self, state):
        if state == "writing":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return owner(self, state)

    monkeypatch.setattr(ownership.OutputFolder, "_owner", full)
    with pytest.raises(OutputError, match="cannot be written: No space left"):
        with ownership.OutputFolder(tmp_path / "out", "run"):
            pass
    assert os.listdir(tmp_path) == []  # no hidden folder, no lock


def test_a_run_folder_is_committed_without_fsync_an_fmu_manifest_with(tmp_path, monkeypatch):
    from orchestration import durable
    from orchestration.output import ownership

    synced: list[int] = []
    fsync = os.fsync
    monkeypatch.setattr(durable.os, "fsync", lambda fd: synced.append(fd) or fsync(fd))
    with ownership.OutputFolder(tmp_path / "out", "run") as folder:
        (folder.path / "results.csv").write_text("time\n0\n")
        folder.commit()
    assert synced == [] and (tmp_path / "out" / "results.csv").is_file()
    assert ownership.read_marker(tmp_path / "out")["files"] == ["results.csv"]
    durable.write_bytes(tmp_path / "manifest.json", b"{}")
    assert len(synced) == 2  # the file, then its folder


@pytest.mark.parametrize("enabled", [True, False])
def test_the_collector_pauses_while_a_run_starts_and_is_left_as_it_was(enabled):
    import gc

    from orchestration.cli.common import end_collection_pause, pause_collection, resume_collection

    (gc.enable if enabled else gc.disable)()
    try:
        pause_collection()
        assert not gc.isenabled()
        resume_collection()  # the run steps: start-up's objects frozen, collected no more
        assert gc.isenabled() is enabled and gc.get_freeze_count() > 0
        end_collection_pause()
        assert gc.isenabled() is enabled and gc.get_freeze_count() == 0
        end_collection_pause()  # a second end (no pause): nothing
        assert gc.isenabled() is enabled
    finally:
        gc.unfreeze()
        gc.enable()


def test_the_program_ends_with_its_objects_frozen_a_call_of_main_does_not():
    import subprocess
    import sys

    code = (
        "import gc, sys; sys.argv = ['robocosim', 'run', '--bogus']; "
        "from orchestration.cli.main import main; status = main(); "
        "print(status, gc.get_freeze_count() > 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.stdout.split() == ["2", "True"], r.stderr  # the interpreter frees them at exit
    from orchestration.cli.main import main

    assert main(["run", "--bogus"]) == 2
    import gc

    assert gc.get_freeze_count() == 0  # in a process that goes on: as it was
