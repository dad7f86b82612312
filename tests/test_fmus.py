"""The two FMUs: model descriptions, standalone runs, bit-identity, state, refused input."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from fmpy_helpers import Opened, closed_loop

from controller_src import ControllerParameters
from controller_src.law import INPUT_PORTS as C_IN
from controller_src.law import OUTPUT_PORTS as C_OUT
from orchestration.paper.fmu_docs import fmus_readme, write_examples
from orchestration.paper.fmus import build_fmus
from orchestration.paper.sampled import run_sampled
from orchestration.paper.scenario import Scenario
from plant_src import PlantParameters
from plant_src.model import INPUT_PORTS as P_IN
from plant_src.model import OUTPUT_PORTS as P_OUT

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def plant(built_fmus):
    o = Opened(built_fmus["RobotPlant"], "plant")
    yield o
    o.close()


@pytest.fixture
def controller(built_fmus):
    o = Opened(built_fmus["CooperativeController"], "controller")
    yield o
    o.close()


@pytest.mark.parametrize("name", ["RobotPlant", "CooperativeController"])
def test_fmpy_validate_finds_no_problem(built_fmus, name):
    assert validate_fmu(str(built_fmus[name])) == []


@pytest.mark.parametrize(
    "name,params,inputs,outputs,feedthrough",
    [
        ("RobotPlant", PlantParameters, P_IN, P_OUT, False),
        ("CooperativeController", ControllerParameters, C_IN, C_OUT, True),
    ],
)
def test_model_description_declares_everything(
    built_fmus, name, params, inputs, outputs, feedthrough
):
    md = read_model_description(str(built_fmus[name]))
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert (
        md.defaultExperiment.startTime,
        md.defaultExperiment.stopTime,
        md.defaultExperiment.stepSize,
    ) == ("0.0", "80.0", "0.001")
    by = {v.name: v for v in md.modelVariables}
    for spec in params.SPECS:  # every model parameter, with unit, description and start
        v = by[spec.name]
        assert v.causality == "parameter" and v.variability == "fixed"
        assert float(v.start) == spec.default and v.description.startswith(spec.description)
        assert (v.unit or "1") == spec.unit
    assert [v.name for v in md.modelVariables if v.causality == "input"] == [p.name for p in inputs]
    assert [v.name for v in md.modelVariables if v.causality == "output"] == [
        p.name for p in outputs
    ]
    for p in inputs + outputs:
        assert (by[p.name].unit or "1") == p.unit
    ins = [by[p.name] for p in inputs]
    for o in md.outputs:
        assert o.dependencies == (ins if feedthrough else [])
    assert {u.name for u in md.unitDefinitions} >= {"m", "N", "N.m"} - (
        {"N.m"} if feedthrough else set()
    )


def test_build_is_reproducible(built_fmus, tmp_path):
    again = build_fmus(tmp_path)
    for name, path in built_fmus.items():
        assert again[name].read_bytes() == path.read_bytes(), name
    guids = {read_model_description(str(p)).guid for p in again.values()}
    assert len(guids) == 2


def test_fmus_readme_is_generated_from_the_fmus(built_fmus):
    committed = (ROOT / "fmus" / "README.md").read_text()
    assert committed == fmus_readme(Path(built_fmus["RobotPlant"]).parent), (
        "fmus/README.md is stale: run 'robocosim build' and commit it"
    )
    for p in P_IN + P_OUT + C_IN + C_OUT:
        assert f"| `{p.name}` |" in committed


def test_each_fmu_runs_alone_in_simulate_fmu(built_fmus, tmp_path):
    inputs = write_examples(tmp_path, stop_time=1.0)
    ref = run_sampled(Scenario.paper(), 1e-3, stop_time=1.0)
    u = np.genfromtxt(inputs[0], delimiter=",", names=True)
    res = simulate_fmu(
        str(built_fmus["RobotPlant"]), input=u, stop_time=1.0, step_size=1e-3, output_interval=1e-3
    )
    # open loop under the recorded moments (FMPy interpolates them linearly): close to closed loop
    assert abs(res["F_n"][-1] - ref["plant.F_n"][-1]) < 0.5
    assert np.max(np.abs(res["x_D"] - ref["plant.x_D"])) < 1e-3
    m = np.genfromtxt(inputs[1], delimiter=",", names=True)
    res = simulate_fmu(
        str(built_fmus["CooperativeController"]),
        input=m,
        stop_time=1.0,
        step_size=1e-3,
        output_interval=1e-3,
    )
    # simulate_fmu sets the inputs of time t before each step, so the controller sees the
    # measurements one sample later than in the Gauss-Seidel loop: compare after the first transient
    late = res["time"] >= 0.2
    assert np.max(np.abs(res["u2"] - ref["controller.u2"])[late]) < 0.05
    assert res["F_d"][-1] == pytest.approx(ref["controller.F_d"][-1])


def test_closed_loop_through_fmpy_is_bit_identical_to_the_classes(plant, controller):
    rows = closed_loop(plant, controller, 0.5, Fraction(1, 1000))
    ref = run_sampled(Scenario.paper(), Fraction(1, 1000), stop_time=0.5)
    expected = np.column_stack([ref[n] for n in ref.dtype.names])
    assert rows.shape == expected.shape
    assert np.array_equal(rows, expected)
    assert np.ptp(rows[:, ref.dtype.names.index("plant.F_n")]) > 1.0  # something happened


def _run_steps(o: Opened, t0: float, n: int, h: float = 1e-3):
    out = []
    for k in range(n):
        o.fmu.doStep(t0 + k * h, h)
        out.append(o.get(o.outputs))
    return np.array(out)


@pytest.mark.parametrize("which", ["plant", "controller"])
def test_state_get_set_and_serialization_cover_all_state(built_fmus, which):
    name = "RobotPlant" if which == "plant" else "CooperativeController"
    a = Opened(built_fmus[name], "a")
    b = Opened(built_fmus[name], "b")
    inputs = {
        "plant": [0.05, 4.8, 0.9],
        "controller": [0.06, 0.03, -0.8, 0.01, -0.02, 0.03, -0.3, 0.2, 9.0, 1.0],
    }[which]
    for o in (a, b):
        o.fmu.setupExperiment(startTime=0.0)
        o.fmu.enterInitializationMode()
        o.fmu.exitInitializationMode()
    names = a.inputs[: len(inputs)]  # the plant's u1..u3, the controller's measurements
    a.set(names, inputs)
    _run_steps(a, 0.0, 30)
    state = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(state)
    first = _run_steps(a, 0.03, 20)
    # change inputs and advance further, then roll back
    a.set(names, [2 * v for v in inputs])
    _run_steps(a, 0.05, 5)
    a.fmu.setFMUstate(state)
    assert np.array_equal(_run_steps(a, 0.03, 20), first)
    # a fresh instance restored from the serialized state continues identically
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    assert np.array_equal(_run_steps(b, 0.03, 20), first)
    a.fmu.freeFMUstate(state)
    for o in (a, b):
        o.close()


def _step_refused(o: Opened, t: float, h: float, *needles: str):
    """doStep must give fmi2Discard, and the log must hold every needle."""
    with pytest.raises(FMICallException) as exc:
        o.fmu.doStep(t, h)
    assert exc.value.status == 2  # fmi2Discard
    text = o.log_text()
    for n in needles:
        assert n in text, (n, text)
    assert any(status == 3 for status, _ in o.messages)  # logged with fmi2Error


def _initialized(o: Opened, **params):
    o.fmu.setupExperiment(startTime=0.0)
    o.fmu.enterInitializationMode()
    for k, v in params.items():
        o.set([k], [v])
    o.fmu.exitInitializationMode()


@pytest.mark.parametrize(
    "name,value,needle",
    [
        ("Ke", -1.0, "'Ke' = -1.0"),
        ("max_internal_step", 0.0, "'max_internal_step' = 0.0"),
        ("m2", float("nan"), "'m2' = nan"),
    ],
)
def test_invalid_plant_parameter_is_logged_and_stepping_refused(plant, name, value, needle):
    _initialized(plant, **{name: value})
    assert needle in plant.log_text()  # logged at fmi2SetReal
    assert plant.get([name]) == [PlantParameters.spec(name).default]  # not taken
    _step_refused(plant, 0.0, 1e-3, "refusing to step at t = 0.0 s", needle)
    _step_refused(plant, 0.0, 1e-3, needle)  # and it stays refused


def test_invalid_controller_parameter_is_logged_and_stepping_refused(controller):
    _initialized(controller, K_Dn=float("nan"))
    _step_refused(controller, 0.0, 1e-3, "'K_Dn' = nan")


def test_inconsistent_parameters_are_refused(plant):
    _initialized(plant, lc2=0.3)  # valid alone, but longer than l2 = 0.221 m
    assert np.isnan(plant.get(["x_D"])[0])
    _step_refused(plant, 0.0, 1e-3, "'lc2' = 0.3 exceeds l2")


def test_parameter_after_initialization_is_refused(controller):
    _initialized(controller)
    controller.set(["w_delta"], [0.0])
    assert controller.get(["w_delta"]) == [1.0e4]
    _step_refused(controller, 0.0, 1e-3, "'w_delta' cannot be set to 0.0 after initialization")


@pytest.mark.parametrize(
    "step,needle",
    [
        (0.0, "communicationStepSize = 0.0"),
        (-1e-3, "communicationStepSize = -0.001"),
        (float("nan"), "communicationStepSize = nan"),
    ],
)
def test_bad_step_size_is_discard_with_message(plant, step, needle):
    _initialized(plant)
    _step_refused(plant, 0.0, step, needle, "currentCommunicationPoint = 0.0 s")


@pytest.mark.parametrize("fmu,port", [("plant", "u2"), ("controller", "F_n")])
def test_non_finite_input_is_discard_with_message(plant, controller, fmu, port):
    o = plant if fmu == "plant" else controller
    _initialized(o)
    o.fmu.doStep(0.0, 1e-3)
    o.set([port], [float("inf")])
    _step_refused(o, 1e-3, 1e-3, f"input '{port}' = inf at t = 0.001 s")
    # the instance stays usable: outputs can be read, the input corrected, stepping resumed
    assert len(o.get(o.outputs)) == len(o.outputs)
    o.set([port], [0.0])
    o.fmu.doStep(1e-3, 1e-3)


def test_many_refusals_in_one_process_do_not_crash_the_host(built_fmus):
    for k in range(5):
        o = Opened(built_fmus["RobotPlant"], f"p{k}")
        _initialized(o, Ke=-1.0)
        _step_refused(o, 0.0, 1e-3, "'Ke' = -1.0")
        o.fmu.terminate()
        o.close()


def test_readme_commands_run_each_fmu_in_its_own_process(built_fmus, tmp_path):
    """The standalone commands of fmus/README.md, each in a fresh process (no plant_src imported)."""
    import re
    import shutil
    import subprocess
    import sys

    (tmp_path / "fmus").mkdir()
    for p in built_fmus.values():
        shutil.copy(p, tmp_path / "fmus")
    write_examples(tmp_path / "fmus", stop_time=2.0)
    readme = (ROOT / "fmus" / "README.md").read_text().replace("\\\n", " ")
    commands = re.findall(r"^ {4}(fmpy simulate .+)$", readme, flags=re.M)
    assert len(commands) == 2
    fmpy_exe = Path(sys.executable).parent / "fmpy"
    for cmd in commands:
        args = cmd.split()
        r = subprocess.run(
            [str(fmpy_exe), *args[1:]], cwd=tmp_path, capture_output=True, text=True, timeout=300
        )
        assert r.returncode == 0, r.stderr[-1500:]
        out = np.genfromtxt(
            tmp_path / args[args.index("--output-file") + 1], delimiter=",", names=True
        )
        assert out["time"][-1] == pytest.approx(2.0) and np.all(np.isfinite(out.view(float)))


@pytest.mark.parametrize("which", ["RobotPlant", "CooperativeController"])
def test_fast_and_generic_variable_access_agree(built_fmus, which):
    """Reading any subset of outputs (the binary's IO arrays) equals reading them one by one,
    inputs set together equal inputs set one by one, and outputs read after new inputs are those
    of the new inputs."""
    o = Opened(built_fmus[which], "x")
    _initialized(o)
    o.set(o.inputs, [0.01 * (i + 1) for i in range(len(o.inputs))])
    for i, name in enumerate(o.inputs):
        assert o.get([name]) == [pytest.approx(0.01 * (i + 1))]
    o.fmu.doStep(0.0, 1e-3)
    every = o.get(o.outputs)
    for k in (1, 3, 7):
        subset = o.outputs[::k]
        assert o.get(subset) == [every[o.outputs.index(n)] for n in subset]
    one_by_one = [o.get([n])[0] for n in o.outputs]
    assert one_by_one == every
    params = [
        v.name for v in o.md.modelVariables if v.causality == "parameter" and v.type == "Real"
    ]
    assert o.get(params[:3] + o.outputs[:2]) == o.get(params[:3]) + every[:2]  # mixed: generic
    # new inputs after the step: the controller's outputs follow them (direct feedthrough), the
    # plant's stay those of its state; the fast and the generic read agree on them
    o.set(o.inputs, [0.02 * (i + 1) for i in range(len(o.inputs))])
    mixed = o.get(params[:1] + o.outputs)[1:]  # read by the slave's getters first
    after = o.get(o.outputs)
    assert mixed == after
    assert (after != every) == (which == "CooperativeController")
    assert after == [o.get([n])[0] for n in reversed(o.outputs)][::-1]
    o.close()
