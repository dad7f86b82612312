"""The FMI 3.0 variants of the paper's FMUs: what they declare, and that the master runs them,
alone and mixed with the FMI 2.0 ones, bit for bit like the FMI 2.0 pair."""

from __future__ import annotations

import csv
import dataclasses
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import robocosim
from fmpy import extract, read_model_description
from fmpy.validation import validate_fmu
from system_files import paper_toml

from orchestration import cosimulate, cosimulate_adaptive, paper_system
from orchestration.errors import FmuCallError, FmuFileError, InputError

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
linux_gcc = pytest.mark.skipif(
    shutil.which("gcc") is None or not sys.platform.startswith("linux"), reason="needs gcc on Linux"
)


@pytest.fixture(scope="session")
def fmu_dir(built_fmus, built_fmus3):
    """The folder of the FMI 2.0 paper FMUs, with the FMI 3.0 ones in its fmi3/."""
    return built_fmus["RobotPlant"].parent


def _same(a, b) -> bool:
    return a.signals.dtype == b.signals.dtype and all(
        np.array_equal(a.signals[n], b.signals[n]) for n in a.signals.dtype.names
    )


def _mixed(fmu_dir, **kw):
    """Plant of FMI 3.0, controller of FMI 2.0."""
    s2 = paper_system(fmu_dir, **kw)
    s3 = paper_system(fmu_dir, fmi_version=3, **kw)
    return dataclasses.replace(s2, instances=[s3.instances[0], s2.instances[1]])


# ------------------------------------------------------------------ the FMUs
@pytest.mark.parametrize("name", ["RobotPlant", "CooperativeController"])
def test_fmi3_fmus_validate_and_declare_what_the_fmi2_ones_do(fmu_dir, name):
    path3 = fmu_dir / "fmi3" / f"{name}.fmu"
    assert validate_fmu(str(path3)) == []
    md2 = read_model_description(str(fmu_dir / f"{name}.fmu"))
    md3 = read_model_description(str(path3))
    assert md3.fmiVersion == "3.0" and md3.modelExchange is None
    cs = md3.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert cs.canHandleVariableCommunicationStepSize
    de2, de3 = md2.defaultExperiment, md3.defaultExperiment
    assert (de3.startTime, de3.stopTime, de3.stepSize) == (
        de2.startTime,
        de2.stopTime,
        de2.stepSize,
    )
    assert {u.name for u in md3.unitDefinitions} == {u.name for u in md2.unitDefinitions}
    v2 = {v.name: v for v in md2.modelVariables}
    v3 = {v.name: v for v in md3.modelVariables if v.causality != "independent"}
    assert list(v3) == list(v2)
    for n, a in v2.items():
        b = v3[n]
        assert (b.valueReference, b.causality, b.variability, b.unit, b.start, b.description) == (
            a.valueReference,
            a.causality,
            a.variability,
            a.unit,
            a.start,
            a.description,
        )
        assert b.type == {"Real": "Float64", "Integer": "Int32"}[a.type]
        assert (b.derivative and b.derivative.name) == (a.derivative and a.derivative.name)
    deps2 = {o.variable.name: [d.name for d in o.dependencies] for o in md2.outputs}
    deps3 = {o.variable.name: [d.name for d in o.dependencies] for o in md3.outputs}
    assert deps3 == deps2
    assert [v.name for v in md3.modelVariables if v.causality == "independent"] == ["time"]
    # the token is the binary's: derived from the content, not the FMI 2.0 GUID
    assert md3.instantiationToken.startswith("{") and md3.instantiationToken != md2.guid


def test_fmi3_build_is_deterministic_and_stale_detection_works(fmu_dir, tmp_path):
    from orchestration.paper.fmus import build_fmus, stale_fmus

    assert stale_fmus(fmu_dir / "fmi3", fmi_version=3) == []
    assert stale_fmus(fmu_dir / "fmi3", fmi_version=2) == list(stale_fmus(fmu_dir / "fmi3"))
    again = build_fmus(tmp_path, ["RobotPlant"], fmi_version=3)["RobotPlant"]
    assert again.read_bytes() == (fmu_dir / "fmi3" / "RobotPlant.fmu").read_bytes()


