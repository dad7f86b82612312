"""The robocosim command line: monolithic run, outputs, error messages."""

from __future__ import annotations

import json
import subprocess
import sys
from contextlib import nullcontext

import pytest
from cli_helpers import robocosim

from orchestration.output.tables import read_results


@pytest.mark.slow
def test_monolithic_run_writes_csv_metadata_and_figures(tmp_path):
    out = tmp_path / "res"
    r = robocosim(
        "reference",
        "--stop-time",
        "3",
        "--output",
        str(out),
        "--set",
        "controller.w_delta=0",
        "--set",
        "plant.mu=0.2",
    )
    assert r.returncode == 0, r.stderr
    data = read_results(out / "results.csv")
    names = data.dtype.names
    assert names[0] == "time"
    for col in (
        "plant.x_D",
        "plant.y_D",
        "plant.z_D",
        "plant.F_n",
        "controller.F_d",
        "controller.delta",
        "controller.u1",
    ):
        assert col in names
    assert len(data) == 3001 and data["time"][-1] == 3.0  # 1 ms rows, as run's
    assert abs(data["plant.F_n"][-1] - 10.0) < 0.5
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["parameters"]["controller"]["w_delta"] == 0.0
    assert meta["parameters"]["plant"]["mu"] == 0.2
    figures = {p.stem for p in (out / "figures").glob("*.png")}
    assert len(figures) == 10 and "weights_individual" in figures  # 9 + Fig. 12 (the reference)
    assert "outputs in " in r.stdout and "results.csv" in r.stdout


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--set", "plant.Ke=-1"], "'Ke' = -1.0"),
        (["--set", "plant.m2=0"], "'m2' = 0.0"),
        (["--set", "controller.K_Dn=nan"], "'K_Dn' = nan"),
        (["--set", "controller.nope=1"], "unknown controller parameter 'nope'"),
        (["--set", "w_delta=1"], "instance.variable"),
        (["--set", "controller.path_cx=0.7"], "start pose out of reach"),
        (["--preset", "fast"], "unknown preset 'fast'"),
        (["--stop-time", "-1"], "stop time"),
    ],
)
def test_bad_input_is_one_line_without_traceback(tmp_path, args, needle):
    r = robocosim("reference", "--output", str(tmp_path / "x"), *args)
    assert r.returncode == 2
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


@pytest.mark.fmus
@pytest.mark.slow
def test_build_and_inspect(tmp_path):
    out = tmp_path / "fmus"
    r = robocosim("build", "--fmu-dir", str(out))
    assert r.returncode == 0, r.stderr
    for f in (
        "RobotPlant.fmu",
        "CooperativeController.fmu",
        "README.md",
        "RobotPlant_input.csv",
        "CooperativeController_input.csv",
    ):
        assert (out / f).is_file(), f
    r = robocosim("inspect", str(out / "RobotPlant.fmu"), str(out / "CooperativeController.fmu"))
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert any(line.split()[:3] == ["Ke", "parameter", "N/m"] for line in lines)
    assert any(line.split()[:3] == ["F_n", "output", "N"] for line in lines)
    assert any(line.split()[:3] == ["u1", "output", "N.m"] for line in lines)
    assert sum(line.startswith(("RobotPlant ", "CooperativeController ")) for line in lines) == 2


@pytest.mark.parametrize("content", [None, b"not a zip file"])
def test_inspect_missing_or_corrupt_fmu_is_one_line(tmp_path, content):
    path = tmp_path / "Broken.fmu"
    if content is not None:
        path.write_bytes(content)
    r = robocosim("inspect", str(path))
    assert r.returncode == 2
    assert "Broken.fmu" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.fmus
def test_run_rebuilds_missing_or_stale_fmus(tmp_path):
    from orchestration.paper.fmus import build_fmus, stale_fmus

    d = tmp_path / "fmus"
    assert stale_fmus(d) == ["RobotPlant", "CooperativeController"]
    build_fmus(d, ["RobotPlant"])
    assert stale_fmus(d) == ["CooperativeController"]
    (d / "RobotPlant.fmu").write_bytes(b"corrupt")
    r = robocosim(
        "run",
        "--fmu-dir",
        str(d),
        "--stop-time",
        "0.01",
        "--record",
        "plant.F_n",
        "--output",
        str(tmp_path / "o"),
    )
    assert r.returncode == 0, r.stderr
    assert "building RobotPlant, CooperativeController" in r.stdout
    assert stale_fmus(d) == []


_IMPORTS_AFTER_RUN = """
import sys
from orchestration.cli.main import main
status = main(sys.argv[1:])
print(status, ' '.join(m for m in ('scipy', 'matplotlib', 'tqdm') if m in sys.modules))
"""


