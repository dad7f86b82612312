"""Bounded work: inputs that would hang, exhaust memory or end in a traceback are refused in one
line (exit status 2) before the work starts."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
import threading
import zipfile
from pathlib import Path

import pytest

from orchestration.cli.main import main
from plant_src import ParameterError, PlantParameters, RobotPlant
from plant_src.integrator import RosenbrockIntegrator


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert re.match(r"robocosim( [a-z-]+)?: error: ", err), err
    return err


# ---------------------------------------------------------------------- the plant's internal step
def _advance_in_thread(integrator: RosenbrockIntegrator, t0: float, t1: float):
    """What ``integrator.advance`` raised (None: returned), or "hangs" after 10 s."""
    plant = integrator.plant
    x = plant.initial_state()
    outcome: list = []

    def target() -> None:
        try:
            integrator.advance(x, t0, t1, (0.0, 0.0, 0.0))
            outcome.append(None)
        except Exception as exc:  # noqa: BLE001 - the test looks at what it is
            outcome.append(exc)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(10.0)
    return outcome[0] if outcome else "hangs"


@pytest.mark.parametrize("tolerance", [1e-7, 0.0])
def test_an_internal_step_that_cannot_advance_time_is_an_error_at_once(tolerance):
    plant = RobotPlant(PlantParameters())
    integ = RosenbrockIntegrator(plant, max_step=1e-300, tolerance=tolerance)
    exc = _advance_in_thread(integ, 1.0, 1.001)
    assert isinstance(exc, FloatingPointError), exc
    assert "below the resolution of time" in str(exc) and "\n" not in str(exc)


def test_the_smallest_step_that_advances_time_still_integrates():
    plant = RobotPlant(PlantParameters())
    integ = RosenbrockIntegrator(plant, max_step=1e-6, tolerance=0.0)
    assert _advance_in_thread(integ, 0.0, 1e-5) is None
    assert integ.steps_taken == 10


def test_max_internal_step_has_a_lower_bound():
    with pytest.raises(ParameterError, match="max_internal_step.*>= 1e-08"):
        PlantParameters(max_internal_step=1e-300)
    assert PlantParameters(max_internal_step=1e-8).max_internal_step == 1e-8


@pytest.mark.parametrize(
    "flags,expected",
    [
        (["--set", "plant.max_internal_step=1e-300"], "must be >= 1e-08"),
        (
            ["--set", "plant.max_internal_step=1e-8", "--stop-time", "1e5"],
            "is below what time resolves over a run to 100000 s",
        ),
    ],
)
def test_run_refuses_a_plant_step_time_cannot_resolve(
    built_fmus, tmp_path, capsys, flags, expected
):
    fmu_dir = next(iter(built_fmus.values())).parent
    argv = ["run", "--fmu-dir", str(fmu_dir), "--output", str(tmp_path / "out"), *flags]
    assert main(argv) == 2
    err = _one_line_error(capsys)
    assert "max_internal_step" in err and expected in err
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------- the reference's memory
def test_reference_refuses_rows_that_do_not_fit_in_memory(tmp_path, capsys, monkeypatch):
    from orchestration.cosim import recorder

    monkeypatch.setattr(recorder, "available_memory", lambda: 4 * 1024**2)  # 4 MiB available
    out = tmp_path / "ref"
    argv = [
        "reference",
        "--stop-time",
        "20",
        "--output-interval",
        "0.01",
        "--no-figures",
        "--output",
        str(out),
    ]
    assert main(argv) == 2
    err = _one_line_error(capsys)
    assert "needs 10.3 MB (2001 rows x 103 columns)" in err and "--output-interval" in err
    assert not out.exists()


def test_reference_counts_the_rows_it_records():
    from orchestration.paper.monolithic import row_count

    assert row_count(1e7, 0.01) == 10**9 + 1 and row_count(1.0, 0.01) == 101


# ---------------------------------------------------------------------- FMU archives and binaries
PASS_SO = "binaries/linux64/Passthrough.so"


@pytest.fixture(scope="module")
def passlib(tmp_path_factory):
    """The Passthrough test FMU's compiled binary (bytes) and the folder it is in."""
    from c_fmus import compile_c, needs_gcc

    needs_gcc()
    d = tmp_path_factory.mktemp("bounds_c")
    return compile_c("Passthrough", d).read_bytes(), d


