"""What a new user meets first: the help, the error lines, units in the results, the figures'
text, the study report's names and the documented examples."""

from __future__ import annotations

import pytest

from orchestration.cli.main import build_parser, main


def test_help_is_a_description_with_version_and_commands(capsys):
    parser = build_parser()
    text = parser.format_help()
    assert "``" not in text and "robocosim COMMAND --help" in text
    for name, sub in parser.subcommands.items():
        assert sub.description, name  # every command says what it does above its flags
        assert sub.description in " ".join(sub.format_help().split())
    with pytest.raises(SystemExit) as ended:
        main(["--version"])
    assert ended.value.code == 0
    from orchestration import __version__

    assert capsys.readouterr().out.strip() == f"robocosim {__version__}"


def test_a_bare_robocosim_prints_usage_and_commands_status_2(capsys):
    assert main([]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: robocosim")
    for name in ("run", "adaptive", "reference", "build", "inspect", "export-ssp", "study"):
        assert f"    {name}" in err


def test_flags_state_their_defaults_and_units():
    subs = build_parser().subcommands
    helps = {
        (name, s): a.help
        for name, p in subs.items()
        for a in p._actions
        for s in a.option_strings + ([a.dest] if not a.option_strings else [])
    }
    assert "(default: default)" in helps["run", "--preset"]
    assert "s," in helps["run", "--timeout"] and "default: no limit" in helps["run", "--timeout"]
    assert "default 1" in helps["run", "--rate"]
    assert helps["inspect", "files"]  # the positional says what it takes
    assert ("build", "--fmu-dir") in helps  # like run, adaptive and study
    assert "--output-dir" not in subs["build"].format_help()  # the old name: hidden


def test_build_keeps_its_old_flag_name():
    args = build_parser().parse_args(["build", "--output-dir", "x"])
    assert args.fmu_dir == "x"


@pytest.mark.parametrize(
    "argv, prefix",
    [
        (["run", "--stop-time", "-1"], "robocosim run: error: --stop-time"),  # raised by us
        (["run", "--scheme", "euler"], "robocosim run: error: argument --scheme"),  # argparse
        (["reference", "--output-interval", "0"], "robocosim reference: error: --output-int"),
        (["nope"], "robocosim: error: argument COMMAND: invalid choice"),
    ],
)
def test_one_error_prefix_the_command_s(tmp_path, capsys, argv, prefix):
    try:
        status = main([*argv, "--output", str(tmp_path / "o")])
    except SystemExit as ended:
        status = ended.code
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and err[0].startswith(prefix), err


def test_a_step_that_does_not_fit_is_one_line_before_the_announcement(built_fmus, tmp_path, capsys):
    fmu_dir = next(iter(built_fmus.values())).parent
    argv = ["run", "--step", "0.0003", "--stop-time", "0.01", "--fmu-dir", str(fmu_dir)]
    assert main([*argv, "--output", str(tmp_path / "o")]) == 2
    out, err = capsys.readouterr()
    assert "co-simulation:" not in out, out
    assert len(err.strip().splitlines()) == 1 and "does not fit the interval" in err, err
    assert not (tmp_path / "o").exists()


def _run(fmu_dir, out, *extra) -> None:
    argv = ["run", "--stop-time", "0.02", "--fmu-dir", str(fmu_dir), "--output", str(out)]
    assert main([*argv, "--no-figures", *extra]) == 0


@pytest.mark.parametrize("fmt", ["csv", "npz"])
def test_every_result_format_carries_the_fmus_units(built_fmus, tmp_path, capsys, fmt):
    import json

    from orchestration.cosim.master import cosimulate
    from orchestration.fmi.inspect import declared_units
    from orchestration.output.tables import read_results
    from orchestration.paper.wiring import paper_system

    fmu_dir = next(iter(built_fmus.values())).parent
    out = tmp_path / "o"
    _run(fmu_dir, out, "--format", fmt)
    plant = declared_units(built_fmus["RobotPlant"])
    units = json.loads((out / "metadata.json").read_text())["units"]
    assert units["time"] == "s" and units["plant.F_n"] == plant["F_n"] == "N"
    back = read_results(out / f"results.{fmt}")  # the file itself, not only its folder
    assert back.dtype.names[:2] == ("time", "plant.x_D")
    if fmt == "csv":
        head = (out / "results.csv").read_text().splitlines()[0].split(",")
        assert head[0] == "time [s]" and "plant.F_n [N]" in head
        assert "controller.u1 [N.m]" in head
    frame = cosimulate(paper_system(fmu_dir), "0.001", stop_time=0.005).to_pandas()
    assert frame.attrs["units"]["plant.q1"] == "rad" and frame.attrs["units"]["time"] == "s"


def test_an_old_results_csv_without_units_still_reads(tmp_path):
    from orchestration.output.tables import read_results

    (tmp_path / "results.csv").write_text("time,a.x\n0.0,1.5\n0.1,2.5\n")
    back = read_results(tmp_path)
    assert back.dtype.names == ("time", "a.x") and back["a.x"].tolist() == [1.5, 2.5]
    assert read_results(tmp_path / "results.csv")["time"].tolist() == [0.0, 0.1]


def test_the_reference_declares_the_fmus_units(built_fmus):
    from orchestration.fmi.inspect import declared_units
    from orchestration.paper.monolithic import result_units

    units = result_units()
    for col, unit in declared_units(built_fmus["CooperativeController"]).items():
        if f"controller.{col}" in units:
            assert units[f"controller.{col}"] == unit, col
    assert units["plant.F_n"] == declared_units(built_fmus["RobotPlant"])["F_n"]


def test_a_run_without_the_figures_signals_says_why_in_one_line(built_fmus, tmp_path, capsys):
    fmu_dir = next(iter(built_fmus.values())).parent
    argv = ["run", "--stop-time", "0.01", "--fmu-dir", str(fmu_dir), "--record", "plant.*"]
    assert main([*argv, "--output", str(tmp_path / "o")]) == 0
    notes = [ln for ln in capsys.readouterr().out.splitlines() if "no figures" in ln]
    assert notes == [
        "note: no figures: they plot signals not recorded: controller.x_d, controller.y_d, "
        "controller.F_d, controller.e_F, ... (27 in all)"
    ]
    assert not (tmp_path / "o" / "figures").exists()
