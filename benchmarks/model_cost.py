"""Cost of the models: microseconds per plant derivative, per controller evaluation, per plant
integrator interval, and the wall time of the 80 s monolithic run; all measured in one run.

    python benchmarks/model_cost.py [--repeat 20000] [--quick] [--measurements-dir DIR]

``--quick``: the monolithic run to 20 s only, 200 calls per timing, the loop over 0.2 s (a smoke
run). The record goes to ``docs/measurements/model_cost.md`` (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import time
import timeit

import record

from controller_src import CooperativeController
from orchestration.paper.monolithic import measurements, run_monolithic
from orchestration.paper.sampled import run_sampled
from orchestration.paper.scenario import Scenario
from plant_src import ROS2, ROS34PW2, RobotPlant, RosenbrockIntegrator


def per_call_us(fn, repeat: int) -> float:
    """Best of 5 timings of ``repeat`` calls, in microseconds per call."""
    return min(timeit.repeat(fn, number=repeat, repeat=5)) / repeat * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20000)
    record.add_options(ap)
    args = ap.parse_args()
    record.check_quick(args)
    if args.quick:
        args.repeat = 200
    sc = Scenario.paper(stop_time=20.0) if args.quick else Scenario.paper()
    plant = RobotPlant(sc.plant)
    ctrl = CooperativeController(sc.controller)
    # a representative state: the monolithic solution at t = 20 s (sliding, in contact)
    t = time.perf_counter()
    res = run_monolithic(sc)
    wall = time.perf_counter() - t
    k = int(round(20.0 / res.info["output_interval_s"]))
    x = res.states[k, :6].tolist()
    w = res.states[k, 6:].tolist()
    row = res.signals[k]
    u = (row["controller.u1"], row["controller.u2"], row["controller.u3"])
    m = measurements(plant.outputs(20.0, x))
    n = args.repeat
    rows = [
        (
            "plant derivative (state derivative)",
            per_call_us(lambda: plant.derivative(20.0, x, u), n),
        ),
        ("plant outputs", per_call_us(lambda: plant.outputs(20.0, x), n)),
        (
            "controller evaluation (outputs + derivative)",
            per_call_us(lambda: ctrl.evaluate(20.0, w, m), n),
        ),
        (
            "controller sampled step (outputs + Euler update)",
            per_call_us(lambda: ctrl.evaluate(20.0, w, m, 1e-3), n),
        ),
    ]
    for meth, tol in ((ROS2, 0.0), (ROS34PW2, 0.0), (ROS34PW2, sc.plant.internal_tolerance)):

        def interval(integ=RosenbrockIntegrator(plant, 1e-3, meth, tol)):  # noqa: B008 (bound once per method)
            integ.h_next = 1e-3
            return integ.advance(x, 20.0, 20.001, u)

        label = f"plant 1 ms interval, {meth.name}" + (
            f" adaptive tol {tol:g}" if tol else " fixed"
        )
        rows.append((label, per_call_us(interval, n // 10)))
    t = time.perf_counter()
    loop_s = 0.2 if args.quick else 5.0
    loop = run_sampled(Scenario.paper(stop_time=loop_s), 1e-3)
    rows.append(
        (
            f"in-process sampled loop, GS, H = 1 ms, per macro step (0-{loop_s:g} s)",
            (time.perf_counter() - t) / (len(loop) - 1) * 1e6,
        )
    )
    print(f"{'item':64s} {'us/call':>9s}")
    for k_, v in rows:
        print(f"{k_:64s} {v:9.2f}")
    mono = (
        f"monolithic {sc.stop_time:g} s run (LSODA rtol 1e-8, {res.info['nfev']} RHS evaluations)"
    )
    print(
        f"{mono}: {wall:.2f} s wall, {res.info['wall_time_s'] / res.info['nfev'] * 1e6:.1f} us per "
        f"coupled RHS"
    )
    record.write(
        "model_cost",
        "Cost of the models",
        ["item", "us per call"],
        [[k_, v] for k_, v in rows]
        + [[f"{mono}, per coupled RHS", res.info["wall_time_s"] / res.info["nfev"] * 1e6]],
        args=args,
        notes=f"{mono}: {wall:.2f} s wall. Per-call costs are the best of 5 timings of "
        f"{n} calls (a tenth of that for the 1 ms intervals), at the monolithic solution's state "
        "at t = 20 s (sliding, in contact). Absolute times of a shared machine: no target; "
        "compare them only with numbers measured in the same run.",
    )


if __name__ == "__main__":
    main()
