"""The paper scenario end to end (monolithic reference): cooperative behaviour in numbers.

Analytical check used below: in the full-depth part of the defect (depth h) the filtered error (10)
is driven to zero, so e_F = w_delta * delta with F_n = Ke (z0 - h - z_D) and
delta = z0 - z_D - F_d/Ke, which gives

    delta = Ke h / (Ke + w_delta),    F_n = F_d - Ke h w_delta / (Ke + w_delta).
"""

from __future__ import annotations

import numpy as np
import pytest

from orchestration.paper.metrics import scenario_metrics
from orchestration.paper.monolithic import run_monolithic
from orchestration.paper.scenario import Scenario
from plant_src import ParameterError, PlantParameters, forward

STOP = 50.0  # s: past the defect (about 31.9-43.1 s) but shorter than the full 80 s
W_DELTAS = (0.0, 5.0e3, 1.0e4, 2.0e4)


@pytest.fixture(scope="module")
def runs():
    out = {}
    for w in W_DELTAS:
        sc = Scenario.paper(overrides={"controller.w_delta": w}, stop_time=STOP)
        res = run_monolithic(sc)
        out[w] = (sc, res, scenario_metrics(res.signals))
    return out


@pytest.mark.slow
def test_force_follows_desired_force_off_the_defect(runs):
    m = runs[1.0e4][2]
    assert m["max_abs_force_error_off_defect"] < 0.3  # N (measured about 0.10 N)
    assert m["rms_force_error_off_defect"] < 0.15


@pytest.mark.slow
def test_defect_lowers_force_and_deviates_tool_by_predicted_amounts(runs):
    sc, res, m = runs[1.0e4]
    Ke, h, w = sc.plant.Ke, sc.plant.defect_depth, sc.controller.w_delta
    assert m["defect_time_s"] > 8.0  # the path really crosses the defect
    assert m["force_drop_in_defect"] > 1.0  # nonzero drop ...
    assert m["mean_delta_in_defect"] > 1e-4  # ... and nonzero deviation
    assert m["mean_force_in_defect"] == pytest.approx(10.0 - Ke * h * w / (Ke + w), abs=0.25)
    assert m["mean_delta_in_defect"] == pytest.approx(Ke * h / (Ke + w), abs=3e-5)


@pytest.mark.slow
def test_without_cooperation_force_is_held_and_tool_follows_defect(runs):
    sc, _, m = runs[0.0]
    assert abs(m["force_drop_in_defect"]) < 0.3
    assert m["mean_delta_in_defect"] == pytest.approx(sc.plant.defect_depth, abs=3e-5)


@pytest.mark.slow
def test_larger_cooperation_gain_smaller_deviation_larger_force_drop(runs):
    ws = sorted(W_DELTAS)
    dev = [runs[w][2]["mean_delta_in_defect"] for w in ws]
    drop = [runs[w][2]["force_drop_in_defect"] for w in ws]
    assert all(np.diff(dev) < -5e-5), dev
    assert all(np.diff(drop) > 0.5), drop
    for w in ws:
        sc = runs[w][0]
        Ke, h = sc.plant.Ke, sc.plant.defect_depth
        assert runs[w][2]["mean_force_in_defect"] == pytest.approx(
            10 - Ke * h * w / (Ke + w), abs=0.25
        )


@pytest.mark.slow
def test_weights_bounded_and_tangential_errors_small(runs):
    for w in W_DELTAS:
        m = runs[w][2]
        assert m["max_W_tau_norm"] < 30 and m["max_W_n_norm"] < 30
        assert m["max_tangential_error"] < 1e-3  # m, after the first 3 s (measured 0.24 mm)
        assert np.all(np.isfinite(runs[w][1].states))


@pytest.mark.slow
def test_initial_pose_is_on_the_path_start_on_the_surface(runs):
    sc, res, _ = runs[1.0e4]
    s0 = res.signals[0]
    assert (s0["plant.x_D"], s0["plant.y_D"]) == pytest.approx(
        (s0["controller.x_d"], s0["controller.y_d"]), abs=1e-12
    )
    assert s0["plant.F_n"] == pytest.approx(0.0, abs=1e-9)
    default_pose = [sc.plant.q1_0, sc.plant.q2_0, sc.plant.q3_0]
    assert default_pose == [PlantParameters.spec(n).default for n in ("q1_0", "q2_0", "q3_0")]
    moved = Scenario.paper(overrides={"controller.path_theta0": 1.0}, stop_time=1.0)
    p = forward(moved.plant.geometry, moved.plant.q1_0, moved.plant.q2_0, moved.plant.q3_0)
    assert p == pytest.approx((0.35 + 0.15 * np.cos(1.0), 0.15 * np.sin(1.0), 0.10), abs=1e-12)


def test_paper_table1_gains_fail_on_this_robot():
    res = run_monolithic(Scenario.paper("paper-table1", stop_time=2.0))
    s = res.signals
    # the arm falls through the elbow singularity (q3 = 0) and presses far too hard
    assert np.max(s["plant.q3"]) > 0.0
    assert np.max(s["plant.F_n"]) > 50.0
    default = run_monolithic(Scenario.paper(stop_time=2.0)).signals
    assert np.max(default["plant.q3"]) < -0.5 and np.max(default["plant.F_n"]) < 15.0


def test_scenario_errors_name_the_parameter():
    with pytest.raises(ParameterError, match="start pose out of reach"):
        Scenario.paper(overrides={"controller.path_cx": 0.6})
    with pytest.raises(ParameterError, match="plant.q1_0 is derived"):
        Scenario.paper(overrides={"plant.q1_0": 0.1})
    with pytest.raises(ParameterError, match="unknown model 'robot'"):
        Scenario.paper(overrides={"robot.Ke": 1.0})
    with pytest.raises(ParameterError, match="unknown controller parameter 'wdelta'"):
        Scenario.paper(overrides={"controller.wdelta": 1.0})