def _fmu(path: Path, binary: bytes, pad: int = 0, extra: dict | None = None) -> Path:
    """A Passthrough FMU at ``path`` with ``binary`` (and ``pad`` zero bytes after it, written in
    streaming writes) and ``extra`` entries (name -> bytes)."""
    from c_fmus import SRC

    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        z.writestr("modelDescription.xml", (SRC / "Passthrough.xml").read_text())
        with z.open(PASS_SO, "w", force_zip64=True) as f:
            f.write(binary)
            chunk = bytes(min(pad, 1 << 22))
            for _ in range(pad // len(chunk) if pad else 0):
                f.write(chunk)
        for name, data in (extra or {}).items():
            z.writestr(name, data)
    return path


def _system(fmu: Path) -> Path:
    path = fmu.with_suffix(".toml")
    path.write_text(f'stop_time = 0.1\n[[instances]]\nname = "p"\nfmu = "{fmu}"\n')
    return path


def _refused(capsys, tmp_path, fmu: Path, commands=("inspect", "run")) -> list[str]:
    """The one-line errors of ``robocosim inspect FMU`` and ``robocosim run --system`` of it."""
    lines = []
    for command in commands:
        argv = (
            ["inspect", str(fmu)]
            if command == "inspect"
            else ["run", "--system", str(_system(fmu)), "--no-figures", "--output", str(tmp_path)]
        )
        assert main(argv) == 2, command
        lines.append(_one_line_error(capsys))
    assert not (tmp_path / "results.csv").exists()
    return lines


def test_a_member_declaring_more_than_the_limit_is_refused_unread(
    passlib, tmp_path, capsys, monkeypatch
):
    from orchestration.fmi import inspect

    monkeypatch.setattr(inspect, "MEMBER_LIMIT", 8 * 1024**2)
    fmu = _fmu(tmp_path / "bomb.fmu", passlib[0], pad=16 * 1024**2)
    assert fmu.stat().st_size < 200_000  # a zip bomb: 16 MiB of zeros in a few kB
    for err in _refused(capsys, tmp_path / "out", fmu):
        assert f"'{fmu}' is not a usable FMU: archive entry '{PASS_SO}' unpacks to" in err
        assert "more than the 8 MiB a member may" in err


def test_members_declaring_more_than_the_total_limit_are_refused(
    passlib, tmp_path, capsys, monkeypatch
):
    from orchestration.fmi import inspect

    monkeypatch.setattr(inspect, "ARCHIVE_LIMIT", 4 * 1024**2)
    zeros = bytes(3 * 1024**2)
    fmu = _fmu(
        tmp_path / "many.fmu", passlib[0], extra={"resources/a": zeros, "resources/b": zeros}
    )
    (err,) = _refused(capsys, tmp_path / "out", fmu, ["inspect"])
    assert "its 4 entries unpack to 6" in err and "more than the 4 MiB an FMU may" in err


def test_the_elf_check_reads_a_padded_binary_in_part(passlib, tmp_path):
    import tracemalloc

    from orchestration.fmi.inspect import check_fmu_archive

    fmu = _fmu(tmp_path / "padded.fmu", passlib[0], pad=48 * 1024**2)
    tracemalloc.start()
    try:
        check_fmu_archive(fmu, "Passthrough")  # whole and usable: the zeros follow the library
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 4 * 1024**2, peak  # the 48 MiB binary was not read whole


@pytest.mark.parametrize("entry", ["resources/a:b.txt", "resources\\data.txt"])
def test_an_entry_with_a_colon_or_backslash_is_one_line(passlib, tmp_path, capsys, entry):
    fmu = _fmu(tmp_path / "names.fmu", passlib[0], extra={entry: b"1"})
    sep = ":" if ":" in entry else "\\"
    for err in _refused(capsys, tmp_path / "out", fmu):
        assert f"'{fmu}' is not a usable FMU: archive entry '{entry}' has a '{sep}'" in err


def test_an_executable_instead_of_a_shared_library_is_one_line(passlib, tmp_path, capsys):
    binary = bytearray(passlib[0])
    binary[16:18] = (2).to_bytes(2, "little")  # e_type ET_EXEC
    fmu = _fmu(tmp_path / "exec.fmu", bytes(binary))
    (err,) = _refused(capsys, tmp_path / "out", fmu, ["run"])
    assert (
        f"its binary '{PASS_SO}' is damaged: not a shared library (ELF type 2: an executable)"
        in err
    )


def test_a_binary_that_needs_a_missing_library_is_one_line(passlib, tmp_path, capsys):
    import fmpy
    from c_fmus import SRC

    d = tmp_path / "lib"
    d.mkdir()
    (d / "dep.c").write_text("int robocosim_bounds_dep(void) { return 1; }\n")
    gcc = ["gcc", "-shared", "-fPIC", "-O0"]
    subprocess.run([*gcc, "-o", str(d / "libbounds_gone.so"), str(d / "dep.c")], check=True)
    include = ["-I", str(Path(fmpy.__file__).parent / "c-code"), "-I", str(SRC)]
    lib = d / "Passthrough.so"
    subprocess.run(
        [*gcc, *include, "-o", str(lib), str(SRC / "Passthrough.c")]
        + ["-L", str(d), "-Wl,--no-as-needed", "-lbounds_gone"],
        check=True,
    )
    fmu = _fmu(tmp_path / "needs.fmu", lib.read_bytes())  # libbounds_gone.so is not in it
    (err,) = _refused(capsys, tmp_path / "out", fmu, ["run"])
    assert f"instance 'p': {fmu} cannot be loaded: its binary '{PASS_SO}': " in err
    assert "libbounds_gone.so: cannot open shared object file" in err
    assert Path.cwd() != d  # FMPy changes into the library's folder; it is changed back


def test_a_binary_without_fmi2DoStep_is_one_line(passlib, tmp_path, capsys):
    binary = passlib[0].replace(b"fmi2DoStep\x00", b"fmi2DoStop\x00")
    assert binary != passlib[0]
    fmu = _fmu(tmp_path / "nostep.fmu", binary)
    (err,) = _refused(capsys, tmp_path / "out", fmu, ["run"])
    assert err.endswith(
        f"instance 'p': {fmu} cannot be loaded: its binary '{PASS_SO}': "
        f"it lacks the FMI function fmi2DoStep"
    )


# ---------------------------------------------------------------------- unzip folders after kill -9
def _marked(name: str, pid: int, started) -> Path:
    folder = Path(tempfile.gettempdir()) / name
    (folder / "fmu").mkdir(parents=True)
    (folder / "fmu" / "modelDescription.xml").write_text("<x/>")
    from orchestration.fmi.unzip import _namespace

    marker = {"owner": "robocosim FMU unzip folder", "pid": pid, "started": started}
    marker["ns"] = _namespace()
    (folder / "robocosim-unzip.json").write_text(json.dumps(marker))
    return folder


def test_unzip_folders_of_ended_processes_are_removed_at_the_next_instantiation(passlib, capsys):
    from orchestration.cosim.master import cosimulate
    from orchestration.fmi.unzip import _started
    from orchestration.system.model import Instance, System

    ended = subprocess.Popen(["true"])
    ended.wait()
    stale = _marked("robocosim_fmu_bounds_stale", ended.pid, 1)
    alive = _marked("robocosim_fmu_bounds_alive", os.getpid(), _started(os.getpid()))
    foreign = Path(tempfile.gettempdir()) / "robocosim_fmu_bounds_unmarked"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("not robocosim's")
    try:
        fmu = _fmu(Path(tempfile.gettempdir()) / "bounds_pass.fmu", passlib[0])
        cosimulate(System([Instance("p", fmu)], stop_time=0.1), "0.1")
        err = capsys.readouterr().err
        assert not stale.exists()
        assert (
            f"robocosim: removed {stale}, the FMU folder of process {ended.pid}, which has ended"
            in err
        )
        assert alive.exists() and (foreign / "notes.txt").read_text() == "not robocosim's"
        assert err.count("robocosim: removed") == 1
    finally:
        for p in (stale, alive, foreign):
            shutil.rmtree(p, ignore_errors=True)
        Path(tempfile.gettempdir(), "bounds_pass.fmu").unlink(missing_ok=True)


def test_an_unzip_folder_records_its_owner(passlib, tmp_path):
    from orchestration.fmi.unzip import unzip_fmu

    top, inner = unzip_fmu(_fmu(tmp_path / "p.fmu", passlib[0]), "p.fmu")
    try:
        marker = json.loads(Path(top, "robocosim-unzip.json").read_text())
        assert marker["pid"] == os.getpid() and Path(inner, PASS_SO).is_file()
    finally:
        shutil.rmtree(top)


# ---------------------------------------------------------------------- String recordings
def _string_system(tmp_path: Path, fmu: Path, text: str, stop: float = 1.0) -> Path:
    path = tmp_path / "strings.toml"
    path.write_text(
        f'stop_time = {stop}\nerror_signals = ["p.real_out"]\n'
        f'[[instances]]\nname = "p"\nfmu = "{fmu}"\n'
        f'[instances.parameters]\nstring_in = "{text}"\n'
    )
    return path


def _run_strings(tmp_path, system: Path, *flags) -> int:
    out = tmp_path / "out"
    return main(["run", "--system", str(system), "--no-figures", "--output", str(out), *flags])


def test_a_string_output_longer_than_the_bound_is_refused_before_stepping(
    passlib, tmp_path, capsys
):
    fmu = _fmu(tmp_path / "p.fmu", passlib[0])
    system = _string_system(tmp_path, fmu, "x" * 5_000_000)
    assert _run_strings(tmp_path, system, "--step", "0.5") == 2
    err = _one_line_error(capsys)
    assert err.endswith(
        "String output 'p.string_out' is 5000000 characters long at t = 0.0 s, more than the "
        "65536 a recording takes; leave it out with --record 'instance.variable' patterns"
    )
    assert not (tmp_path / "out").exists()
    # without the String output recorded the same run goes through
    assert _run_strings(tmp_path, system, "--step", "0.5", "--record", "p.real_out") == 0


def test_the_adaptive_run_bounds_string_outputs_too(passlib, tmp_path, capsys):
    fmu = _fmu(tmp_path / "p.fmu", passlib[0])
    system = _string_system(tmp_path, fmu, "x" * 70_000)
    argv = ["adaptive", "--system", str(system), "--no-figures", "--output", str(tmp_path / "o")]
    assert main(argv) == 2
    assert "'p.string_out' is 70000 characters long at t = 0.0 s" in _one_line_error(capsys)


def test_string_columns_are_sized_by_their_first_values(passlib, tmp_path, capsys, monkeypatch):
    from orchestration.cosim import recorder

    monkeypatch.setattr(recorder, "available_memory", lambda: 64 * 1024**2)
    fmu = _fmu(tmp_path / "p.fmu", passlib[0])
    system = _string_system(tmp_path, fmu, "y" * 60_000)
    assert _run_strings(tmp_path, system, "--step", "0.001") == 2  # 1001 rows of 60 000 chars
    err = _one_line_error(capsys)
    assert "the recording needs 300 MB (1001 rows x 6 columns)" in err
    assert "String output 'p.string_out' is 60000 characters long at t = 0.0 s" in err
    assert _run_strings(tmp_path, system, "--step", "0.001", "--decimation", "100") == 0


def test_a_string_that_grows_past_the_bound_stops_the_run_keeping_its_rows():
    from orchestration.cosim.recorder import Recording
    from orchestration.cosim.session import RunStop

    rec = Recording(10, ["time", "p.s"], ["Real", "String"], False)
    rec.put(0, [0.0, "a"])
    rec.put(1, [0.1, "bb"])
    with pytest.raises(RunStop, match="'p.s' is 70000 characters long at t = 0.2 s"):
        rec.put(2, [0.2, "c" * 70_000])
    assert rec.signals(2)["p.s"].tolist() == ["a", "bb"]


def test_a_string_that_grows_past_the_memory_stops_the_run(monkeypatch):
    from orchestration.cosim import recorder
    from orchestration.cosim.session import RunStop

    monkeypatch.setattr(recorder, "available_memory", lambda: 64 * 1024**2)
    rec = recorder.Recording(1001, ["time", "p.s"], ["Real", "String"], False)
    rec.put(0, [0.0, "a"])
    rec.put(1, [0.001, "b" * 100])  # 1001 rows of 100 characters fit
    with pytest.raises(RunStop, match=r"the rest of the recording needs 300 MB.*'p.s' is 60000"):
        rec.put(2, [0.002, "c" * 60_000])
    assert rec.signals(2)["p.s"].tolist() == ["a", "b" * 100]
