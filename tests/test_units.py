"""Units in the results: every result format (CSV header, metadata, npz, pandas) carries the FMUs'
declared units, an old CSV without units still reads, the reference declares the FMUs' units."""

from __future__ import annotations

import pytest

from orchestration.cli.main import main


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
