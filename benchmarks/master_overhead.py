"""Master overhead, FMI overhead and real-time factor, measured side by side in one run.

Three loops run the same Gauss-Seidel co-simulation of the paper system (plant first, H = 1 ms,
every output recorded at every communication point into a preallocated array):

* ``master``: ``orchestration.cosimulate``;
* ``raw FMPy``: a hand-written loop making the same FMI calls on the library FMPy loaded, with
  preallocated arrays and the master's call mechanism (function pointers without declared argument
  types, arguments already of the exact ctypes types), the floor for any master on FMPy;
* ``in-process``: the same loop on the two slave classes called directly (no FMI at all).

Targets: master / raw FMPy <= 1.05 (the master's structure costs next to nothing over a
hand-written loop), master / in-process <= 1.5, real-time factor of the 80 s scenario >= 10.
The short loops run in interleaved rounds; the ratios are the medians of the ratios within a
round (robust to the machine's speed changing between rounds), beside the ratio of the best times.
With ``--full`` the 80 s scenario is run ``--repeat`` times and every run is
reported beside two gauges of the machine's speed measured just before it: the in-process loop and
one raw FMI call (3-4 us on a machine as fast as the issue's budget assumes).

    python benchmarks/master_overhead.py [--seconds 2] [--rounds 7] [--full [--repeat 3]]
                                         [--quick] [--measurements-dir DIR]

``--quick``: 1 round of 0.05 s, no 80 s runs (a smoke run). The record goes to
``docs/measurements/master_overhead.md`` (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import ctypes
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np
import record
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2True

from orchestration.cosim.master import cosimulate
from orchestration.paper.wiring import paper_system

H = 1e-3


def raw_fmpy_loop(fmu_dir: Path, seconds: float) -> float:
    """Wall time of the hand-written loop."""
    opened = {}
    for name, fname in (("plant", "RobotPlant"), ("controller", "CooperativeController")):
        path = fmu_dir / f"{fname}.fmu"
        md = read_model_description(str(path))
        f = FMU2Slave(
            guid=md.guid,
            unzipDirectory=extract(str(path)),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        f.instantiate(loggingOn=True)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        outs = [v.name for v in md.modelVariables if v.causality == "output"]
        ins = [v.name for v in md.modelVariables if v.causality == "input" and v.derivative is None]
        opened[name] = (f, vr, outs, ins)
    (p, pvr, pout, pin), (c, cvr, cout, cin) = opened["plant"], opened["controller"]
    fn = {k: (p.dll[k], c.dll[k]) for k in ("fmi2GetReal", "fmi2SetReal", "fmi2DoStep")}

    def arr(vrs, typ=ctypes.c_uint):
        return (typ * len(vrs))(*vrs)

    p_out_vr, c_out_vr = arr([pvr[n] for n in pout]), arr([cvr[n] for n in cout])
    c_in_vr, p_in_vr = arr([cvr[n] for n in cin]), arr([pvr[n] for n in pin])
    p_vals, c_vals = (ctypes.c_double * len(pout))(), (ctypes.c_double * len(cout))()
    c_in_vals, p_in_vals = (ctypes.c_double * len(cin))(), (ctypes.c_double * len(pin))()
    meas_idx = [pout.index(n) for n in cin]
    u_idx = [cout.index(n) for n in pin]
    for f in (p, c):
        f.setupExperiment(startTime=0.0, stopTime=seconds)
        f.enterInitializationMode()
    gp, gc = fn["fmi2GetReal"]
    sp, sc = fn["fmi2SetReal"]
    dp, dc = fn["fmi2DoStep"]
    pc, cc = ctypes.c_void_p(p.component), ctypes.c_void_p(c.component)
    n_pout, n_cout = ctypes.c_size_t(len(pout)), ctypes.c_size_t(len(cout))
    n_cin, n_pin = ctypes.c_size_t(len(cin)), ctypes.c_size_t(len(pin))
    t_, h_, true_ = ctypes.c_double(), ctypes.c_double(), ctypes.c_int(fmi2True)
    gp(pc, p_out_vr, n_pout, p_vals)
    c_in_vals[:] = [p_vals[i] for i in meas_idx]
    sc(cc, c_in_vr, n_cin, c_in_vals)
    gc(cc, c_out_vr, n_cout, c_vals)
    p_in_vals[:] = [c_vals[i] for i in u_idx]
    sp(pc, p_in_vr, n_pin, p_in_vals)
    for f in (p, c):
        f.exitInitializationMode()
    n = int(round(seconds / H))
    width = 1 + len(pout) + len(cout)
    data = np.empty((n + 1, width))
    flat = memoryview(data).cast("B").cast("d")  # rows copied buffer to buffer, as the master
    p_view = memoryview(p_vals).cast("B").cast("d")
    c_view = memoryview(c_vals).cast("B").cast("d")
    a, b = 1 + len(pout), width
    t0 = time.perf_counter()
    for k in range(n):
        t = k / 1000
        h = (k + 1) / 1000 - t
        t_.value = t
        h_.value = h
        if dp(pc, t_, h_, true_) > 1:
            raise RuntimeError("plant doStep failed")
        gp(pc, p_out_vr, n_pout, p_vals)
        pv = p_vals[:]
        c_in_vals[:] = [pv[i] for i in meas_idx]
        sc(cc, c_in_vr, n_cin, c_in_vals)
        if dc(cc, t_, h_, true_) > 1:
            raise RuntimeError("controller doStep failed")
        gc(cc, c_out_vr, n_cout, c_vals)
        cv = c_vals[:]
        p_in_vals[:] = [cv[i] for i in u_idx]
        sp(pc, p_in_vr, n_pin, p_in_vals)
        base = (k + 1) * width
        flat[base] = t + h
        flat[base + 1 : base + a] = p_view
        flat[base + a : base + b] = c_view
    wall = time.perf_counter() - t0
    for f in (p, c):
        f.terminate()
        f.freeInstance()
    return wall


def in_process_loop(seconds: float) -> float:
    """The same loop on the slave classes directly (no FMI)."""
    from orchestration.paper.adapters.CooperativeController import CooperativeController
    from orchestration.paper.adapters.RobotPlant import RobotPlant

    p = RobotPlant(instance_name="plant", resources=None)
    c = CooperativeController(instance_name="controller", resources=None)

    def refs(slave, causality):
        return [
            v.value_reference
            for v in slave.vars.values()
            if v.causality is not None and v.causality.name == causality
        ]

    p_out, c_out, c_in = refs(p, "output"), refs(c, "output"), refs(c, "input")
    p_in = [v for v in refs(p, "input") if p.vars[v].name in ("u1", "u2", "u3")]
    names_p = [p.vars[v].name for v in p_out]
    names_c = [c.vars[v].name for v in c_out]
    meas_idx = [names_p.index(c.vars[v].name) for v in c_in]
    u_idx = [names_c.index(p.vars[v].name) for v in p_in]
    for s in (p, c):
        s.setup_experiment(0.0, seconds, None)
        s.enter_initialization_mode()
    pv = p.get_real(p_out)
    c.set_real(c_in, [pv[i] for i in meas_idx])
    cv = c.get_real(c_out)
    p.set_real(p_in, [cv[i] for i in u_idx])
    for s in (p, c):
        s.exit_initialization_mode()
    n = int(round(seconds / H))
    data = np.empty((n + 1, 1 + len(p_out) + len(c_out)))
    t0 = time.perf_counter()
    for k in range(n):
        t = k / 1000
        h = (k + 1) / 1000 - t
        p.do_step(t, h)
        pv = p.get_real(p_out)
        c.set_real(c_in, [pv[i] for i in meas_idx])
        c.do_step(t, h)
        cv = c.get_real(c_out)
        p.set_real(p_in, [cv[i] for i in u_idx])
        data[k + 1] = [t + h, *pv, *cv]
    return time.perf_counter() - t0


def fmi_call_cost(fmu_dir: Path) -> float:
    """us per raw fmi2GetReal of the plant's 18 outputs through FMPy's prototyped function, a
    call of 3-4 us on a machine as fast as the issue's budget assumes (a gauge of the machine's
    speed)."""
    path = fmu_dir / "RobotPlant.fmu"
    md = read_model_description(str(path))
    f = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(str(path)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="gauge",
    )
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    vrs, vals = (ctypes.c_uint * len(outs))(*outs), (ctypes.c_double * len(outs))()
    get, comp, n = f._functions["fmi2GetReal"], f.component, len(outs)
    us = min(timeit.repeat(lambda: get(comp, vrs, n, vals), number=5000, repeat=3)) / 5000 * 1e6
    f.terminate()
    f.freeInstance()
    return us


def master_loop(fmu_dir: Path, seconds: float) -> tuple[float, dict]:
    """Wall time of the master's stepping loop (like the other two: without unzip/instantiate)."""
    r = cosimulate(paper_system(fmu_dir), "0.001", "gauss-seidel", stop_time=seconds)
    return r.metadata["stepping_wall_time_s"], r.metadata


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated time of the short loops")
    ap.add_argument("--rounds", type=int, default=7, help="interleaved rounds of the three loops")
    ap.add_argument("--full", action="store_true", help="also run the full 80 s scenario")
    ap.add_argument("--repeat", type=int, default=3, help="--full: number of 80 s runs")
    record.add_options(ap)
    args = ap.parse_args()
    record.check_quick(args)
    if args.quick:
        args.seconds, args.rounds, args.full = 0.05, 1, False
    with tempfile.TemporaryDirectory() as d:
        fmu_dir = record.paper_fmus(d)
        loops = {
            "master": lambda: master_loop(fmu_dir, args.seconds)[0],
            "raw FMPy": lambda: raw_fmpy_loop(fmu_dir, args.seconds),
            "in-process": lambda: in_process_loop(args.seconds),
        }
        names = list(loops)
        walls = {k: [] for k in names}
        for r in range(args.rounds):  # rotated order: no loop always runs first
            for k in names[r % 3 :] + names[: r % 3]:
                walls[k].append(loops[k]())
        steps = args.seconds / H
        us = {k: min(v) / steps * 1e6 for k, v in walls.items()}
        # the ratio within each round (loops seconds apart) is robust to the machine's speed
        # changing between rounds; its median is the figure to compare with the targets
        r_raw = float(np.median([m / w for m, w in zip(walls["master"], walls["raw FMPy"])]))
        r_in = float(np.median([m / w for m, w in zip(walls["master"], walls["in-process"])]))
        print(
            f"Gauss-Seidel, H = 1 ms, {args.seconds:g} s simulated, all outputs recorded "
            f"({args.rounds} interleaved rounds)"
        )
        for k, v in us.items():
            print(
                f"  {k:12s} {v:8.1f} us per macro step (best)   real-time factor {1e6 * H / v:6.2f}"
            )
        print(
            f"  master / raw FMPy   = {r_raw:.3f} (median over rounds; of the bests "
            f"{us['master'] / us['raw FMPy']:.3f})   target <= 1.05"
        )
        print(
            f"  master / in-process = {r_in:.3f} (median over rounds; of the bests "
            f"{us['master'] / us['in-process']:.3f})   target <= 1.5"
        )
        factors, full_rows = [], []
        if args.full:
            print(
                "full 80 s scenario (wall time in all: unzip, instantiate, run, free), target "
                "real-time factor >= 10:"
            )
            for i in range(args.repeat):
                # the machine's speed just before: the in-process loop (models and adapters,
                # no FMI) and one raw FMI call (3-4 us at the budget's speed)
                speed = in_process_loop(2.0) / 2.0 * 1e3
                call = fmi_call_cost(fmu_dir)
                _, meta = master_loop(fmu_dir, 80.0)
                factors.append(meta["real_time_factor"])
                full_rows.append(
                    [i + 1, meta["wall_time_s"], meta["real_time_factor"], speed, call]
                )
                print(
                    f"  run {i + 1}: {meta['wall_time_s']:5.2f} s wall, real-time factor "
                    f"{meta['real_time_factor']:6.2f}   (just before: in-process loop "
                    f"{speed:.1f} us per step, raw fmi2GetReal of 18 values {call:.2f} us)"
                )
            print(
                f"  real-time factor: best {max(factors):.2f}, median "
                f"{float(np.median(factors)):.2f}, worst {min(factors):.2f}"
            )
        report(args, us, r_raw, r_in, factors, full_rows)


