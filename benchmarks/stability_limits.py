"""Stability limits of the co-simulated oscillator (MassBody + SpringDamper FMUs) against theory,
and a small step-size study of it written as a report (orchestration.study.report).

For each damping ratio zeta (m = 1 kg, k = 100 N/m, c = 2 zeta sqrt(k m)), scheme and
extrapolation order: the largest stable step by bisection over N = T/H (amplitude of x and v in
the last quarter of the run against the first), compared with the exact limit of the one-step map
(orchestration.oscillator.system.theoretical_limit) and the closed forms of docs/cosimulation.md 2.2
(Gauss-Seidel 2c/k, Jacobi (2/3)c/k, zero-order hold). Then, at the first zeta, a sweep of steps
x schemes x orders with the error against the exact continuous solution, into ``--output``.

    python benchmarks/stability_limits.py [--zeta 0.1 0.05] [--stop-time 20] [--output DIR]
                                          [--quick] [--measurements-dir DIR]

Ratio: the largest relative difference |estimate / exact - 1| over all configurations, target at
most 0.02 (twice the bisection's 1 %). ``--quick``: zeta 0.1, k = 0, 2 s, 3 steps in the sweep,
no signal plot (a smoke run). The record goes to ``docs/measurements/stability_limits.md``
(``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import record

from orchestration.cosim.master import cosimulate
from orchestration.errors import CoSimError
from orchestration.oscillator.system import (
    OSCILLATOR_SIGNALS,
    limit_formula,
    oscillator_system,
    theoretical_limit,
)
from orchestration.study.report import REQUIRED_KEYS, write_report
from orchestration.study.stability import assess_run, snap_step, stability_limit

M, K = 1.0, 100.0  # kg, N/m: omega = 10 rad/s
X0, V0 = 0.1, 0.0  # m, m/s


def exact_x(t: np.ndarray, c: float) -> np.ndarray:
    """Continuous solution x(t), m, of m x'' + c x' + k x = 0 (underdamped)."""
    w = math.sqrt(K / M)
    z = c / (2 * math.sqrt(K * M))
    wd = w * math.sqrt(1 - z * z)
    return np.exp(-z * w * t) * (X0 * np.cos(wd * t) + (V0 + z * w * X0) / wd * np.sin(wd * t))


