"""The paper system through the FMUs: convergence to the monolithic reference, cooperative
behaviour, and the CLI's handling of bad input."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from cli_helpers import robocosim

from orchestration.cosim.master import cosimulate
from orchestration.cosim.plan import Scheme
from orchestration.output.tables import read_results
from orchestration.paper.metrics import scenario_metrics
from orchestration.paper.monolithic import run_monolithic
from orchestration.paper.scenario import Scenario
from orchestration.paper.wiring import paper_system


@pytest.fixture(scope="module")
def fmu_dir(built_fmus):
    return built_fmus["RobotPlant"].parent


def test_converges_to_the_monolithic_reference_as_H_shrinks(fmu_dir):
    T = 3.0
    mono = run_monolithic(Scenario.paper(stop_time=T), output_interval=0.002).signals
    errs = []
    for H in ("0.002", "0.001", "0.0005"):
        r = cosimulate(
            paper_system(fmu_dir),
            H,
            Scheme.GAUSS_SEIDEL,
            stop_time=T,
            record=["plant.F_n", "plant.x_D"],
        )
        s = r.signals
        k = int(round(0.002 / float(H)))  # rows at the monolithic's times
        errs.append(np.max(np.abs(s["plant.F_n"][::k] - mono["plant.F_n"])))
    assert errs[0] > errs[1] > errs[2], errs
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 0.7), (errs, orders)  # first order: a sampled controller
    assert errs[2] < 0.1  # N


@pytest.mark.slow
def test_cooperative_behaviour_through_the_fmus(fmu_dir):
    T = 46.0  # through the defect
    r = cosimulate(paper_system(fmu_dir), "0.001", Scheme.GAUSS_SEIDEL, stop_time=T)
    m = scenario_metrics(r.signals)
    Ke, h, w = 1e4, 1e-3, 1e4
    assert m["max_abs_force_error_off_defect"] < 0.3
    assert m["mean_force_in_defect"] == pytest.approx(10.0 - Ke * h * w / (Ke + w), abs=0.25)
    assert m["mean_delta_in_defect"] == pytest.approx(Ke * h / (Ke + w), abs=3e-5)
    assert m["max_tangential_error"] < 1e-3
    assert m["max_W_tau_norm"] < 30 and m["max_W_n_norm"] < 30
    assert r.metadata["do_step_calls"] == {"plant": 46000, "controller": 46000}


def test_jacobi_also_runs_the_paper_system_but_differs(fmu_dir):
    gs = cosimulate(
        paper_system(fmu_dir), "0.001", "gauss-seidel", stop_time=0.5, record=["plant.F_n"]
    ).signals
    ja = cosimulate(
        paper_system(fmu_dir), "0.001", "jacobi", stop_time=0.5, record=["plant.F_n"]
    ).signals
    d = np.max(np.abs(gs["plant.F_n"] - ja["plant.F_n"]))
    assert 1e-4 < d < 1.0


def test_cli_run_writes_csv_and_metadata(fmu_dir, tmp_path):
    out = tmp_path / "run"
    r = robocosim(
        "run",
        "--fmu-dir",
        str(fmu_dir),
        "--stop-time",
        "0.5",
        "--step",
        "1/400",
        "--scheme",
        "jacobi",
        "--record",
        "plant.*",
        "--record",
        "controller.u?",
        "--set",
        "controller.w_delta=0",
        "--output",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    assert "warning" not in r.stderr, r.stderr  # e.g. a file left open inside an FMU
    data = read_results(out / "results.csv")
    assert data.dtype.names[0] == "time" and len(data) == 201
    assert "controller.u1" in data.dtype.names and "controller.F_d" not in data.dtype.names
    assert data["time"][-1] == 0.5
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["step"] == "1/400" and meta["scheme"] == "jacobi"
    assert meta["do_step_calls"] == {"plant": 200, "controller": 200}
    assert meta["system"]["instances"][1]["parameters"]["w_delta"] == 0.0
    assert set(meta["guids"]) == {"plant", "controller"} and meta["versions"]["fmpy"]


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--step", "0"], "communication step '0' must be > 0"),
        (["--step", "nan"], "not a number"),
        (["--step", "0.0007"], "does not fit"),
        (["--set", "controller.nope=1"], "unknown variable 'controller.nope'"),
        (["--set", "plant.Ke=-5"], "'Ke' = -5.0"),
        (["--rate", "plant=0"], "--rate 'plant=0'"),
        (["--rate", "robot=2"], "unknown instance 'robot'"),
    ],
)
def test_cli_bad_input_is_one_line(fmu_dir, tmp_path, args, needle):
    r = robocosim(
        "run",
        "--fmu-dir",
        str(fmu_dir),
        "--stop-time",
        "0.1",
        "--output",
        str(tmp_path / "x"),
        *args,
    )
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_cli_missing_corrupt_fmu_and_unconnected_input(fmu_dir, tmp_path):
    corrupt = tmp_path / "corrupt.fmu"
    corrupt.write_bytes(b"PK not really")
    missing = tmp_path / "missing.fmu"
    for fmu, needle in ((missing, "does not exist"), (corrupt, "is not a readable FMU")):
        sysfile = tmp_path / "s.toml"
        sysfile.write_text(f'[[instances]]\nname = "plant"\nfmu = "{fmu}"\n')
        r = robocosim("run", "--system", str(sysfile), "--output", str(tmp_path / "y"))
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    sysfile = tmp_path / "u.json"
    sysfile.write_text(
        json.dumps({"instances": [{"name": "plant", "fmu": str(fmu_dir / "RobotPlant.fmu")}]})
    )
    # the plant alone: its unconnected inputs keep their start values, with a note naming them
    r = robocosim(
        "run",
        "--system",
        str(sysfile),
        "--stop-time",
        "0.01",
        "--no-figures",
        "--output",
        str(tmp_path / "z"),
    )
    assert r.returncode == 0, r.stderr
    assert (
        "note: unconnected inputs at their start values: plant.u1, plant.u2, plant.u3" in r.stdout
    )
    meta = json.loads((tmp_path / "z" / "metadata.json").read_text())
    assert meta["inputs_at_start_value"] == ["plant.u1", "plant.u2", "plant.u3"]
    sysfile.write_text("{ not json")
    r = robocosim("run", "--system", str(sysfile), "--output", str(tmp_path / "z"))
    assert r.returncode == 2 and "is malformed" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_cli_system_file_runs_and_inspects(fmu_dir, tmp_path):
    sysfile = tmp_path / "paper.toml"
    lines = [
        "stop_time = 0.2",
        "",
        "[[instances]]",
        'name = "plant"',
        f'fmu = "{fmu_dir / "RobotPlant.fmu"}"',
        "",
        "[[instances]]",
        'name = "controller"',
        f'fmu = "{fmu_dir / "CooperativeController.fmu"}"',
        "rate = 2",
        "",
    ]
    from orchestration.paper.connections import CONNECTIONS

    for source, target in CONNECTIONS:
        lines += ["[[connections]]", f'from = "{source}"', f'to = "{target}"', ""]
    sysfile.write_text("\n".join(lines))
    r = robocosim("run", "--system", str(sysfile), "--output", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    meta = json.loads((tmp_path / "o" / "metadata.json").read_text())
    assert meta["do_step_calls"] == {"plant": 200, "controller": 100}
    r = robocosim("inspect", str(sysfile))
    assert r.returncode == 0, r.stderr
    assert "connection plant.F_n -> controller.F_n" in r.stdout
    assert "instance controller" in r.stdout and "(rate 2, direct feedthrough)" in r.stdout
    assert "instance plant" in r.stdout and "no direct feedthrough" in r.stdout


def test_master_gauss_seidel_is_bit_identical_to_the_in_process_loop(fmu_dir):
    from orchestration.paper.sampled import run_sampled

    r = cosimulate(paper_system(fmu_dir), "0.001", "gauss-seidel", stop_time=0.5)
    ref = run_sampled(Scenario.paper(), 0.001, stop_time=0.5)
    assert r.signals.dtype.names == ref.dtype.names
    for name in ref.dtype.names:
        assert np.array_equal(r.signals[name], ref[name]), name


def test_paper_system_with_linear_extrapolation_of_the_moments(fmu_dir, tmp_path):
    r = robocosim(
        "run",
        "--fmu-dir",
        str(fmu_dir),
        "--stop-time",
        "0.3",
        "--extrapolation",
        "1",
        "--record",
        "plant.F_n",
        "--output",
        str(tmp_path / "e"),
    )
    assert r.returncode == 0, r.stderr
    assert "extrapolated (order 1) in a loop with direct feedthrough" in r.stderr
    meta = json.loads((tmp_path / "e" / "metadata.json").read_text())
    assert meta["extrapolation"]["plant.u1"] == 1 and meta["extrapolation"]["controller.F_n"] == 0
    hold = cosimulate(paper_system(fmu_dir), "0.001", stop_time=0.3, record=["plant.F_n"]).signals
    data = read_results(tmp_path / "e" / "results.csv")
    d = np.max(np.abs(data["plant.F_n"] - hold["plant.F_n"]))
    assert 1e-6 < d < 0.5  # the moments now ramp inside each step


# ---------------------------------------------------------------------- paper_system from another folder, the printed metrics
def test_paper_system_from_another_folder_says_how_to_build(tmp_path, monkeypatch):
    from orchestration import cosimulate
    from orchestration.errors import InputError
    from orchestration.paper.wiring import paper_system

    monkeypatch.chdir(tmp_path)
    system = paper_system("fmus")  # a description: nothing read yet (studies use this)
    with pytest.raises(InputError) as info:
        cosimulate(system, "1/1000", stop_time=0.01)
    msg = str(info.value)
    assert "FMU file 'fmus/RobotPlant.fmu' does not exist" in msg
    assert f"seen from {tmp_path}" in msg
    assert "paper_system('fmus', build=True)" in msg and "robocosim build --fmu-dir fmus" in msg
    assert "\n" not in msg


def test_paper_system_builds_what_is_missing(tmp_path, monkeypatch, built_fmus):
    from orchestration.paper.wiring import paper_system

    monkeypatch.chdir(tmp_path)
    (tmp_path / "fmus").mkdir()
    shutil.copy(built_fmus["RobotPlant"], tmp_path / "fmus")
    system = paper_system("fmus", build=True)
    assert (tmp_path / "fmus" / "CooperativeController.fmu").is_file()
    assert [i.name for i in system.instances] == ["plant", "controller"]
    system.resolve()  # both FMUs readable


def test_printed_metrics_name_their_window_and_units():
    from orchestration.paper.metrics import format_metrics

    text = format_metrics(
        {
            "max_abs_force_error": 9.74,
            "mean_delta_in_defect": 5.01e-4,
            "max_tangential_error": 8.4e-4,
            "defect_time_s": 12.39,
        }
    )
    lines = {ln.split()[0]: ln for ln in text.splitlines()}
    assert (
        "t >= 3 s" in lines["max_abs_force_error"] and "transient" in lines["max_abs_force_error"]
    )
    assert lines["mean_delta_in_defect"].split()[1:3] == ["0.501", "mm"]
    assert lines["max_tangential_error"].split()[1:3] == ["0.84", "mm"]
    assert "shorter than the tool's whole passage" in lines["defect_time_s"]
