"""A co-simulation of the paper system from Python: build the FMUs if missing, run them with the
master, compare with the monolithic reference, and look at the result as a pandas DataFrame.

    python examples/cosimulation.py [--stop-time S] [--step H] [--scheme gauss-seidel|jacobi]
                                    [--fmu-dir DIR]
"""

from __future__ import annotations

import argparse

import numpy as np

from orchestration import Scenario, cosimulate, paper_system, run_monolithic


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=5.0, help="s")
    ap.add_argument("--step", default="1/1000", help="communication step, s (a fraction is exact)")
    ap.add_argument("--scheme", default="gauss-seidel", choices=["gauss-seidel", "jacobi"])
    ap.add_argument("--fmu-dir", default="fmus", help="built there if missing or stale")
    args = ap.parse_args(argv)

    overrides = {"controller.w_delta": 1e4}  # the cooperation gain, N/m (the default's value)
    system = paper_system(args.fmu_dir, overrides=overrides, build=True)
    res = cosimulate(
        system,
        step=args.step,
        scheme=args.scheme,
        stop_time=args.stop_time,
        record=["plant.F_n", "plant.x_D", "plant.y_D", "plant.z_D", "controller.F_d"],
    )
    s = res.signals
    print(
        f"co-simulation: {len(s)} rows to t = {s['time'][-1]:g} s, "
        f"{sum(res.metadata['do_step_calls'].values())} doStep calls (both FMUs)"
    )

    scenario = Scenario.paper("default", overrides, stop_time=args.stop_time)
    ref = run_monolithic(scenario, output_interval=0.001).signals  # rows every 1 ms
    # both on a common 1 ms grid: the reference's rows, the co-simulation's interpolated (its own
    # rows when H = 1 ms, or a divisor of it)
    grid = ref["time"]
    diff = np.abs(np.interp(grid, s["time"], s["plant.F_n"]) - ref["plant.F_n"])
    i = int(np.argmax(diff))
    print(f"max |F_n - F_n monolithic| = {diff[i]:.4f} N at t = {grid[i]:.3f} s (1 ms grid)")

    try:
        frame = res.to_pandas()
    except ImportError as exc:  # pandas is optional
        print(exc)
    else:
        late = frame[frame.index >= min(3.0, args.stop_time / 2)]
        print("after the start-up transient:")
        print(late[["plant.F_n", "controller.F_d"]].describe().loc[["mean", "min", "max"]])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
