"""Adaptive communication steps (step doubling with rollback) on analytical FMUs and the paper
system: exact time grid, rollback that restores everything, Discard answered by a smaller step,
error control that tightens with the tolerance, FMI capability checks, bad input."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from c_fmus import leaky_fmu
from cli_helpers import robocosim

from orchestration.cosim.adaptive import cosimulate_adaptive
from orchestration.errors import CoSimError, InputError
from orchestration.output.tables import read_results
from orchestration.system.model import Connection, Instance, System

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def leaky(tmp_path_factory):
    if shutil.which("gcc") is None or not sys.platform.startswith("linux"):
        pytest.skip("needs gcc on Linux")
    d = tmp_path_factory.mktemp("leaky")
    return {"state": leaky_fmu(d), "nostate": leaky_fmu(d, state=False)}


def decay(integrator: Path, gain: Path, k: float = -1.0) -> System:
    """y' = u, u = k y: y(t) = exp(k t)."""
    return System(
        [Instance("int", integrator, {"y0": 1.0}), Instance("gain", gain, {"k": k})],
        [Connection("int.y", "gain.u"), Connection("gain.y", "int.u")],
        stop_time=2.0,
        error_signals=["int.y"],
    )


def _recurrence(times: np.ndarray, k: float) -> np.ndarray:
    """Gauss-Seidel with held inputs on the recorded grid: y_{n+1} = (1 + k h_n) y_n."""
    return np.cumprod(np.concatenate([[1.0], 1.0 + k * np.diff(times)]))


def test_rollback_restores_everything_and_the_grid_is_exact(analytic_fmus):
    integ, gain = analytic_fmus["integrator"], analytic_fmus["gain"]
    r = cosimulate_adaptive(
        decay(integ, gain), rtol=1e-4, atol=1e-6, min_step="1/1024", max_step="0.25"
    )
    s, a = r.signals, r.metadata["adaptive"]
    t = s["time"]
    assert t[0] == 0.0 and t[-1] == 2.0 and np.all(np.diff(t) > 0)
    # the FMU's own clock equals the recorded time: every restore put its time back
    assert np.array_equal(s["int.t"][1:], t[1:])
    # the kept solution is exactly the held-input recurrence on the accepted points: the big
    # trial steps left nothing behind after the rollback
    np.testing.assert_allclose(s["int.y"], _recurrence(t, -1.0), rtol=1e-13)
    # steps are multiples of the minimum step, half steps recorded
    h = np.diff(t) * 1024 * 2
    assert np.allclose(h, np.round(h))
    assert a["accepted"] * 2 + 1 == len(t)
    assert a["rollbacks"] == a["trials"] + a["rejected"] - sum(
        1 for e in a["log"] if not e["accepted"] and "discard" in e["reason"]
    )
    # it grew the step: far fewer points than the minimum step would need
    assert len(t) < 2.0 * 1024 / 4
    calls = r.metadata["do_step_calls"]
    assert calls["int"] == calls["gain"] == 3 * a["trials"]


def test_error_follows_the_tolerance(analytic_fmus):
    integ, gain = analytic_fmus["integrator"], analytic_fmus["gain"]
    out = []
    for tol in (1e-2, 1e-3, 1e-4):
        r = cosimulate_adaptive(
            decay(integ, gain), rtol=tol, atol=tol, min_step="1/65536", max_step="0.5"
        )
        t, y = r.signals["time"], r.signals["int.y"]
        out.append((float(np.max(np.abs(y - np.exp(-t)))), r.metadata["adaptive"]["accepted"]))
    errs, steps = zip(*out)
    # the global error falls with the tolerance, and the cost rises about as tol^(-1/2)
    assert errs[0] > errs[1] > errs[2]
    assert steps[0] < steps[1] < steps[2]
    assert 2.0 < steps[2] / steps[1] < 5.0
    assert errs[2] < 1e-2


def test_jacobi_is_supported_and_lags_one_step(analytic_fmus):
    integ, gain = analytic_fmus["integrator"], analytic_fmus["gain"]
    r = cosimulate_adaptive(
        decay(integ, gain),
        scheme="jacobi",
        rtol=1e-3,
        atol=1e-5,
        min_step="1/1024",
        max_step="0.25",
    )
    t, y = r.signals["time"], r.signals["int.y"]
    # Jacobi: the integrator's input over a step is the gain's output of the previous point,
    # -y_{n-1}; the first step sees the initialization value -y_0
    ref = [1.0]
    prev = 1.0
    for h in np.diff(t):
        ref.append(ref[-1] - h * prev)
        prev = ref[-2]
    np.testing.assert_allclose(y, ref, rtol=1e-12)


def test_discard_is_answered_by_a_smaller_step(leaky, analytic_fmus):
    gain = analytic_fmus["gain"]
    system = System(
        [
            Instance("leaky", leaky["state"], {"h_discard": 0.05}),
            Instance("gain", gain, {"k": -1.0}),
        ],
        [Connection("leaky.y", "gain.u"), Connection("gain.y", "leaky.u")],
        stop_time=1.0,
    )
    r = cosimulate_adaptive(system, rtol=1e-1, atol=1e-1, min_step="1/1024", max_step="0.5")
    a = r.metadata["adaptive"]
    discards = [e for e in a["log"] if "discard" in e["reason"]]
    assert discards and all(not e["accepted"] and e["H"] > 0.05 for e in discards)
    assert a["largest_accepted_step_s"] <= 0.05
    t = r.signals["time"]
    assert t[-1] == 1.0
    np.testing.assert_allclose(r.signals["leaky.y"], _recurrence(t, -1.0), rtol=1e-13)
    # the FMU's own discard count was rolled back with its state: the kept run saw none
    assert r.signals["leaky.discards"][-1] == 0.0


