"""Error of the plant's internal integrator inside the sampled closed loop.

The same Gauss-Seidel loop is run at one communication step H with the plant advanced by each
integrator set-up (ROS2 and ROS34PW2 on a fixed 1 ms grid, ROS34PW2 with adaptive sub-steps, the
default), and once with the plant solved by scipy's Radau at rtol 1e-11 on every communication
interval (the "exact" plant). Their difference is the integrator's contribution to a
co-simulation's error; it must be far below the coupling error (sampled loop vs monolithic run),
printed in the last row. The README's table comes from the default command.

    python benchmarks/integrator_accuracy.py [--stop-time 3] [--step 0.001] [--quick]
                                             [--measurements-dir DIR]

Ratio: the coupling error over the integrator error of the default set-up (whole run); the
target, at least 100, is "far below". ``--quick``: 0.02 s (a smoke run). The record goes to
``docs/measurements/integrator_accuracy.md`` (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import record
from scipy.integrate import solve_ivp

from orchestration.paper.monolithic import run_monolithic
from orchestration.paper.sampled import run_sampled
from orchestration.paper.scenario import Scenario
from plant_src import RobotPlant

#: (label, plant parameter overrides)
SETUPS = (
    ("ROS2, fixed 1 ms", {"plant.integrator_method": 0, "plant.internal_tolerance": 0.0}),
    ("ROS34PW2, fixed 1 ms", {"plant.integrator_method": 1, "plant.internal_tolerance": 0.0}),
    ("ROS34PW2, adaptive 1e-7 (default)", {}),
)
WINDOWS = ((0.0, 0.2), (0.2, 1.0), (1.0, 3.0))


def exact_advance(plant: RobotPlant):
    def advance(x, t0, t1, u):
        sol = solve_ivp(
            lambda t, y: plant.derivative(t, y.tolist(), u),
            (t0, t1),
            x,
            method="Radau",
            rtol=1e-11,
            atol=1e-13,
        )
        return tuple(sol.y[:, -1].tolist())

    return advance


def window_max(t, d, lo, hi) -> float:
    sel = (t >= lo) & (t <= hi)
    return float(np.max(d[sel])) if np.any(sel) else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=3.0)
    ap.add_argument("--step", type=float, default=0.001)
    record.add_options(ap)
    args = ap.parse_args()
    record.check_quick(args)
    if args.quick:
        args.stop_time = 0.02
    sc = Scenario.paper(stop_time=args.stop_time)
    t = time.perf_counter()
    ref = run_sampled(sc, args.step, advance=exact_advance(RobotPlant(sc.plant)))
    t_ref = time.perf_counter() - t
    mono = run_monolithic(sc, output_interval=args.step).signals
    tt = ref["time"]
    windows = [(lo, min(hi, args.stop_time)) for lo, hi in WINDOWS if lo < args.stop_time]
    print(f"H = {args.step} s over {args.stop_time} s; exact-plant loop took {t_ref:.1f} s")
    head = " ".join(f"{f'{lo:g}-{hi:g} s':>11s}" for lo, hi in windows)
    print(f"{'max |dF_n| against the exact plant':36s} {head} {'us/macro step':>14s}")
    table, whole = [], {}
    for label, overrides in SETUPS:
        sc_i = Scenario.paper(stop_time=args.stop_time, overrides=overrides)
        t = time.perf_counter()
        r = run_sampled(sc_i, args.step)
        wall = time.perf_counter() - t
        d = np.abs(r["plant.F_n"] - ref["plant.F_n"])
        cells = " ".join(f"{window_max(tt, d, lo, hi):9.2e} N" for lo, hi in windows)
        print(f"{label:36s} {cells} {wall / (len(r) - 1) * 1e6:14.1f}")
        table.append([label, *(window_max(tt, d, lo, hi) for lo, hi in windows)])
        table[-1].append(wall / (len(r) - 1) * 1e6)
        whole[label] = float(np.max(d))
    d = np.abs(ref["plant.F_n"] - mono["plant.F_n"])
    cells = " ".join(f"{window_max(tt, d, lo, hi):9.2e} N" for lo, hi in windows)
    print(f"{'coupling: exact plant vs monolithic':36s} {cells}")
    table.append(
        ["coupling: exact plant vs monolithic", *(window_max(tt, d, lo, hi) for lo, hi in windows)]
    )
    table[-1].append("")
    default = SETUPS[-1][0]
    record.write(
        "integrator_accuracy",
        "Error of the plant's integrator inside the sampled closed loop",
        ["max |dF_n| (N) against the exact plant", *(f"{lo:g}-{hi:g} s" for lo, hi in windows)]
        + ["us per macro step"],
        table,
        [
            record.Ratio(
                f"coupling error / integrator error of {default}, whole run",
                float(np.max(d)) / whole[default],
                100.0,
                ">=",
            )
        ],
        args=args,
        notes=f"H = {args.step:g} s over {args.stop_time:g} s, Gauss-Seidel. The exact plant: "
        "scipy's Radau at rtol 1e-11 on every communication interval "
        f"({t_ref:.1f} s). The last row is the coupling error (sampled loop against the "
        "monolithic run), which the integrator's error must stay far below.",
    )


if __name__ == "__main__":
    main()
