"""The sampled closed loop run in-process on the model classes (no FMI), Gauss-Seidel order.

This is the computation the FMU adapters are to reproduce bit for bit, without the FMI
layer: the plant integrates over each communication step [t_n, t_n+1] under the held moments u_n;
the controller then samples the plant's outputs at t_n+1 and steps (``controller_src.sampled``). It serves as the reference for bit-identity
tests of the FMUs and as the "no FMI" side of the overhead benchmarks. The models run compiled
when built (``orchestration.fmi.compiled.models``), as in the FMUs.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from orchestration.fmi.compiled import models
from orchestration.paper.connections import measurements, moments
from orchestration.paper.monolithic import signals_from_rows
from orchestration.paper.scenario import Scenario

__all__ = ["run_sampled"]


def run_sampled(
    scenario: Scenario, step: float | Fraction, stop_time: float | None = None, advance=None
) -> np.ndarray:
    """Gauss-Seidel sampled loop with communication step ``step``; one row per communication point.

    ``advance(x, t0, t1, u)`` replaces the plant's integrator (for accuracy studies).
    """
    T = scenario.stop_time if stop_time is None else stop_time
    H = Fraction(step).limit_denominator(10**12) if not isinstance(step, Fraction) else step
    n_steps = round(Fraction(T).limit_denominator(10**12) / H)
    m = models()
    plant = m.RobotPlant(scenario.plant)
    if advance is None:
        advance = m.RosenbrockIntegrator(plant).advance
    controller = m.CooperativeController(scenario.controller)
    x = plant.initial_state()
    po = plant.outputs(0.0, x)
    sc = m.SampledController(controller, measurements(po))
    rows = [(0.0, *po, *sc.outputs())]
    for n in range(n_steps):
        t = float(n * H)
        h = float((n + 1) * H) - t  # what a master passes as communicationStepSize
        out = sc.outputs()
        x = advance(x, t, t + h, moments(out))  # the FMU integrates to t + h
        po = plant.outputs(t + h, x)
        sc.set_measurements(measurements(po))
        sc.step(t, h)
        rows.append((float((n + 1) * H), *po, *sc.outputs()))
    return signals_from_rows(rows)
