"""Error of the plant's internal integrator (ROS2) inside the sampled closed loop.

The same Gauss-Seidel loop is run twice at one communication step H: once with the plant advanced by
ROS2 (internal step = min(H, max_internal_step)), once by scipy's Radau at rtol 1e-11 on every
communication interval (the "exact" plant). Their difference is the integrator's contribution to a
co-simulation's error; it must be far below the coupling error (sampled vs monolithic).

    python benchmarks/integrator_accuracy.py [--stop-time 6] [--step 0.001]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.integrate import solve_ivp

from orchestration.inprocess import run_sampled
from orchestration.monolithic import run_monolithic
from orchestration.scenario import Scenario
from plant_src import RobotPlant


def exact_advance(plant: RobotPlant):
    def advance(x, t0, t1, u):
        sol = solve_ivp(lambda t, y: plant.derivative(t, y.tolist(), u), (t0, t1), x,
                        method="Radau", rtol=1e-11, atol=1e-13)
        return tuple(sol.y[:, -1].tolist())
    return advance


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=6.0)
    ap.add_argument("--step", type=float, default=0.001)
    ap.add_argument("--start-time", type=float, default=0.0,
                    help="only compare rows from this time on")
    args = ap.parse_args()
    sc = Scenario.paper(stop_time=args.stop_time)
    plant = RobotPlant(sc.plant)
    t = time.perf_counter()
    ref = run_sampled(sc, args.step, advance=exact_advance(plant))
    t_ref = time.perf_counter() - t
    mono = run_monolithic(sc, output_interval=args.step).signals
    print(f"H = {args.step} s over {args.stop_time} s; exact-plant loop took {t_ref:.1f} s")
    print(f"{'internal step [s]':>18} {'max|dF_n| ROS2 [N]':>19} {'max|dz_D| [m]':>14} "
          f"{'coupling max|dF_n| [N]':>23} {'us/macro step':>14}")
    for hmax in (1e-3, 5e-4, 2.5e-4, 1e-4):
        hi = min(hmax, args.step)
        sc_i = Scenario.paper(stop_time=args.stop_time, overrides={"plant.max_internal_step": hi})
        t = time.perf_counter()
        r = run_sampled(sc_i, args.step)
        wall = time.perf_counter() - t
        sel = r["time"] >= args.start_time
        dF = np.max(np.abs(r["plant.F_n"] - ref["plant.F_n"])[sel])
        dz = np.max(np.abs(r["plant.z_D"] - ref["plant.z_D"])[sel])
        dC = np.max(np.abs(ref["plant.F_n"] - mono["plant.F_n"])[sel])
        print(f"{hi:18.2e} {dF:19.3e} {dz:14.3e} {dC:23.3e} {wall / (len(r) - 1) * 1e6:14.1f}")


if __name__ == "__main__":
    main()
