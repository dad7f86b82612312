"""Fault injection (issue 11): bad input is one line with exit status 2, algebraic loops are
reported, SSP sources stay inside the archive; a study's FMU copies, cache and workers hold only
honest results, and nothing in a study runs for ever.

Every test here failed on the code before the fix it covers.
"""

from __future__ import annotations

import re
import shutil
import zipfile
from pathlib import Path

import pytest

from orchestration.cli import main
from orchestration.ssp import export_ssp
from orchestration.system import load_system
from test_master import build_test_fmus

HERE = Path(__file__).resolve().parent


def _loop_toml(path: Path, integ: str, gain: str, head: str = "stop_time = 1.0") -> Path:
    path.write_text(f'''{head}
[[instances]]
name = "integ"
fmu = "{integ}"
[instances.parameters]
y0 = 1.0
[[instances]]
name = "gain"
fmu = "{gain}"
[instances.parameters]
k = -1.0
[[connections]]
from = "integ.y"
to = "gain.u"
[[connections]]
from = "gain.y"
to = "integ.u"
''')
    return path


def _rewrite(src: Path, dest: Path, change) -> Path:
    """A copy of the archive ``src`` with its entries passed through ``change(dict)``."""
    with zipfile.ZipFile(src) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    change(entries)
    with zipfile.ZipFile(dest, "w") as z:
        for n, data in entries.items():
            z.writestr(n, data)
    return dest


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
        e[so] = e[so][: len(e[so]) // 2]          # a truncated library

    out["absolute"] = _rewrite(gain, d / "AbsoluteGain.fmu", absolute)
    out["no_binary"] = _rewrite(gain, d / "NoBinaryGain.fmu", no_binary)
    out["damaged"] = _rewrite(gain, d / "DamagedGain.fmu", damaged)
    out["dir"] = d
    return out


def _one_line_exit_2(capsys, *argv) -> str:
    code = main(list(argv))
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("robocosim: error:"), err
    assert "Traceback" not in err
    return lines[0]


# ---------------------------------------------------------------------- point 9: one line, exit 2
@pytest.mark.parametrize("stop", ["nan", "inf"])
def test_run_stop_time_nan_or_inf(fmus, tmp_path, capsys, stop):
    system = _loop_toml(tmp_path / "s.toml", fmus["integrator"].name, fmus["gain"].name)
    shutil.copy(fmus["integrator"], tmp_path)
    shutil.copy(fmus["gain"], tmp_path)
    line = _one_line_exit_2(capsys, "run", "--system", str(system), "--stop-time", stop,
                            "--output", str(tmp_path / "o"))
    assert "--stop-time" in line and stop in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("head, needle", [
    ("stop_time = nan", "stop_time nan must be finite"),
    ('stop_time = "abc"', "stop_time 'abc' is not a number"),
])
def test_system_file_bad_stop_time(fmus, tmp_path, capsys, head, needle):
    system = _loop_toml(tmp_path / "s.toml", str(fmus["integrator"]), str(fmus["gain"]), head)
    line = _one_line_exit_2(capsys, "run", "--system", str(system), "--output", str(tmp_path / "o"))
    assert needle in line and "s.toml" in line


def test_system_file_fmu_not_a_string(fmus, tmp_path, capsys):
    system = _loop_toml(tmp_path / "s.toml", str(fmus["integrator"]), "X")
    system.write_text(system.read_text().replace('fmu = "X"', "fmu = 3"))
    line = _one_line_exit_2(capsys, "run", "--system", str(system), "--output", str(tmp_path / "o"))
    assert "instance 'gain'" in line and "fmu = 3" in line


@pytest.mark.parametrize("which, needle", [
    ("absolute", "archive entry '/tmp/robocosim-planted.txt' lies outside the FMU"),
    ("no_binary", "no binary for this platform: 'binaries/linux64/TestGain.so' is missing"),
    ("damaged", "binary 'binaries/linux64/TestGain.so' is damaged: truncated"),
])
def test_unusable_fmu_archives(fmus, tmp_path, capsys, which, needle):
    system = _loop_toml(tmp_path / "s.toml", str(fmus["integrator"]), str(fmus[which]))
    line = _one_line_exit_2(capsys, "run", "--system", str(system), "--stop-time", "0.1",
                            "--output", str(tmp_path / "o"))
    assert needle in line and fmus[which].name in line and "instance 'gain'" in line
    assert not Path("/tmp/robocosim-planted.txt").exists() or which != "absolute"


def test_damaged_binary_inside_an_ssp_is_named_by_its_entry(fmus, tmp_path, capsys):
    ssp = export_ssp(load_system(_loop_toml(tmp_path / "s.toml", str(fmus["integrator"]),
                                            str(fmus["gain"]))), tmp_path / "s.ssp")
    bad = _rewrite(ssp, tmp_path / "bad.ssp", lambda e: e.__setitem__(
        "resources/gain_TestGain.fmu", fmus["damaged"].read_bytes()))
    line = _one_line_exit_2(capsys, "run", "--system", str(bad), "--output", str(tmp_path / "o"))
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
    system = _loop_toml(tmp_path / "s.toml", str(fmus["integrator"]), str(fmus["gain"]))
    code = main(["run", "--system", str(system), "--step", "abc", "--output", str(tmp_path / "o")])
    out, err = capsys.readouterr()
    assert code == 2 and "step abc s" not in out, out
    assert "communication step 'abc'" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("edit, needle", [
    (('from = "integ.y"', 'from = "integ.u"'), "source 'integ.u' is an input, not an output"),
    (('to = "gain.u"', 'to = "gain.y"'), "target 'gain.y' is an output, not an input"),
])
def test_causality_messages_have_the_right_article(fmus, tmp_path, capsys, edit, needle):
    system = _loop_toml(tmp_path / "s.toml", str(fmus["integrator"]), str(fmus["gain"]))
    system.write_text(system.read_text().replace(*edit))
    line = _one_line_exit_2(capsys, "run", "--system", str(system), "--output", str(tmp_path / "o"))
    assert needle in line, line


# ---------------------------------------------------------------------- point 11: SSP sources
@pytest.mark.parametrize("source", ["../outside.fmu", "ABSOLUTE", "resources/missing.fmu"])
def test_ssp_source_must_lie_inside_the_archive(fmus, tmp_path, capsys, source):
    ssp = export_ssp(load_system(_loop_toml(tmp_path / "s.toml", str(fmus["integrator"]),
                                            str(fmus["gain"]))), tmp_path / "s.ssp")
    outside = tmp_path / "outside.fmu"
    shutil.copy(fmus["gain"], outside)      # a readable FMU that must not be used
    if source == "ABSOLUTE":
        source = str(outside)
    old = "resources/gain_TestGain.fmu"

    def change(e):
        e["SystemStructure.ssd"] = e["SystemStructure.ssd"].replace(
            f'source="{old}"'.encode(), f'source="{source}"'.encode())
        if source == "resources/missing.fmu":
            del e[old]

    bad = _rewrite(ssp, tmp_path / "bad.ssp", change)
    line = _one_line_exit_2(capsys, "run", "--system", str(bad), "--stop-time", "0.1",
                            "--output", str(tmp_path / "o"))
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
    from orchestration.system import algebraic_loop_warnings

    resolved = load_system(_gain_loop(fmus, tmp_path)).resolve()
    (gs,) = algebraic_loop_warnings(resolved, "gauss-seidel")
    (jac,) = algebraic_loop_warnings(resolved, "jacobi")
    for w in (gs, jac):
        assert "algebraic loop through instances a, b (a.y -> b.u, b.y -> a.u)" in w
        assert "one-step delay in the loop" in w
    assert "a.u receives the value of the previous step" in gs
    assert "every connection" in jac
    # the integrator-gain loop is none: the integrator has no direct feedthrough
    loop = _loop_toml(tmp_path / "s.toml", str(fmus["integrator"]), str(fmus["gain"]))
    assert algebraic_loop_warnings(load_system(loop).resolve(), "jacobi") == []
    for scheme in ("gauss-seidel", "jacobi"):
        code = main(["run", "--system", str(_gain_loop(fmus, tmp_path)), "--scheme", scheme,
                     "--output", str(tmp_path / scheme)])
        err = capsys.readouterr().err
        assert code == 0, err
        assert re.search(r"robocosim: warning: algebraic loop through instances a, b .* one-step "
                         r"delay in the loop", err), err