@pytest.mark.parametrize(
    "extra,imported,figures",
    [
        (["--no-figures"], "", False),
        (["--record", "plant.F_n"], "", False),  # not the paper's columns: no figures to draw
        # the figures, and only they, need matplotlib: on Linux only the painter processes
        # import it, forked before the run
        ([], "" if sys.platform.startswith("linux") else "matplotlib", True),
    ],
)
def test_cosimulation_imports_neither_scipy_nor_matplotlib_it_does_not_use(
    tmp_path, built_fmus, extra, imported, figures
):
    import subprocess
    import sys

    fmu_dir = next(iter(built_fmus.values())).parent
    r = subprocess.run(
        [
            sys.executable,
            "-c",
            _IMPORTS_AFTER_RUN,
            "run",
            "--stop-time",
            "0.002",
            "--fmu-dir",
            str(fmu_dir),
            "--output",
            str(tmp_path / "res"),
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    status, _, modules = r.stdout.strip().splitlines()[-1].partition(" ")
    assert status == "0" and modules == imported
    assert (tmp_path / "res" / "figures").is_dir() == figures


# ---------------------------------------------------------------------- one subcommand per mode
@pytest.mark.parametrize(
    "argv,needle",
    [
        # the flags of another mode used to be ignored: exit 0 with a monolithic run
        (
            ["reference", "--decimation", "5", "--min-step", "1", "--method", "Radau"],
            "'robocosim reference' takes no --decimation, --min-step (flags of: run, adaptive)",
        ),
        (["reference", "--scheme", "jacobi"], "takes no --scheme (flags of: run, adaptive, study)"),
        (["reference", "--fmu-dir", "f"], "takes no --fmu-dir (flags of: run, adaptive, "),
        (["run", "--rtol", "1e-3"], "'robocosim run' takes no --rtol (flags of: adaptive, ref"),
        (["run", "--output-interval=0.1"], "takes no --output-interval (flags of: reference)"),
        (["adaptive", "--decimation", "2"], "takes no --decimation (flags of: run)"),
        (["adaptive", "--step", "-1"], "'robocosim adaptive' takes no --step (flags of: run)"),
        (["adaptive", "--rate", "plant=2"], "takes no --rate (flags of: run)"),
        (["study", "--record", "plant.*"], "takes no --record (flags of: run, adaptive)"),
        (["inspect", "x.fmu", "--nope"], "'robocosim inspect' takes no --nope"),
        (["run", "stray"], "'robocosim run' takes no arguments stray"),
        (["run", "--scheme", "euler"], "robocosim run: error: argument --scheme: invalid choice"),
        (["adaptive", "--rtol", "x"], "argument --rtol: invalid float value: 'x'"),
        (["run", "--monolithic"], "'robocosim run' takes no --monolithic"),
        (["run", "--adaptive"], "'robocosim run' takes no --adaptive"),
    ],
)
def test_a_flag_of_another_subcommand_is_refused_in_one_line(tmp_path, capsys, argv, needle):
    from orchestration.cli.main import main

    with pytest.raises(SystemExit) if "invalid" in needle else nullcontext() as ended:
        status = main([*argv, "--output", str(tmp_path / "o")] if argv[0] != "inspect" else argv)
    if ended is not None:
        status = ended.value.code
    err = capsys.readouterr().err
    assert status == 2
    assert needle in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()


def test_every_subcommand_has_its_help():
    from orchestration.cli.main import build_parser

    parser = build_parser()
    assert sorted(parser.subcommands) == sorted(
        ["run", "adaptive", "reference", "build", "inspect", "export-ssp", "study"]
    )
    for name, sub in parser.subcommands.items():
        text = sub.format_help()
        assert text.startswith(f"usage: robocosim {name}"), name


@pytest.mark.parametrize("mode", ["run", "adaptive"])
@pytest.mark.parametrize("progress", [None, "--progress", "--no-progress"])
@pytest.mark.slow
def test_progress_bar_on_stderr_only_on_a_terminal_or_when_asked(
    built_fmus, tmp_path, mode, progress
):
    fmu_dir = next(iter(built_fmus.values())).parent
    extra = [progress] if progress else []
    r = robocosim(
        mode,
        "--stop-time",
        "0.05",
        "--fmu-dir",
        str(fmu_dir),
        "--record",
        "plant.F_n",
        "--output",
        str(tmp_path / "o"),
        *extra,
    )
    assert r.returncode == 0, r.stderr
    drawn = "100%|" in r.stderr
    assert drawn == (progress == "--progress"), r.stderr  # not a terminal: only when asked
    assert "100%" not in r.stdout and (tmp_path / "o" / "results.csv").is_file()


# ---------------------------------------------------------------------- inspect into a closed pipe
def test_inspect_into_a_closed_pipe_is_quiet(built_fmus):
    fmu = str(built_fmus["RobotPlant"])
    # far more than a pipe buffer, so the writer meets the closed pipe
    cmd = [sys.executable, "-m", "orchestration", "inspect"] + [fmu] * 60
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read().decode()
    code = proc.wait(timeout=120)
    assert first.startswith(b"RobotPlant")
    assert err == "" and code == 141
