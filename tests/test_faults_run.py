"""Fault injection into ``robocosim run``: concurrent runs, signals, hangs, stale and unwritable
output folders, oversized recordings. Each test fails without the handling it names."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import robocosim
from script_fmus import build_test_fmus
from system_files import loop_toml

from orchestration.fmi.build import build_script_fmu
from orchestration.output.ownership import MARKER

HERE = Path(__file__).resolve().parent
linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals as on Linux")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return build_test_fmus(tmp_path_factory.mktemp("faults_run"))


@pytest.fixture(scope="module")
def sleeper_system(fmus, tmp_path_factory):
    """Integrator (its do_step hangs for a step below 0.15 s) and gain in a loop, 1 s."""
    d = tmp_path_factory.mktemp("sleeper")
    sleeper = build_script_fmu(HERE / "fmus_src" / "TestSleeper.py", dest_dir=d)
    return loop_toml(d / "sleep.toml", sleeper, fmus["gain"], integ_parameters="hang_below = 0.15")


def _start(*args, cwd) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "orchestration", "run", *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for(path: Path, timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while not path.exists():
        assert time.monotonic() < end, f"{path} did not appear"
        time.sleep(0.05)


def _unzip_folders() -> list[str]:
    return [
        p.name for p in Path(tempfile.gettempdir()).iterdir() if p.name.startswith("robocosim_fmu_")
    ]


def _meta(out: Path) -> dict:
    return json.loads((out / "metadata.json").read_text())


def _rows(out: Path) -> int:
    return len((out / "results.csv").read_text().splitlines()) - 1


# ------------------------------------------------------------------ one folder, one run
def test_a_second_run_into_a_folder_being_written_is_refused(built_fmus, tmp_path):
    fmu_dir = Path(built_fmus["RobotPlant"]).parent
    long = _start(
        "--fmu-dir",
        str(fmu_dir),
        "--stop-time",
        "10",
        "--step",
        "1/2000",
        "--no-figures",
        "--output",
        "o",
        cwd=tmp_path,
    )
    _wait_for(tmp_path / ".o.lock")
    short = robocosim(
        "run",
        "--fmu-dir",
        str(fmu_dir),
        "--stop-time",
        "0.1",
        "--decimation",
        "100",
        "--no-figures",
        "--output",
        "o",
        cwd=tmp_path,
    )
    out, err = long.communicate(timeout=600)
    assert long.returncode == 0, err
    assert short.returncode == 2
    line = short.stderr.strip()
    assert "\n" not in line and "is being written by process" in line and str(long.pid) in line
    meta = _meta(tmp_path / "o")  # only the long run's files, whole
    assert meta["decimation"] == 1 and meta["rows"] == 20001 == _rows(tmp_path / "o")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".o")]


def test_an_earlier_runs_files_do_not_survive_a_new_run(fmus, tmp_path):
    system = loop_toml(tmp_path / "loop.toml", fmus["integrator"], fmus["gain"])
    r = robocosim(
        "adaptive",
        "--system",
        str(system),
        "--min-step",
        "1/1000",
        "--max-step",
        "0.1",
        "--output",
        "o",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "o" / "adaptive_steps.csv").is_file()
    r = robocosim("run", "--system", str(system), "--step", "0.1", "--output", "o", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == sorted(
        [MARKER, "metadata.json", "results.csv"]
    )


@pytest.mark.parametrize(
    "make,needle",
    [
        (lambda d: (d / "o").write_text("x"), "is a file, not a folder"),
        (lambda d: (d / "f").write_text("x") or None, "cannot be created"),
        (
            lambda d: ((d / "o").mkdir(), (d / "o" / "thesis.tex").write_text("x")),
            "holds thesis.tex, which robocosim did not write",
        ),
    ],
)
def test_an_unusable_output_is_refused_before_the_first_step(built_fmus, tmp_path, make, needle):
    make(tmp_path)
    target = "f/o" if "created" in needle else "o"
    fmu_dir = Path(built_fmus["RobotPlant"]).parent
    t = time.perf_counter()
    r = robocosim(
        "run",
        "--fmu-dir",
        str(fmu_dir),
        "--stop-time",
        "60",
        "--no-figures",
        "--output",
        target,
        cwd=tmp_path,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and needle in r.stderr, r.stderr
    assert time.perf_counter() - t < 20  # not after a 60 s simulation
    if "did not write" in needle:
        assert (tmp_path / "o" / "thesis.tex").read_text() == "x"  # untouched


# ------------------------------------------------------------------ signals
@linux
@pytest.mark.parametrize(
    "sig,status", [(signal.SIGTERM, 143), (signal.SIGHUP, 129), (signal.SIGINT, 130)]
)
def test_a_signal_stops_the_run_and_keeps_its_rows(built_fmus, tmp_path, sig, status):
    fmu_dir = Path(built_fmus["RobotPlant"]).parent
    before = set(_unzip_folders())
    p = _start(
        "--fmu-dir",
        str(fmu_dir),
        "--stop-time",
        "600",  # far longer than the wait (10 s of stepping here), rows bounded by the decimation
        "--decimation",
        "10",
        "--no-figures",
        "--output",
        "o",
        cwd=tmp_path,
    )
    _wait_for(tmp_path / ".o.lock")
    time.sleep(1.5)  # stepping by now
    p.send_signal(sig)
    out, err = p.communicate(timeout=120)
    assert p.returncode == status, err
    name = signal.Signals(sig).name
    assert f"interrupted by {name} at t = " in err and "fmi2" not in err, err
    meta = _meta(tmp_path / "o")
    assert meta["interrupted"]["reason"] == f"interrupted by {name}"
    assert meta["interrupted"]["signal"] == int(sig)
    rows = _rows(tmp_path / "o")
    assert 1 < rows == meta["rows"] < 60001
    assert set(_unzip_folders()) <= before  # the FMUs' folders are gone


def _processes_with(text: str) -> list[int]:
    """The processes whose command line holds ``text`` (the run's forked helpers share it)."""
    pids = []
    for d in Path("/proc").iterdir():
        try:
            if d.name.isdigit() and text.encode() in (d / "cmdline").read_bytes():
                pids.append(int(d.name))
        except OSError:
            pass
    return pids


@linux
@pytest.mark.slow
def test_a_signal_during_a_run_with_figures_keeps_every_output_and_no_helper(built_fmus, tmp_path):
    """The CSV writer and the painters, forked before the run, finish the partial results and
    are gone when the command ends."""
    from orchestration.output.tables import read_results, write_csv

    fmu_dir = Path(built_fmus["RobotPlant"]).parent
    out = tmp_path / "with-figures-o"
    p = _start(
        *("--fmu-dir", str(fmu_dir), "--stop-time", "600", "--decimation", "10"),
        *("--output", str(out)),
        cwd=tmp_path,
    )
    _wait_for(tmp_path / ".with-figures-o.lock")
    time.sleep(2.5)  # stepping by now, a block or more of rows streamed
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    meta = _meta(out)
    rows = _rows(out)
    assert 1 < rows == meta["rows"] < 60001
    # what the parent would have written
    write_csv(read_results(out), tmp_path / "again.csv", units=meta["units"])
    assert (tmp_path / "again.csv").read_bytes() == (out / "results.csv").read_bytes()
    assert len(list((out / "figures").glob("*.png"))) == 9
    assert _processes_with(str(out)) == []


@linux
@pytest.mark.slow
def test_a_second_signal_while_the_outputs_are_written_leaves_nothing_behind(built_fmus, tmp_path):
    """The second signal abandons the outputs: the unfinished folder is removed, the helpers
    that were writing into it are ended, the command ends with the signal's status."""
    fmu_dir = Path(built_fmus["RobotPlant"]).parent
    out = tmp_path / "twice-o"
    p = _start("--fmu-dir", str(fmu_dir), "--stop-time", "20", "--output", str(out), cwd=tmp_path)
    end = time.monotonic() + 120
    while not list(tmp_path.glob(".twice-o.*/metadata.json")):  # the outputs are being written
        assert time.monotonic() < end and p.poll() is None, "the writing was not seen"
        time.sleep(0.01)
    p.send_signal(signal.SIGINT)
    time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    p.wait(timeout=120)
    end = time.monotonic() + 0.2  # the painters draw for half a second more unless ended
    while _processes_with(str(out)) and time.monotonic() < end:
        time.sleep(0.01)
    assert _processes_with(str(out)) == []
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert sorted(q.name for q in tmp_path.iterdir()) == []  # no output, folder or lock left


# ------------------------------------------------------------------ nothing runs for ever
def test_timeout_stops_a_slow_run_at_the_next_step(built_fmus, tmp_path):
    fmu_dir = Path(built_fmus["RobotPlant"]).parent
    r = robocosim(
        "run",
        "--fmu-dir",
        str(fmu_dir),
        "--stop-time",
        "800",  # over 10 s of stepping here, rows bounded by the decimation
        "--decimation",
        "10",
        "--timeout",
        "2",
        "--no-figures",
        "--output",
        "o",
        cwd=tmp_path,
    )
    assert r.returncode == 1, r.stderr
    assert "stopped by --timeout 2 s at t = " in r.stderr
    meta = _meta(tmp_path / "o")
    assert meta["interrupted"]["reason"] == "stopped by --timeout 2 s"
    assert 1 < _rows(tmp_path / "o") == meta["rows"] < 80001


@linux
@pytest.mark.parametrize("how", ["timeout", "SIGTERM"])
@pytest.mark.slow
def test_a_hung_fmu_is_ended_with_its_rows_kept(sleeper_system, tmp_path, how):
    before = set(_unzip_folders())
    extra = ["--timeout", "1"] if how == "timeout" else []
    p = _start(
        "--system", str(sleeper_system), "--step", "0.1", "--output", "o", *extra, cwd=tmp_path
    )
    _wait_for(tmp_path / ".o.lock")
    if how == "SIGTERM":
        time.sleep(1.0)
        p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=120)
    assert p.returncode == (1 if how == "timeout" else 143), err
    assert "an FMU call did not return" in err or "did not return" in err, err
    meta = _meta(tmp_path / "o")
    assert meta["interrupted"]["hung"] is True
    assert _rows(tmp_path / "o") == 1  # t = 0; the first step hangs
    assert set(_unzip_folders()) <= before
    assert [p.name for p in tmp_path.iterdir()] == ["o"]  # no lock, no unfinished folder


