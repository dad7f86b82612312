"""The FMU binaries' guard (fmu_runtime/cosim_core.c): calls out of order, bad instance pointers,
FMU states overwritten in place, a failed reset and resource paths of any bytes, for FMI 2.0 and
3.0 alike, through FMPy's ctypes functions (tests/fmu_guard_host.py)."""

from __future__ import annotations

import ctypes
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from fmu_guard_host import RawHost

HERE = Path(__file__).resolve().parent
ERROR = 3
VERSIONS = pytest.mark.parametrize("v", [2, 3])


@pytest.fixture(scope="session")
def fragile(tmp_path_factory) -> dict[int, Path]:
    """tests/fmus_src/TestFragile.py as an FMI 2.0 and an FMI 3.0 FMU."""
    from orchestration.fmi.build import build_script_fmu
    from orchestration.fmi.build3 import build_script_fmu3

    d = tmp_path_factory.mktemp("fragile")
    script = HERE / "fmus_src" / "TestFragile.py"
    (d / "2").mkdir()
    return {
        2: build_script_fmu(script, dest_dir=d / "2"),
        3: build_script_fmu3(script, dest_dir=d / "3"),
    }


@pytest.fixture
def host(fragile, request):
    h = RawHost(fragile[request.param], request.param)
    yield h
    h.free()
    h.close()


def _refused(h: RawHost, status: int, *needles: str) -> None:
    """status is Error and the last message, logged with status Error, holds every needle."""
    assert status == ERROR, h.messages
    assert h.messages and h.messages[-1][0] == ERROR
    for n in needles:
        assert n in h.last(), (n, h.last())


@pytest.mark.parametrize("host", [2, 3], indirect=True)
def test_calls_out_of_order_are_errors_with_one_logged_line(host):
    h, f = host, f"fmi{host.v}"
    _refused(
        h,
        h.step(0.0, 1e-3),
        f"{f}DoStep called out of order: the instance is instantiated; allowed only when it is "
        "in step mode",
    )
    _refused(h, h.call("ExitInitializationMode"), "the instance is instantiated")
    if h.v == 2:  # FMI 2.0 reads values from initialization mode on
        _refused(h, h.get("y")[0], "fmi2GetReal called out of order: the instance is instantiated")
    assert h.init() == 0
    _refused(
        h,
        h.call("ExitInitializationMode"),
        "the instance is in step mode; allowed only when it is in initialization mode",
    )
    assert h.set("u", 2.0) == 0 and h.step(0.0, 1e-3) == 0
    for t in (0.0, 0.5):  # backwards, and ahead of the instance's time
        _refused(
            h,
            h.step(t, 1e-3),
            f"{f}DoStep: currentCommunicationPoint = {t:g} s is not the instance's time 0.001 s",
        )
    assert h.get("y") == (0, 2e-3)  # the refused steps changed nothing
    for k in range(1, 5):  # t_k = k h against the instance's sum of steps: within rounding
        assert h.step(k * 1e-3, 1e-3) == 0
    assert h.call("Terminate") == 0
    _refused(h, h.step(5e-3, 1e-3), "the instance is terminated; allowed only when it is in step")
    _refused(h, h.call("Terminate"), "the instance is terminated")
    assert h.get("y") == (0, pytest.approx(1e-2))  # values can be read after terminate


@pytest.mark.parametrize("host", [2, 3], indirect=True)
def test_a_failed_step_leaves_the_error_state_until_a_state_is_restored(host):
    h, f = host, f"fmi{host.v}"
    assert h.init() == 0
    saved = ctypes.c_void_p()
    assert h.get_state(saved) == 0
    assert h.set("u", 13.0) == 0
    _refused(h, h.step(0.0, 1e-3), "u = 13 breaks this step")
    _refused(
        h,
        h.step(0.0, 1e-3),
        f"{f}DoStep called out of order: the instance is in the error state after a failed "
        f"{f}DoStep; allowed only when it is in step mode",
    )
    _refused(h, h.set("u", 1.0), "the instance is in the error state")
    assert h.get("y")[0] == 0  # values can be read for diagnosis
    assert h.set_state(saved) == 0  # back to the saved point: stepping resumes there
    assert h.get("u") == (0, 0.0) and h.step(0.0, 1e-3) == 0
    assert h.free_state(saved) == 0 and saved.value is None


@pytest.fixture(scope="session")
def plants(built_fmus) -> dict[int, Path]:
    """The paper's plant FMU of both versions (its states are dicts that CPython recycles)."""
    from orchestration.paper.fmus import build_fmus

    d = built_fmus["RobotPlant"].parent
    return {2: built_fmus["RobotPlant"], 3: build_fmus(d / "fmi3", fmi_version=3)["RobotPlant"]}


