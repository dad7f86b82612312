"""Shared fixtures: the FMUs are built once per test session into a temporary folder.

The session runs with a temporary folder of its own (``TMPDIR``, also for the processes it starts):
whatever is left in it when the session ends, other than pytest's own folder, was left behind by
the code under test (an FMU unzip folder of a failed or killed run, say) and fails the session.
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pytest

_TMP = Path(tempfile.mkdtemp(prefix="robocosim-tests-"))
os.environ["TMPDIR"] = str(_TMP)
tempfile.tempdir = str(_TMP)


#: removed at exit by the code under test (load_ssp's unpacked archives), checked then
_AT_EXIT = ("robocosim_ssp_",)


def _left(*ignore: str) -> list[str]:
    return sorted(p.name for p in _TMP.iterdir() if not p.name.startswith(("pytest-of-", *ignore)))


def pytest_sessionfinish(session, exitstatus):
    left = _left(*_AT_EXIT)
    if left:
        session.config.get_terminal_writer().line(
            f"left behind in the temporary folder {_TMP}: {', '.join(left)}", red=True
        )
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


@atexit.register  # registered first, so it runs after every exit handler of the code under test
def _check_at_exit() -> None:
    left = _left()
    shutil.rmtree(_TMP, ignore_errors=True)
    if left:
        sys.stderr.write(f"left behind at exit in the temporary folder {_TMP}: {', '.join(left)}\n")
        sys.stderr.flush()
        os._exit(1)


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory):
    from orchestration.paper.fmus import build_fmus

    return build_fmus(tmp_path_factory.mktemp("fmus"))


@pytest.fixture(scope="session")
def built_fmus3(built_fmus):
    """The FMI 3.0 paper FMUs, built once per session into the fmi3/ folder of built_fmus'."""
    from orchestration.paper.fmus import build_fmus

    return build_fmus(built_fmus["RobotPlant"].parent / "fmi3", fmi_version=3)


@pytest.fixture(scope="session")
def c_host(tmp_path_factory):
    """tests/c_host/host.c compiled: a C host of the FMI 2.0 pair, no libpython linked."""
    from c_hosts import compile_host

    return compile_host(2, tmp_path_factory.mktemp("host") / "host")


@pytest.fixture(scope="session")
def host3(tmp_path_factory):
    """tests/c_host/host3.c compiled: a C host of the FMI 3.0 pair, no libpython linked."""
    from c_hosts import compile_host

    return compile_host(3, tmp_path_factory.mktemp("host3") / "host3")


@dataclass(frozen=True)
class Fmi:
    """The paper's pair of one FMI version, and what a host meets differently in it."""

    version: int
    fmus: dict[str, Path]  # name -> FMU file
    platform: str  # the folder of this platform's binary: binaries/<platform>/<id>.so
    runtime: str  # the C source of the binary (orchestration/fmu_runtime/)
    host: str  # the fixture of the C host of this version (tests/c_host/)
    refused: int  # that host's exit status when the plant cannot be instantiated
    opened: type  # the FMPy harness of this version (tests/fmpy_helpers.py)


@pytest.fixture(scope="module", params=[2, 3], ids=["fmi2", "fmi3"])
def fmi(request, built_fmus) -> Fmi:
    """The paper's pair of FMI 2.0, then of FMI 3.0 (test ids ``[fmi2]``, ``[fmi3]``)."""
    from fmpy_helpers import Opened, Opened3

    if request.param == 2:
        return Fmi(2, built_fmus, "linux64", "fmi2.c", "c_host", 3, Opened)
    fmus = request.getfixturevalue("built_fmus3")
    return Fmi(3, fmus, "x86_64-linux", "fmi3.c", "host3", 5, Opened3)


@pytest.fixture
def host(request, fmi) -> Path:
    """The C host of ``fmi``'s version (``c_host`` or ``host3``), compiled once per session."""
    return request.getfixturevalue(fmi.host)


@pytest.fixture(scope="session")
def analytic_fmus(tmp_path_factory):
    """The analytical test FMUs: an integrator (no feedthrough) and a gain."""
    from script_fmus import build_test_fmus

    return build_test_fmus(tmp_path_factory.mktemp("analytic_fmus"))


#: fixtures that compile C code of the tests (test FMUs, hosts) with gcc
GCC_FIXTURES = {"leaky", "cf", "c_host", "host3", "host"}


#: fixtures that build FMUs (the paper's, the analytical test FMUs, the oscillator, a benchmark
#: run), directly or through the fixtures they use
FMU_FIXTURES = {"built_fmus", "analytic_fmus", "fmus", "osc_dir", "loop_files", "quick_run"}


def pytest_collection_modifyitems(config, items):
    """Mark the tests that use a fixture of GCC_FIXTURES ``gcc`` and of FMU_FIXTURES ``fmus`` (also
    through another fixture): ``make test-fast`` leaves them out."""
    for item in items:
        used = set(getattr(item, "fixturenames", ()))
        if GCC_FIXTURES & used:
            item.add_marker(pytest.mark.gcc)
        if FMU_FIXTURES & used:
            item.add_marker(pytest.mark.fmus)