# ------------------------------------------------------------------ memory
@pytest.mark.slow
def test_an_oversized_recording_is_refused_in_one_line(built_fmus, tmp_path):
    fmu_dir = Path(built_fmus["RobotPlant"]).parent
    r = robocosim(
        "run",
        "--fmu-dir",
        str(fmu_dir),
        "--step",
        "1e-12",
        "--stop-time",
        "80",
        "--no-figures",
        "--output",
        "o",
        cwd=tmp_path,
    )
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip()
    assert "\n" not in line and "the recording needs" in line and "--decimation" in line
    assert not (tmp_path / "o").exists()


def test_the_recording_size_is_checked_against_the_available_memory(fmus, monkeypatch):
    from orchestration.cosim import master, recorder
    from orchestration.errors import InputError
    from orchestration.system.model import Connection, Instance, System

    system = System(
        [Instance("integ", fmus["integrator"]), Instance("gain", fmus["gain"])],
        [Connection("integ.y", "gain.u"), Connection("gain.y", "integ.u")],
        stop_time=1.0,
    )
    monkeypatch.setattr(recorder, "available_memory", lambda: 100_000)
    with pytest.raises(InputError, match=r"needs 1.12 MB \(20001 rows x 7 columns\)"):
        master.cosimulate(system, "1/20000")
    assert len(master.cosimulate(system, "1/100").signals) == 101  # 5.7 kB fit


