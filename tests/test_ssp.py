"""SSP 1.0 export and import; FMPy's own SSP simulator as an independent importer."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
from cli_helpers import robocosim
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd

from orchestration.cosim.master import cosimulate
from orchestration.errors import InputError
from orchestration.paper.wiring import paper_system
from orchestration.system.ssp import export_ssp, load_ssp


@pytest.fixture(scope="module")
def ssp_file(built_fmus, tmp_path_factory):
    system = paper_system(built_fmus["RobotPlant"].parent, overrides={"controller.w_delta": 5e3})
    return export_ssp(system, tmp_path_factory.mktemp("ssp") / "paper.ssp", "paper")


def test_export_is_valid_ssp_and_round_trips(ssp_file, built_fmus):
    ssd = read_ssd(str(ssp_file), validate=True)  # FMPy checks it against the schema
    assert [e.name for e in ssd.system.elements] == ["plant", "controller"]
    assert len(ssd.system.connections) == 13
    back = load_ssp(ssp_file)
    assert back.instance("controller").parameters == {"w_delta": 5000.0}
    resolved = back.resolve()
    assert ("plant", "F_n", "controller", "F_n") in resolved.connections
    names = set(zipfile.ZipFile(ssp_file).namelist())
    assert {
        "SystemStructure.ssd",
        "resources/plant_RobotPlant.fmu",
        "resources/controller_CooperativeController.fmu",
    } <= names


def test_fmpy_simulate_ssp_agrees_with_this_masters_jacobi_run(ssp_file):
    T, H = 0.05, 1e-3
    # FMPy's SSP simulator takes parameters through parameter_set, not the SSD's bindings
    pset = ParameterSet(parameters=[Parameter(name="controller.w_delta", type="Real", value=5e3)])
    theirs = simulate_ssp(str(ssp_file), stop_time=T, step_size=H, parameter_set=pset)
    # ... starts every connector at zero: no exchange of values in initialization
    ours = cosimulate(
        load_ssp(ssp_file), "0.001", "jacobi", stop_time=T, initial_exchange=False
    ).signals
    # ... and stamps each row with the start time of the step whose end values it holds
    assert len(theirs) == len(ours) - 1
    np.testing.assert_allclose(theirs["time"], ours["time"][:-1], atol=1e-15)
    for name in ("plant.F_n", "plant.x_D", "plant.z_D", "controller.u1", "controller.u2"):
        np.testing.assert_allclose(
            theirs[name], ours[name][1:], rtol=1e-9, atol=1e-12, err_msg=name
        )
    assert np.ptp(ours["plant.F_n"]) > 1.0


def test_multirate_system_cannot_be_exported(built_fmus, tmp_path):
    system = paper_system(built_fmus["RobotPlant"].parent)
    system.instance("controller").rate = 2
    with pytest.raises(InputError, match="rate factor 2: SSP 1.0 has no rate factors"):
        export_ssp(system, tmp_path / "x.ssp")


def test_cli_export_run_and_malformed_ssp(built_fmus, tmp_path):
    ssp = tmp_path / "p.ssp"
    r = robocosim(
        "export-ssp",
        str(ssp),
        "--fmu-dir",
        str(built_fmus["RobotPlant"].parent),
        "--set",
        "controller.w_delta=0",
    )
    assert r.returncode == 0, r.stderr
    r = robocosim(
        "run",
        "--system",
        str(ssp),
        "--stop-time",
        "0.02",
        "--record",
        "plant.F_n",
        "--output",
        str(tmp_path / "o"),
    )
    assert r.returncode == 0, r.stderr
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("SystemStructure.ssd", "<not-ssd/>")
    r = robocosim("run", "--system", str(bad), "--output", str(tmp_path / "o2"))
    assert r.returncode == 2 and "is malformed" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