# ------------------------------------------------------------------ the master
@pytest.mark.slow
def test_closed_loop_fmi3_and_mixed_equal_fmi2_bit_for_bit_over_10_s(fmu_dir):
    ref = cosimulate(paper_system(fmu_dir), "0.001", stop_time=10.0)
    assert ref.error is None and len(ref.signals) == 10001
    fmi3 = cosimulate(paper_system(fmu_dir, fmi_version=3), "0.001", stop_time=10.0)
    assert _same(ref, fmi3)
    mixed = cosimulate(_mixed(fmu_dir), "0.001", stop_time=10.0)
    assert _same(ref, mixed)


@pytest.mark.parametrize(
    "kw",
    [{"scheme": "jacobi"}, {"extrapolation": 1}, {"step": "1/600"}],
    ids=["jacobi", "extrapolation", "exact-grid"],
)
def test_schemes_through_fmi3_equal_fmi2(fmu_dir, kw):
    kw = {"step": "0.001", **kw}
    with pytest.warns() if "extrapolation" in kw else _nothing():
        ref = cosimulate(paper_system(fmu_dir), stop_time=0.3, **kw)
        for system in (paper_system(fmu_dir, fmi_version=3), _mixed(fmu_dir)):
            assert _same(ref, cosimulate(system, stop_time=0.3, **kw))


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_multirate_through_fmi3_equals_fmi2(fmu_dir):
    def rated(system):
        plant, ctrl = system.instances
        return dataclasses.replace(system, instances=[dataclasses.replace(plant, rate=2), ctrl])

    ref = cosimulate(rated(paper_system(fmu_dir)), "0.002", stop_time=0.3)
    assert ref.error is None
    assert _same(
        ref, cosimulate(rated(paper_system(fmu_dir, fmi_version=3)), "0.002", stop_time=0.3)
    )


def test_adaptive_with_rollback_through_fmi3_equals_fmi2(fmu_dir):
    kw = {"stop_time": 0.2, "rtol": 1e-5, "atol": 1e-7}
    ref = cosimulate_adaptive(paper_system(fmu_dir), **kw)
    assert ref.error is None
    fmi3 = cosimulate_adaptive(paper_system(fmu_dir, fmi_version=3), **kw)
    assert _same(ref, fmi3)
    assert cosimulate_adaptive(_mixed(fmu_dir), **kw).signals.shape == ref.signals.shape


def test_start_values_through_fmi3_equal_fmi2(fmu_dir):
    """Start values as text (as ``--set`` and system files give them), a Real and an Integer
    written as a decimal, become the same values in both versions (through fmi/types.py)."""

    def with_parameters(system):
        plant, ctrl = system.instances
        values = {**plant.parameters, "Ke": "20000", "defect_edge_shape": "1.0"}
        return dataclasses.replace(
            system, instances=[dataclasses.replace(plant, parameters=values), ctrl]
        )

    ref = cosimulate(with_parameters(paper_system(fmu_dir)), "0.001", stop_time=0.05)
    assert ref.error is None
    plain = cosimulate(paper_system(fmu_dir), "0.001", stop_time=0.05)
    assert not np.array_equal(ref.signals["plant.F_n"], plain.signals["plant.F_n"])  # Ke is set
    fmi3 = with_parameters(paper_system(fmu_dir, fmi_version=3))
    assert _same(ref, cosimulate(fmi3, "0.001", stop_time=0.05))


# ------------------------------------------------------------------ bad input
def _rewrite(src: Path, dest: Path, edit) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return dest


def test_a_foreign_instantiation_token_is_refused_in_one_line(fmu_dir, tmp_path):
    src = fmu_dir / "fmi3" / "RobotPlant.fmu"
    token = read_model_description(str(src)).instantiationToken
    bad = _rewrite(src, tmp_path / "RobotPlant.fmu", lambda x: x.replace(token, "{0-bad}"))
    system = paper_system(fmu_dir, fmi_version=3)
    system = dataclasses.replace(
        system, instances=[dataclasses.replace(system.instances[0], fmu=bad), system.instances[1]]
    )
    with pytest.raises(FmuFileError) as exc:
        cosimulate(system, "0.001", stop_time=0.01)
    text = str(exc.value)
    assert "\n" not in text and "instantiationToken {0-bad} does not match" in text