@pytest.mark.parametrize("rate", [1, 2])  # the single-rate loop and the multirate one
def test_a_large_recording_streams_to_disk_with_the_same_rows(fmus, monkeypatch, rate):
    from orchestration.cosim import master, recorder
    from orchestration.system.model import Connection, Instance, System

    system = System(
        [Instance("integ", fmus["integrator"], rate=rate), Instance("gain", fmus["gain"])],
        [Connection("integ.y", "gain.u"), Connection("gain.y", "integ.u")],
        stop_time=1.0,
    )
    in_memory = master.cosimulate(system, "1/1000")
    monkeypatch.setattr(recorder, "STREAM_BYTES", 10_000)
    monkeypatch.setattr(recorder, "_CHUNK_ROWS", 64)  # 1001 rows: 15 full chunks and a rest
    streamed = master.cosimulate(system, "1/1000")
    assert streamed.metadata["recording"] == "streamed to disk"
    assert in_memory.metadata["recording"] == "in memory"
    assert isinstance(streamed.signals, np.memmap) and len(streamed.signals) == 1001
    assert streamed.signals.tobytes() == in_memory.signals.tobytes()


@pytest.mark.parametrize("stop", [float("nan"), float("inf"), -1.0])
def test_cosimulate_refuses_a_non_finite_stop_time_in_one_line(fmus, stop):
    from orchestration.cosim import master
    from orchestration.errors import InputError
    from orchestration.system.model import Connection, Instance, System

    system = System(
        [Instance("integ", fmus["integrator"]), Instance("gain", fmus["gain"])],
        [Connection("integ.y", "gain.u"), Connection("gain.y", "integ.u")],
    )
    with pytest.raises(InputError, match="must be finite and after the start time"):
        master.cosimulate(system, "1/10", stop_time=stop)


def test_rows_so_far_of_a_streamed_recording_for_the_watchdog(monkeypatch):
    """What a watchdog writes while the run hangs: the rows on disk and the buffer's complete ones."""
    from orchestration.cosim import recorder

    monkeypatch.setattr(recorder, "STREAM_BYTES", 0)
    monkeypatch.setattr(recorder, "_CHUNK_ROWS", 4)
    rec = recorder.Recording(100, ["time", "a.y"], ["Real", "Real"], all_real=True)
    assert rec.stream
    for r in range(10):  # two chunks on disk, two rows in the buffer
        rec.put(r, [r / 10, float(r * r)])
    part = rec.partial()
    assert part["time"].tolist() == [r / 10 for r in range(10)]
    assert part["a.y"].tolist() == [float(r * r) for r in range(10)]