@VERSIONS
def test_a_state_overwritten_in_place_serializes_as_the_new_state(plants, v):
    """GetFMUstate into s, SerializeFMUstate(s), GetFMUstate into s again n times (a step before
    each), SerializeFMUstate(s): the bytes are those of the newest state. The old binary cached
    them by the address of the state's Python object, which the fourth new state took over."""
    h = RawHost(plants[v], v)
    try:
        assert h.init() == 0 and h.set("u2", 5.0) == 0
        s, t = ctypes.c_void_p(), 0
        for n in range(1, 7):
            assert h.get_state(s) == 0
            before = h.serialize(s)
            for _ in range(n):
                assert h.step(t * 1e-3, 1e-3) == 0 and h.get_state(s) == 0  # overwritten
                t += 1
            fresh = ctypes.c_void_p()
            assert h.get_state(fresh) == 0
            assert h.serialize(s) == h.serialize(fresh) != before, n
            assert h.free_state(fresh) == 0
        y = h.get("F_n")[1]
        restored = h.deserialize(h.serialize(s))
        assert h.step(t * 1e-3, 1e-3) == 0 and h.get("F_n")[1] != y
        assert h.set_state(restored) == 0 and h.get("F_n")[1] == y
        assert h.step(t * 1e-3, 1e-3) == 0  # the restored state carries the instance's time
        for state in (s, restored):
            assert h.free_state(state) == 0
    finally:
        h.free()
        h.close()


@pytest.mark.parametrize("host", [2, 3], indirect=True)
def test_bytes_of_another_fmu_are_not_taken_for_a_state(host):
    h = host
    assert h.init() == 0
    assert h.deserialize(b"x" * 100) is None
    _refused(h, ERROR, "the bytes are not a serialized FMU state of this FMU")


def _child(scenario: str, v: int, fmu: Path, tmp_path: Path) -> dict:
    """A scenario of fmu_guard_host.py in a child process (a bad pointer would crash this one)."""
    env = {**os.environ, "TMPDIR": str(tmp_path), "PYTHONPATH": os.pathsep.join(sys.path)}
    r = subprocess.run(
        [sys.executable, str(HERE / "fmu_guard_host.py"), scenario, str(v), str(fmu)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=120,
    )
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    return json.loads(r.stdout.splitlines()[-1])


@VERSIONS
def test_null_and_freed_instances_are_errors_never_dereferenced(fragile, v, tmp_path):
    seen = _child("bad_pointers", v, fragile[v], tmp_path)
    assert seen["null"] == [ERROR] * 4 and seen["null_state"] == ERROR
    assert seen["freed"] == [ERROR] * 4
    assert seen["live_step"] == 0  # the other instance is untouched


@VERSIONS
def test_a_failed_reset_leaves_an_instance_that_can_only_be_freed(fragile, v, tmp_path):
    seen = _child("failed_reset", v, fragile[v], tmp_path)
    assert seen["reset"] == ERROR
    assert f"fmi{v}Reset: " in seen["reset_message"]
    assert "no slave (ROBOCOSIM_TEST_NO_SLAVE is set)" in seen["reset_message"]
    assert seen["after"] == [ERROR] * 6
    assert seen["after_message"] == (
        f"fmi{v}Terminate: the instance failed in fmi{v}Reset and can only be freed "
        f"(fmi{v}FreeInstance)"
    )


def _non_utf8_folder(tmp_path: Path) -> Path:
    d = tmp_path / os.fsdecode(b"robo\xffcosim")  # a byte no UTF-8 name has
    d.mkdir()
    return d


@VERSIONS
def test_an_fmu_unzipped_into_a_non_utf8_folder_instantiates(fragile, v, tmp_path):
    folder = _non_utf8_folder(tmp_path)
    h = RawHost(fragile[v], v, unzip_dir=str(folder / "fmu"))
    try:
        assert h.c.value, h.messages
        assert h.init() == 0 and h.set("u", 1.0) == 0 and h.step(0.0, 0.5) == 0
        assert h.get("y") == (0, 0.5)
    finally:
        h.free()
        h.close()


@VERSIONS
def test_a_run_with_a_non_utf8_temporary_folder_gives_the_same_results(
    plants, v, tmp_path, monkeypatch
):
    from orchestration import cosimulate, paper_system

    system = paper_system(plants[2].parent, fmi_version=v)
    expected = cosimulate(system, stop_time=0.01)
    monkeypatch.setattr(tempfile, "tempdir", str(_non_utf8_folder(tmp_path)))
    got = cosimulate(system, stop_time=0.01)
    assert all(np.array_equal(got.signals[n], expected.signals[n]) for n in got.signals.dtype.names)