def report(args, us, r_raw, r_in, factors, full_rows) -> None:
    """Write docs/measurements/master_overhead.md and .json."""
    rows = [
        [f"{k}, {args.seconds:g} s loop", f"{v:.1f} us per macro step (best)", f"{1e6 * H / v:.2f}"]
        for k, v in us.items()
    ]
    rows += [
        [
            f"80 s run {i}",
            f"{wall:.2f} s wall (before it: in-process {sp:.1f} us/step, raw "
            f"fmi2GetReal of 18 values {call:.2f} us)",
            f"{rtf:.2f}",
        ]
        for i, wall, rtf, sp, call in full_rows
    ]
    ratios = [
        record.Ratio(
            "master / raw FMPy, median of the per-round ratios",
            r_raw,
            1.05,
            note=f"of the bests {us['master'] / us['raw FMPy']:.3f}",
        ),
        record.Ratio(
            "master / in-process, median of the per-round ratios",
            r_in,
            1.5,
            note=f"of the bests {us['master'] / us['in-process']:.3f}",
        ),
    ]
    if factors:
        ratios.append(
            record.Ratio(
                "real-time factor of the 80 s scenario, median of the runs",
                float(np.median(factors)),
                10.0,
                ">=",
                note=f"best {max(factors):.2f}, worst {min(factors):.2f}",
            )
        )
    record.write(
        "master_overhead",
        "Master overhead: the master against a raw FMPy loop and the in-process loop",
        ["loop", "time", "real-time factor"],
        rows,
        ratios,
        args=args,
        notes=f"Gauss-Seidel, H = 1 ms, {args.seconds:g} s simulated, all outputs recorded, "
        f"{args.rounds} rotated rounds. `raw FMPy`: a hand-written loop of the same FMI calls "
        "with the master's call mechanism (the floor for a master on FMPy); `in-process`: the "
        "slave classes called directly (no FMI)."
        + (
            " The 80 s runs' wall time includes unzip, instantiate and free."
            if full_rows
            else " Without `--full`: no 80 s runs."
        ),
    )


if __name__ == "__main__":
    main()