def test_fmi3_model_exchange_only_fmu_is_refused_in_one_line(fmu_dir, tmp_path):
    src = fmu_dir / "fmi3" / "RobotPlant.fmu"

    def me_only(xml: str) -> str:
        return xml.replace("<CoSimulation ", "<ModelExchange ").replace(
            ' canHandleVariableCommunicationStepSize="true"', ""
        )

    bad = _rewrite(src, tmp_path / "RobotPlant.fmu", me_only)
    system = paper_system(fmu_dir, fmi_version=3)
    system = dataclasses.replace(
        system, instances=[dataclasses.replace(system.instances[0], fmu=bad), system.instances[1]]
    )
    with pytest.raises(InputError) as exc:
        system.resolve()
    assert "\n" not in str(exc.value)
    assert "(FMI 3.0) is not a co-simulation FMU (model exchange only)" in str(exc.value)


def test_cli_refuses_a_model_exchange_fmu3_system_with_exit_2(fmu_dir, tmp_path):
    src = fmu_dir / "fmi3" / "RobotPlant.fmu"
    bad = _rewrite(
        src,
        tmp_path / "Me.fmu",
        lambda x: x.replace("<CoSimulation ", "<ModelExchange ").replace(
            ' canHandleVariableCommunicationStepSize="true"', ""
        ),
    )
    sysfile = tmp_path / "s.toml"
    sysfile.write_text(f'[[instances]]\nname = "plant"\nfmu = "{bad}"\n')
    r = subprocess.run(
        [sys.executable, "-m", "orchestration", "inspect", str(sysfile)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "model exchange only" in r.stderr


def test_the_cli_runs_the_fmi3_pair_and_never_rebuilds_it_as_fmi2(fmu_dir, tmp_path):
    """``run --fmu-dir fmus/fmi3`` rebuilt the FMI 3.0 FMUs there as FMI 2.0 (overwriting them),
    and the command line had no way to run the FMI 3.0 pair."""
    before = {p.name: p.read_bytes() for p in (fmu_dir / "fmi3").glob("*.fmu")}
    args = ["--stop-time", "0.002", "--no-figures"]
    r = robocosim("run", "--fmu-dir", str(fmu_dir / "fmi3"), *args, "--output", "o2", cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert r.stderr == (
        f"robocosim run: error: {fmu_dir / 'fmi3' / 'RobotPlant.fmu'} is an FMI 3.0 FMU, not rebuilt "
        f"as FMI 2.0; for the FMI 3.0 pair give --fmi-version 3 --fmu-dir {fmu_dir}\n"
    )
    r = robocosim(
        "run",
        "--fmu-dir",
        str(fmu_dir),
        "--fmi-version",
        "3",
        *args,
        "--output",
        "o3",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert {p.name: p.read_bytes() for p in (fmu_dir / "fmi3").glob("*.fmu")} == before
    meta = (tmp_path / "o3" / "metadata.json").read_text()
    assert str(fmu_dir / "fmi3" / "RobotPlant.fmu") in meta


def test_refused_parameter_is_logged_and_the_step_discarded(fmu_dir):
    """As in FMI 2.0: no exception into the host, an error logged, every step refused."""
    from fmpy.fmi3 import FMU3Slave

    path = fmu_dir / "fmi3" / "RobotPlant.fmu"
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(path))
    log = []
    try:
        fmu = FMU3Slave(
            guid=md.instantiationToken,
            unzipDirectory=unzip,
            modelIdentifier="RobotPlant",
            instanceName="p",
        )
        fmu.instantiate(logMessage=lambda env, status, cat, msg: log.append((status, msg)))
        fmu.setFloat64([vr["l2"]], [float("nan")])
        assert log and log[-1][0] == 3 and b"l2" in log[-1][1]
        fmu.enterInitializationMode(startTime=0.0, stopTime=1.0)
        fmu.exitInitializationMode()
        import ctypes

        flags = [ctypes.c_bool() for _ in range(3)] + [ctypes.c_double()]
        status = fmu._functions["fmi3DoStep"](
            fmu.component, 0.0, 0.001, True, *[ctypes.byref(f) for f in flags]
        )
        assert status == 2 and flags[1].value  # fmi3Discard, terminateSimulation
        assert b"refusing to step" in log[-1][1]
        fmu.terminate()
        fmu.freeInstance()
        fmu.freeLibrary()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


# ------------------------------------------------------------------ other hosts
def test_a_failed_fmi3_call_names_an_fmi3_status():
    assert str(FmuCallError("p", "fmi3DoStep", 0.5, 3, ["[Error] boom"])) == (
        "instance 'p': fmi3DoStep at t = 0.5 s returned fmi3Error: [Error] boom"
    )
    assert "returned fmi2Discard" in str(FmuCallError("p", "fmi2DoStep", None, 2, []))


def test_fmpy_simulate_fmu_runs_the_fmi3_fmus_twice_in_one_process(fmu_dir, tmp_path):
    code = (
        "import sys, fmpy\n"
        "for path in sys.argv[1:]:\n"
        "    rows = [fmpy.simulate_fmu(path, stop_time=0.02, step_size=1e-3, output_interval=1e-3)"
        " for _ in range(2)]\n"
        "    assert len(rows[0]) == 21 and (rows[0] == rows[1]).all(), path\n"
        "print('done')\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code]
        + [str(fmu_dir / "fmi3" / f"{n}.fmu") for n in ("RobotPlant", "CooperativeController")],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert r.returncode == 0 and r.stdout.strip() == "done", r.stderr[-2000:]


# ------------------------------------------------------------------ SSP, inspect, build options
def test_ssp_round_trip_of_an_fmi3_system_runs_bit_for_bit(fmu_dir, tmp_path):
    """FMPy's SSP reader takes FMI 3.0 components; robocosim exports, loads and runs them (FMPy's
    own simulate_ssp would instantiate them as FMI 2.0)."""
    from orchestration import export_ssp, load_ssp

    path = export_ssp(paper_system(fmu_dir, fmi_version=3), tmp_path / "p3.ssp")
    loaded = load_ssp(path)
    assert loaded.resolve().infos["plant"].fmi_version == "3.0"
    ref = cosimulate(paper_system(fmu_dir), "0.001", stop_time=0.1)
    assert _same(ref, cosimulate(loaded, "0.001", stop_time=0.1))


def test_inspect_names_the_fmi_version(fmu_dir):
    from orchestration.fmi.inspect import format_variables

    text3 = format_variables(fmu_dir / "fmi3" / "RobotPlant.fmu")
    assert text3.startswith("RobotPlant  (FMI 3.0 co-simulation")
    assert "\ntime " in text3 and " Float64 " in text3
    assert format_variables(fmu_dir / "RobotPlant.fmu").startswith("RobotPlant  (FMI 2.0")


def test_build_refuses_an_unknown_fmi_version(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "orchestration", "build", "--fmi-version", "4"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert r.returncode == 2 and "--fmi-version" in r.stderr
    assert not any(tmp_path.iterdir())


# ------------------------------------------------------------------ studies
def _study(system_file: Path, out: Path) -> list[dict]:
    r = robocosim(
        "study",
        "--system",
        str(system_file),
        "--steps",
        "1/1000,1/500",
        "--schemes",
        "gauss-seidel",
        "--extrapolation",
        "0",
        "--stop-time",
        "0.2",
        "--output",
        str(out),
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return list(csv.DictReader((out / "runs.csv").open()))


@pytest.mark.slow
def test_step_size_study_over_an_fmi3_system_file_equals_the_fmi2_one(fmu_dir, tmp_path):
    rows3 = _study(paper_toml(tmp_path / "p3.toml", fmu_dir, 3), tmp_path / "s3")
    assert [r["step_exact"] for r in rows3] == ["1/1000", "1/500"]
    assert all(r["status"] == "stable" for r in rows3), [r["reason"] for r in rows3]
    rows2 = _study(paper_toml(tmp_path / "p2.toml", fmu_dir, 2), tmp_path / "s2")
    # the finest step is the reference; 1/500 differs from it
    assert float(rows3[1]["ref_max_output_diff"]) > 0 and rows3[0]["ref_max_output_diff"] == "nan"
    assert "ref_max_diff.plant.F_n" in rows3[0] and "defect.plant.F_n -> controller.F_n" in rows3[0]
    values = [k for k in rows3[0] if k not in ("run_id", "wall_time_s", "real_time_factor")]
    assert [{k: r[k] for k in values} for r in rows3] == [{k: r[k] for k in values} for r in rows2]