def run(system, h, scheme, k, stop):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "extrapolated in a loop with feedthrough"
        t0 = time.perf_counter()
        try:
            r = cosimulate(
                system,
                h,
                scheme,
                stop_time=stop,
                extrapolation=k,
                record=list(OSCILLATOR_SIGNALS) + ["spring.F"],
            )
            err = None
        except CoSimError as exc:
            r, err = exc.result, str(exc)
        wall = time.perf_counter() - t0
    v = assess_run(r.signals, OSCILLATOR_SIGNALS, stop_time=stop, error=err)
    return r, v, wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--zeta", type=float, nargs="+", default=[0.1, 0.05])
    ap.add_argument("--stop-time", type=float, default=20.0, help="s (default 20)")
    ap.add_argument("--orders", type=int, nargs="+", default=[0, 1])
    ap.add_argument(
        "--output",
        type=Path,
        default=None,
        help="report folder (default: a temporary one, removed)",
    )
    record.add_options(ap)
    args = ap.parse_args()
    record.check_quick(args)
    if args.quick:
        args.zeta, args.orders, args.stop_time = [0.1], [0], 2.0
    T = args.stop_time
    with tempfile.TemporaryDirectory() as tmp:
        fmu_dir = Path(tmp) / "fmus"
        print(
            f"{'zeta':>5} {'scheme':>12} {'k':>2} {'largest stable':>15} {'smallest unst.':>15}"
            f" {'exact':>10} {'vs exact':>9} {'formula':>9} {'vs formula':>10} {'runs':>4}"
            f" {'wall':>6}"
        )
        limits, table = [], []
        for zeta in args.zeta:
            c = 2 * zeta * math.sqrt(K * M)
            system = oscillator_system(fmu_dir, M, K, c, X0, V0, stop_time=T)
            for scheme in ("gauss-seidel", "jacobi"):
                for k in args.orders:
                    exact = theoretical_limit(scheme, M, K, c, extrapolation=k)
                    t0 = time.perf_counter()
                    lim = stability_limit(
                        lambda h: (lambda v: (v.stable, v.reason))(run(system, h, scheme, k, T)[1]),
                        0.0,
                        T,
                        exact / 4,
                        min(exact * 2, T / 20),
                        rel_tol=0.01,
                        label=f"{scheme} k={k}"
                        + (f", zeta={zeta:g}" if len(args.zeta) > 1 else ""),
                        scheme=scheme,
                        extrapolation=k,
                        theory=exact,
                    )
                    wall = time.perf_counter() - t0
                    a, b = lim.bracket
                    formula = limit_formula(scheme, K, c) if k == 0 else math.nan
                    vs_formula = (
                        f"{formula:9.4g} {100 * (lim.estimate - formula) / formula:+9.2f}%"
                        if k == 0
                        else f"{'-':>9} {'-':>10}"
                    )
                    print(
                        f"{zeta:5.3g} {scheme:>12} {k:2d} {a:15.6g} {b:15.6g} {exact:10.6g} "
                        f"{100 * lim.relative_difference():+8.2f}% {vs_formula} "
                        f"{len(lim.evaluations):4d} {wall:5.1f}s",
                        flush=True,
                    )
                    if zeta == args.zeta[0]:
                        limits.append(lim)
                    table.append(
                        [zeta, scheme, k, a, b, exact, lim.relative_difference()]
                        + [formula if k == 0 else "-", len(lim.evaluations)]
                    )

        # a sweep at the first zeta, judged and measured against the exact solution
        zeta = args.zeta[0]
        c = 2 * zeta * math.sqrt(K * M)
        system = oscillator_system(fmu_dir, M, K, c, X0, V0, stop_time=T)
        steps = sorted(
            {snap_step(0.0, T, h) for h in np.geomspace(1e-3, 0.05, 3 if args.quick else 8)}
        )
        rows, signals = [], {}
        for scheme in ("gauss-seidel", "jacobi"):
            for k in args.orders:
                for h in steps:
                    r, v, wall = run(system, h, scheme, k, T)
                    s = r.signals
                    dx = s["mass.x"] - exact_x(s["time"], c)
                    row = {key: math.nan for key in REQUIRED_KEYS}
                    rid = f"{scheme[0]}{k}-{h}"
                    row.update(
                        run_id=rid,
                        scheme=scheme,
                        step=float(h),
                        step_exact=str(h),
                        extrapolation=k,
                        params={},
                        status=v.status,
                        reason=v.reason,
                        fail_time=v.time,
                        do_step_calls=sum(r.metadata["do_step_calls"].values()),
                        wall_time_s=wall,
                        real_time_factor=T / wall,
                        ref_max_position_diff=float(np.max(np.abs(dx))),
                        ref_rms_position_diff=float(np.sqrt(np.mean(dx**2))),
                    )
                    rows.append(row)
                    if scheme == "gauss-seidel" and k == 0 and h in steps[-3:]:
                        signals[rid] = s
        out = args.output or Path(tmp) / "report"
        config = {
            "name": f"oscillator, zeta = {zeta:g} (m = {M:g} kg, k = {K:g} N/m, c = {c:g} N s/m)",
            "steps": [str(h) for h in steps],
            "schemes": ["gauss-seidel", "jacobi"],
            "extrapolation": list(args.orders),
            "params": {},
            "stop_time": T,
            "reference": "exact continuous solution",
            "report": {"signals": ["mass.x", "spring.F"]},
        }
        paths = write_report(out, rows, limits, config, None if args.quick else signals)
        print(f"\nreport: {', '.join(p.name for p in paths)} in {out}")
        if args.output is None:
            print((out / "report.md").read_text())
    worst = max(table, key=lambda r: abs(r[6]) if r[6] is not None else math.inf)
    record.write(
        "stability_limits",
        "Stability limits of the co-simulated oscillator against theory",
        [
            "zeta",
            "scheme",
            "extrapolation k",
            "largest stable (s)",
            "smallest unstable (s)",
            "exact (s)",
            "estimate / exact - 1",
            "closed form (s)",
            "runs",
        ],
        table,
        [
            record.Ratio(
                "largest |estimate / exact - 1| over the configurations",
                math.inf if worst[6] is None else abs(worst[6]),
                0.02,
                note=f"zeta {worst[0]:g}, {worst[1]}, k = {worst[2]}",
            )
        ],
        args=args,
        notes=f"Mass (m = {M:g} kg) and spring-damper (k = {K:g} N/m) FMUs over {T:g} s; the "
        "largest stable step by bisection over N = T/H (1 %), against the exact limit of the "
        "one-step map and the closed forms of docs/cosimulation.md 2.2 (k = 0).",
    )


if __name__ == "__main__":
    main()