def test_discard_at_the_minimum_step_stops_with_the_rows_kept(leaky, analytic_fmus):
    gain = analytic_fmus["gain"]
    system = System(
        [
            Instance("leaky", leaky["state"], {"h_discard": 1e-4}),
            Instance("gain", gain, {"k": -1.0}),
        ],
        [Connection("leaky.y", "gain.u"), Connection("gain.y", "leaky.u")],
        stop_time=1.0,
    )
    with pytest.raises(
        CoSimError,
        match=r"rejected at the minimum step 0.000976562 s "
        r"\(instance 'leaky': discard\)",
    ) as info:
        cosimulate_adaptive(system, min_step="1/1024", max_step="0.5")
    assert len(info.value.result.signals) == 1  # the row at t0


def test_a_terminated_discard_is_not_retried(tmp_path, analytic_fmus):
    """A pythonfmu do_step returning False is fmi2Discard with fmi2Terminated: stop, with why."""
    from script_fmus import declare_no_feedthrough

    from orchestration.fmi.build import build_script_fmu

    script = tmp_path / "Quitter.py"
    script.write_text(
        (HERE / "fmus_src" / "TestIntegrator.py")
        .read_text()
        .replace("class TestIntegrator", "class Quitter")
        .replace(
            "        h = step_size\n",
            "        h = step_size\n        if current_time + h > 0.3:\n"
            "            self.log('no further than 0.3 s')\n            return False\n",
        )
    )
    quitter = build_script_fmu(script, dest_dir=tmp_path)
    declare_no_feedthrough(quitter)
    gain = analytic_fmus["gain"]
    system = System(
        [Instance("q", quitter, {"y0": 1.0}), Instance("gain", gain, {"k": -1.0})],
        [Connection("q.y", "gain.u"), Connection("gain.y", "q.u")],
        stop_time=1.0,
    )
    with pytest.raises(CoSimError, match="reports itself terminated") as info:
        cosimulate_adaptive(system, min_step="1/1024", max_step="0.125")
    a = info.value.result.metadata["adaptive"]
    assert a["rejected"] == 0 and info.value.result.signals["time"][-1] <= 0.3


def test_fmu_without_state_support_is_refused(leaky, analytic_fmus):
    gain = analytic_fmus["gain"]
    system = System(
        [Instance("leaky", leaky["nostate"]), Instance("gain", gain)],
        [Connection("leaky.y", "gain.u"), Connection("gain.y", "leaky.u")],
        stop_time=1.0,
    )
    with pytest.raises(
        InputError,
        match=r"instance 'leaky' .* does not declare "
        r"canGetAndSetFMUstate",
    ):
        cosimulate_adaptive(system)


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"rtol": 0}, "rtol 0 must be finite and > 0"),
        ({"atol": -1e-3}, "atol -0.001 must be finite and > 0"),
        ({"rtol": float("nan")}, "rtol nan must be finite and > 0"),
        ({"min_step": "0.1", "max_step": "0.01"}, "minimum step 0.1 s is larger than the maximum"),
        ({"min_step": "5", "max_step": "10"}, "minimum step 5 s is longer than the run"),
        ({"error_signals": ["int.nothing"]}, "error signal 'int.nothing' matches no output"),
    ],
)
def test_bad_adaptive_input(analytic_fmus, kwargs, needle):
    integ, gain = analytic_fmus["integrator"], analytic_fmus["gain"]
    with pytest.raises(InputError, match=needle.replace(".", r"\.").replace("(", r"\(")):
        cosimulate_adaptive(decay(integ, gain), **kwargs)


def test_paper_system_adaptive_through_the_cli(built_fmus, tmp_path):
    import json

    fmu_dir = Path(built_fmus["RobotPlant"]).parent
    out = tmp_path / "out"
    r = robocosim(
        "adaptive",
        "--rtol",
        "1e-3",
        "--atol",
        "1e-3",
        "--min-step",
        "1e-5",
        "--max-step",
        "0.01",
        "--stop-time",
        "1",
        "--fmu-dir",
        str(fmu_dir),
        "--output",
        str(out),
        "--no-figures",
    )
    assert r.returncode == 0, r.stderr
    meta = json.loads((out / "metadata.json").read_text())
    a = meta["adaptive"]
    assert a["error_signals"] == ["plant.F_n", "plant.x_D", "plant.y_D", "plant.z_D"]
    assert a["accepted"] > 0 and meta["do_step_calls"]["plant"] == 3 * a["trials"]
    steps = np.genfromtxt(out / "adaptive_steps.csv", delimiter=",", names=True)
    assert len(steps) == a["trials"] and np.all(steps["H"] <= 0.01)
    data = read_results(out / "results.csv")
    assert data["time"][-1] == 1.0 and len(data) == 2 * a["accepted"] + 1
    assert "accepted" in r.stdout and "rejected" in r.stdout


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--rtol", "0"], "rtol 0.0 must be finite and > 0"),
        (
            ["--min-step", "0.1", "--max-step", "0.01"],
            "minimum step 0.1 s is larger than the maximum",
        ),
        (["--extrapolation", "1"], "'robocosim adaptive' takes no --extrapolation (flags of: run"),
        (["--step", "0.001"], "'robocosim adaptive' takes no --step (flags of: run)"),
    ],
)
def test_bad_adaptive_cli_input_is_one_line(built_fmus, tmp_path, args, needle):
    fmu_dir = Path(built_fmus["RobotPlant"]).parent
    r = robocosim(
        "adaptive",
        *args,
        "--stop-time",
        "0.1",
        "--fmu-dir",
        str(fmu_dir),
        "--output",
        str(tmp_path / "o"),
    )
    assert r.returncode == 2
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
