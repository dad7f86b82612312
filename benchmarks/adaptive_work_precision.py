"""Work-precision of the adaptive communication step against fixed steps (issue 5).

Accuracy of a run = the maximum difference of the normal force F_n from the monolithic reference
(solve_ivp LSODA, rtol 1e-8, rows every 0.1 ms, interpolated linearly to the run's communication
points), over the whole run. Work = doStep calls of both FMUs, rejected trials included.

For every adaptive run the "best fixed step that reaches the same accuracy" is the largest fixed
step of the sweep whose error is at most the adaptive run's; the ratio of their doStep counts is
the saving (target of issue 5: at least 30 % fewer calls where that fixed step is 0.2 ms or
less). All runs are Gauss-Seidel with held inputs.

    python benchmarks/adaptive_work_precision.py [--stop-time 20] [--full] [--quick]
                                                 [--measurements-dir DIR]

``--full`` runs the 80 s scenario (minutes); the default 20 s covers the approach, the contact
transient and the first part of the path. ``--quick``: 0.02 s (a smoke run). Ratio: adaptive /
fixed doStep calls, the largest over the tolerances whose best fixed step is 0.2 ms or less (target
at most 0.7). The record goes to ``docs/measurements/adaptive_work_precision.md``
(``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
import record

from orchestration.cosim.adaptive import cosimulate_adaptive
from orchestration.cosim.master import cosimulate
from orchestration.paper.monolithic import run_monolithic
from orchestration.paper.scenario import Scenario
from orchestration.paper.wiring import paper_system

FIXED = ["0.002", "0.001", "0.0005", "0.00025", "0.0002", "0.0001", "0.00005"]
ADAPTIVE = [
    (1e-2, 1e-2),
    (1e-3, 1e-3),
    (1e-4, 1e-4),
    (3e-5, 3e-5),
    (1e-5, 1e-5),
    (3e-6, 3e-6),
]  # (rtol, atol)


def force_error(signals: np.ndarray, ref: np.ndarray) -> float:
    r = np.interp(signals["time"], ref["time"], ref["plant.F_n"])
    return float(np.max(np.abs(signals["plant.F_n"] - r)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=20.0)
    ap.add_argument("--full", action="store_true", help="the 80 s scenario")
    record.add_options(ap)
    args = ap.parse_args()
    record.check_quick(args)
    if args.quick:
        args.full, args.stop_time = False, 0.02
    T = 80.0 if args.full else args.stop_time
    with tempfile.TemporaryDirectory() as d:
        system = paper_system(record.paper_fmus(d))
        t = time.perf_counter()
        ref = run_monolithic(Scenario.paper(stop_time=T), output_interval=1e-4).signals
        print(f"reference: monolithic 0 .. {T:g} s in {time.perf_counter() - t:.1f} s")
        rec = ["plant.F_n"]
        fixed, table = [], []
        print(f"\n{'run':>24s} {'max |dF_n| (N)':>15s} {'doStep calls':>13s} {'wall (s)':>9s}")
        for h in FIXED:
            r = cosimulate(system, h, "gauss-seidel", T, record=rec)
            calls = sum(r.metadata["do_step_calls"].values())
            e = force_error(r.signals, ref)
            fixed.append((float(h), e, calls))
            table.append([f"fixed H = {h} s", e, calls, r.metadata["wall_time_s"], ""])
            print(f"{'fixed H = ' + h:>24s} {e:15.4g} {calls:13d} {r.metadata['wall_time_s']:9.1f}")
        rows = []
        for rtol, atol in ADAPTIVE:
            r = cosimulate_adaptive(
                system,
                rtol=rtol,
                atol=atol,
                min_step="1e-5",
                max_step="0.01",
                stop_time=T,
                record=rec,
            )
            a = r.metadata["adaptive"]
            calls = sum(r.metadata["do_step_calls"].values())
            e = force_error(r.signals, ref)
            ok = [f for f in fixed if f[1] <= e]
            best = max(ok, key=lambda f: f[0]) if ok else None
            rows.append((rtol, atol, e, calls, a, best))
            table.append(
                [
                    f"adaptive tol {rtol:g}/{atol:g}",
                    e,
                    calls,
                    r.metadata["wall_time_s"],
                    f"{best[0]:g} s, {best[2]} calls" if best else "none reaches it",
                ]
            )
            print(
                f"{f'adaptive tol {rtol:g}/{atol:g}':>24s} {e:15.4g} {calls:13d} "
                f"{r.metadata['wall_time_s']:9.1f}   trials {a['trials']}, rejected "
                f"{a['rejected']}, H {a['smallest_accepted_step_s']:.2g} .. "
                f"{a['largest_accepted_step_s']:.2g} s"
            )
        print(
            f"\n{'tolerance':>14s} {'error (N)':>10s} {'best fixed H':>13s} {'fixed calls':>12s} "
            f"{'adaptive calls':>15s} {'saving':>8s}"
        )
        for rtol, atol, e, calls, a, best in rows:
            if best is None:
                print(f"{rtol:>14g} {e:10.4g} {'none reaches it':>13s}")
                continue
            print(
                f"{rtol:>14g} {e:10.4g} {best[0]:13g} {best[2]:12d} {calls:15d} "
                f"{100 * (1 - calls / best[2]):7.0f}%"
            )
    fine = [
        (calls / best[2], rtol) for rtol, _, _, calls, _, best in rows if best and best[0] <= 2e-4
    ]
    worst = max(fine, default=(float("nan"), None))
    record.write(
        "adaptive_work_precision",
        f"Work-precision of the adaptive communication step, 0-{T:g} s",
        ["run", "max |dF_n| (N)", "doStep calls", "wall (s)", "best fixed step as accurate"],
        table,
        [
            record.Ratio(
                "adaptive / fixed doStep calls where the best fixed step is <= 0.2 ms, worst",
                worst[0],
                0.7,
                note="no tolerance needs a fixed step of 0.2 ms or less"
                if worst[1] is None
                else f"tol {worst[1]:g}",
            )
        ],
        args=args,
        notes="Gauss-Seidel, held inputs. Error: the maximum |F_n - F_n reference| over the run, "
        "the reference the monolithic run (LSODA, rtol 1e-8, rows every 0.1 ms). Work: doStep "
        "calls of both FMUs, rejected trials included. The best fixed step is the largest fixed "
        "step of the sweep at least as accurate. Adaptive runs: rtol = atol as listed, min step "
        "1e-5 s, max step 0.01 s.",
    )


if __name__ == "__main__":
    main()
