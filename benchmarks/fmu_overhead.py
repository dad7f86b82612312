"""Cost of the FMI layer: each FMU's doStep through FMPy against the slave class called directly,
and the fixed overhead per FMI call, side by side in one run.

Both sides replay the same 2 s of recorded inputs (the closed loop at H = 1 ms), so they do the same
model work; their difference is FMI (ctypes, the pythonfmu wrapper, argument conversion).

    python benchmarks/fmu_overhead.py [--quick] [--measurements-dir DIR]

``--quick``: 200 steps, 1/100 of the calls per timing (a smoke run). The record goes to
``docs/measurements/fmu_overhead.md`` (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import ctypes
import tempfile
import time
import timeit
from pathlib import Path

import record
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2True

from controller_src import INPUT_NAMES
from orchestration.paper.sampled import run_sampled
from orchestration.paper.scenario import Scenario

N_STEPS = 2000
H = 1e-3
CALLS = 20000  # calls per timing in per_call


class Fmpy:
    def __init__(self, path: Path, name: str, unzip_root: str) -> None:
        """``unzip_root``: the benchmark's temporary folder (FMPy's own unzip folder would be left
        behind in the system's temporary folder)."""
        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.outputs = [self.vr[v.name] for v in md.modelVariables if v.causality == "output"]
        self.fmu = FMU2Slave(
            guid=md.guid,
            unzipDirectory=extract(str(path), unzipdir=tempfile.mkdtemp(dir=unzip_root)),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()


class Direct:
    """The same slave class, instantiated and called in-process (no FMI)."""

    def __init__(self, cls) -> None:
        self.slave = cls(instance_name="direct", resources=None)
        self.vr = {v.name: v.value_reference for v in self.slave.vars.values()}
        self.outputs = [
            v.value_reference
            for v in self.slave.vars.values()
            if v.causality is not None and v.causality.name == "output"
        ]
        self.slave.setup_experiment(0.0, None, None)
        self.slave.enter_initialization_mode()
        self.slave.exit_initialization_mode()


def replay_fmpy(o: Fmpy, names, series) -> float:
    vrs = [o.vr[n] for n in names]
    t0 = time.perf_counter()
    for k in range(N_STEPS):
        o.fmu.setReal(vrs, series[k])
        o.fmu.doStep(k * H, H)
    return (time.perf_counter() - t0) / N_STEPS * 1e6


def replay_direct(o: Direct, names, series) -> float:
    vrs = [o.vr[n] for n in names]
    s = o.slave
    t0 = time.perf_counter()
    for k in range(N_STEPS):
        s.set_real(vrs, series[k])
        s.do_step(k * H, H)
    return (time.perf_counter() - t0) / N_STEPS * 1e6


def per_call(fn, n=None) -> float:
    n = CALLS if n is None else max(1, n * CALLS // 20000)
    return min(timeit.repeat(fn, number=n, repeat=5)) / n * 1e6


def main() -> None:
    global N_STEPS, CALLS
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    record.add_options(ap)
    args = ap.parse_args()
    record.check_quick(args)
    if args.quick:
        N_STEPS, CALLS = 200, 200
    from orchestration.paper.adapters.CooperativeController import CooperativeController
    from orchestration.paper.adapters.RobotPlant import RobotPlant

    rec = run_sampled(Scenario.paper(), H, stop_time=N_STEPS * H)
    u = [[float(row[f"controller.u{i}"]) for i in (1, 2, 3)] for row in rec[:N_STEPS]]
    m = [[float(row[f"plant.{n}"]) for n in INPUT_NAMES] for row in rec[1 : N_STEPS + 1]]
    with tempfile.TemporaryDirectory() as d:
        fmu_dir = record.paper_fmus(d)
        fmus = {name: fmu_dir / f"{name}.fmu" for name in record.PAPER_FMUS}
        rows = []
        for label, path, cls, names, series in (
            ("RobotPlant", fmus["RobotPlant"], RobotPlant, ["u1", "u2", "u3"], u),
            (
                "CooperativeController",
                fmus["CooperativeController"],
                CooperativeController,
                list(INPUT_NAMES),
                m,
            ),
        ):
            f_us, d_us = [], []
            for _ in range(3):  # interleaved, best of three: the machine is shared and noisy
                fo, do = Fmpy(path, label, d), Direct(cls)
                f_us.append(replay_fmpy(fo, names, series))
                d_us.append(replay_direct(do, names, series))
                same = fo.fmu.getReal(fo.outputs) == do.slave.get_real(do.outputs)
                if not same:
                    raise RuntimeError(f"{label}: FMPy and direct replays differ")
                fo.fmu.terminate()
                fo.fmu.freeInstance()
            f_us, d_us = min(f_us), min(d_us)
            rows.append((f"{label}: setReal + doStep, FMPy", f_us))
            rows.append((f"{label}: set_real + do_step, slave class directly", d_us))
            rows.append((f"{label}: FMI overhead per step (difference)", f_us - d_us))
        # fixed cost per FMI call on the plant (state unchanged between calls)
        f = Fmpy(fmus["RobotPlant"], "calls", d)
        dr = Direct(RobotPlant)
        one = [f.vr["x_D"]]
        arr1 = (ctypes.c_uint * 1)(*one)
        val1 = (ctypes.c_double * 1)()
        outs = f.outputs
        arr18 = (ctypes.c_uint * len(outs))(*outs)
        val18 = (ctypes.c_double * len(outs))()
        comp = f.fmu.component
        get_raw = f.fmu.fmi2GetReal
        # the master's calls: a pointer without declared argument types, ctypes-typed arguments
        get_bare = f.fmu.dll["fmi2GetReal"]
        comp_ptr, n1, n18 = ctypes.c_void_p(comp), ctypes.c_size_t(1), ctypes.c_size_t(len(outs))
        rows += [
            ("getReal, 1 value, FMPy method", per_call(lambda: f.fmu.getReal(one))),
            (
                "getReal, 1 value, raw fmi2GetReal, preallocated",
                per_call(lambda: get_raw(comp, arr1, 1, val1)),
            ),
            (
                "getReal, 1 value, unprototyped fmi2GetReal (the master's call)",
                per_call(lambda: get_bare(comp_ptr, arr1, n1, val1)),
            ),
            ("get_real, 1 value, slave class directly", per_call(lambda: dr.slave.get_real(one))),
            ("getReal, 18 values, FMPy method", per_call(lambda: f.fmu.getReal(outs))),
            (
                "getReal, 18 values, raw fmi2GetReal, preallocated",
                per_call(lambda: get_raw(comp, arr18, len(outs), val18)),
            ),
            (
                "getReal, 18 values, unprototyped fmi2GetReal (the master's call)",
                per_call(lambda: get_bare(comp_ptr, arr18, n18, val18)),
            ),
            (
                "get_real, 18 values, slave class directly",
                per_call(lambda: dr.slave.get_real(outs)),
            ),
        ]
        step_raw = f.fmu.fmi2DoStep
        t = [0.0]

        def raw_step():
            step_raw(comp, t[0], 1e-6, fmi2True)
            t[0] += 1e-6  # benchmark only: the time value does not matter here

        rows.append(
            ("doStep of 1 us (one plant sub-step), raw fmi2DoStep", per_call(raw_step, 5000))
        )
    print(f"{'item':64s} {'us':>9s}")
    for k, v in rows:
        print(f"{k:64s} {v:9.2f}")
    us = dict(rows)
    ratios = [
        record.Ratio(
            f"{label}: setReal + doStep through FMPy / slave class directly",
            us[f"{label}: setReal + doStep, FMPy"]
            / us[f"{label}: set_real + do_step, slave class directly"],
        )
        for label in ("RobotPlant", "CooperativeController")
    ]
    ratios.append(
        record.Ratio(
            "getReal of 18 values: the master's call / FMPy method",
            us["getReal, 18 values, unprototyped fmi2GetReal (the master's call)"]
            / us["getReal, 18 values, FMPy method"],
        )
    )
    record.write(
        "fmu_overhead",
        "Cost of the FMI layer: FMPy against the slave classes called directly",
        ["item", "us"],
        [[k, v] for k, v in rows],
        ratios,
        args=args,
        notes=f"Both sides replay the same {N_STEPS * H:g} s of recorded inputs (the closed loop "
        "at H = 1 ms), best of 3 interleaved; per-call costs are the best of 5 timings of "
        f"{CALLS} calls. The difference is FMI (ctypes, the FMU binary, argument conversion).",
    )


if __name__ == "__main__":
    main()
