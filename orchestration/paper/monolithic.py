"""Monolithic reference: plant and controller integrated together as one ODE (ground truth).

The controller is continuous (no sampling); the coupled state (q, q', W) is integrated by
``scipy.integrate.solve_ivp`` with a stiff method at tight tolerances. Co-simulations converge to this
solution as the communication step shrinks. The models run compiled when ``robocosim build`` has
compiled them (the same numbers, faster; ``ROBOCOSIM_PURE_PYTHON=1`` forces the plain Python).
"""

from __future__ import annotations

import math
import time
from array import array
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from controller_src import OUTPUT_NAMES as CONTROLLER_OUTPUTS
from controller_src import CooperativeController
from orchestration.cosim.observers import Stopped
from orchestration.fmi.compiled import models
from orchestration.paper.connections import measurements, moments
from orchestration.paper.scenario import Scenario
from plant_src import OUTPUT_NAMES as PLANT_OUTPUTS
from plant_src import RobotPlant

__all__ = [
    "MonolithicResult",
    "run_monolithic",
    "closed_loop_rhs",
    "result_dtype",
    "result_units",
    "measurements",
    "signals_from_rows",
]


def result_dtype() -> np.dtype:
    names = (
        ["time"]
        + [f"plant.{n}" for n in PLANT_OUTPUTS]
        + [f"controller.{n}" for n in CONTROLLER_OUTPUTS]
    )
    return np.dtype([(n, "f8") for n in names])


def result_units() -> dict[str, str]:
    """The unit of each column of :func:`result_dtype`: the ports' units, as the FMUs declare."""
    from controller_src.law import OUTPUT_PORTS as CONTROLLER_PORTS
    from plant_src.model import OUTPUT_PORTS as PLANT_PORTS

    units = {"time": "s"}
    units.update({f"plant.{p.name}": p.unit for p in PLANT_PORTS})
    units.update({f"controller.{p.name}": p.unit for p in CONTROLLER_PORTS})
    return units


@dataclass
class MonolithicResult:
    """Recorded signals (structured array, ``time`` first) and run information."""

    signals: np.ndarray
    states: np.ndarray
    info: dict = field(default_factory=dict)


def signals_from_rows(rows: list[tuple[float, ...]]) -> np.ndarray:
    """Structured result array from rows (time, plant outputs..., controller outputs...)."""
    return (
        np.array(rows, dtype=float)
        .reshape(-1, len(result_dtype().names or ()))
        .view(result_dtype())
        .reshape(-1)
    )


def closed_loop_rhs(plant: RobotPlant, controller: CooperativeController):
    """f(t, y) of the coupled ODE, y = (q, q', W); plain-float models behind a NumPy interface."""
    outputs, derivative, evaluate = plant.outputs, plant.derivative, controller.evaluate

    def rhs(t, y):
        yl = y.tolist()
        xp = yl[:6]
        co, dw = evaluate(t, yl[6:], measurements(outputs(t, xp)))
        f = array("d", derivative(t, xp, moments(co)))
        f.extend(dw)  # a copy of memory when dw is an array('d') (the compiled controller's)
        return np.frombuffer(f)  # the array's own memory: no copy

    return rhs


#: bytes a recorded row takes per value while a reference runs and is recorded (solve_ivp's
#: states, the outputs as Python rows, the arrays): measured 5.1 kB a row of 103 values
BYTES_PER_VALUE = 50


def row_count(stop_time: float, output_interval: float) -> int:
    """Rows of a reference to ``stop_time`` (s): every ``output_interval`` (s) from 0."""
    return int(math.floor(stop_time / output_interval * (1 + 1e-12))) + 1


def check_fits(scenario: Scenario, output_interval: float) -> None:
    """Refuse (one line, before anything runs) a reference whose rows would not fit in memory."""
    from orchestration.cosim.recorder import check_recording_fits

    states = len(RobotPlant(scenario.plant).initial_state())
    states += len(CooperativeController(scenario.controller).initial_state())
    check_recording_fits(
        row_count(scenario.stop_time, output_interval),
        len(result_dtype().names or ()) + states,
        all_real=False,
        per_value=BYTES_PER_VALUE,
        advice="record fewer rows: a larger --output-interval, or a shorter --stop-time",
    )


def _stoppable(rhs, stop):
    """``rhs`` that raises :class:`Stopped` once ``stop()`` gives a reason (None: go on)."""

    def checked(t, y):
        reason = stop()
        if reason is not None:
            raise Stopped(reason, float(t), None)
        return rhs(t, y)

    return checked


def _default_atol(n: int) -> np.ndarray:
    """1e-10 rad for the joint angles, 1e-8 for the rest (rad/s, the weights)."""
    atol = np.full(n, 1e-8)
    atol[:3] = 1e-10
    return atol


def run_monolithic(
    scenario: Scenario,
    output_interval: float = 0.01,
    rtol: float = 1e-8,
    atol: float | None = None,
    method: str = "LSODA",
    stop=None,
) -> MonolithicResult:
    """Integrate the closed loop of ``scenario`` from 0 to its stop time.

    Parameters
    ----------
    scenario : Scenario
    output_interval : float
        Spacing of the recorded rows, s; rows are at k * output_interval (k integer) and at the stop
        time.
    rtol, atol : float
        Tolerances of ``solve_ivp`` (default atol: 1e-10 rad, 1e-8 rad/s, 1e-8 for the weights).
    method : str
        A stiff ``solve_ivp`` method ("LSODA", "Radau" or "BDF").
    stop : callable, optional
        Asked before every evaluation of the right-hand side: a reason (str) ends the run with
        :class:`Stopped`, None goes on (a signal or a timeout, see
        :class:`orchestration.cosim.control.RunControl`).
    """
    m = models()
    plant = m.RobotPlant(scenario.plant)
    controller = m.CooperativeController(scenario.controller)
    T = scenario.stop_time
    n_rows = row_count(T, output_interval)
    t_eval = np.arange(n_rows) * output_interval
    if t_eval[-1] < T:
        t_eval = np.append(t_eval, T)
    t_eval[-1] = min(t_eval[-1], T)
    y0 = np.array(list(plant.initial_state()) + list(controller.initial_state()))
    atol_v = _default_atol(y0.size) if atol is None else atol
    rhs = closed_loop_rhs(plant, controller)
    if stop is not None:
        rhs = _stoppable(rhs, stop)
    wall = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, T), y0, method=method, t_eval=t_eval, rtol=rtol, atol=atol_v)
    wall = time.perf_counter() - wall
    if sol.status != 0:
        raise RuntimeError(
            f"monolithic integration failed at t = {sol.t[-1] if sol.t.size else 0.0} s:"
            f" {sol.message}"
        )
    states = sol.y.T
    signals = record(plant, controller, sol.t, states)
    info = {
        "method": method,
        "rtol": rtol,
        "nfev": int(sol.nfev),
        "njev": int(sol.njev),
        "wall_time_s": wall,
        "stop_time_s": T,
        "output_interval_s": output_interval,
        "compiled": m.compiled,
    }
    return MonolithicResult(signals, states, info)


def record(plant: RobotPlant, controller: CooperativeController, times, states) -> np.ndarray:
    """Evaluate all outputs of both models along a state trajectory."""
    rows = []
    for t, y in zip(np.asarray(times).tolist(), np.asarray(states).tolist()):
        po = plant.outputs(t, y[:6])
        rows.append((t, *po, *controller.outputs(t, y[6:], measurements(po))))
    return signals_from_rows(rows)
