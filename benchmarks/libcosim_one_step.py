"""One 1 ms step of the paper system's two FMUs in libcosim (libcosimpy): the other side of
``benchmarks/startup.py``, run as a whole process.

Loads RobotPlant.fmu and CooperativeController.fmu from FMU_DIR, connects every controller input to
the plant output of the same name and the controller's u1..u3 to the plant's, takes one step and
prints the plant's F_n. It imports nothing of robocosim.

    python benchmarks/libcosim_one_step.py FMU_DIR
"""

import sys

from libcosimpy.CosimEnums import CosimVariableCausality
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave


def main(fmu_dir: str) -> int:
    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_step_size(1_000_000)  # 1 ms in ns
    plant = ex.add_local_slave(
        CosimLocalSlave(fmu_path=f"{fmu_dir}/RobotPlant.fmu", instance_name="plant")
    )
    ctrl = ex.add_local_slave(
        CosimLocalSlave(fmu_path=f"{fmu_dir}/CooperativeController.fmu", instance_name="controller")
    )
    if plant < 0 or ctrl < 0:
        print("libcosim_one_step: could not load the FMUs", file=sys.stderr)
        return 1

    def variables(index):
        return {v.name.decode(): v for v in ex.slave_variables(index)}

    pv, cv = variables(plant), variables(ctrl)
    inp, out = CosimVariableCausality.INPUT.value, CosimVariableCausality.OUTPUT.value
    pairs = [
        (plant, pv[n], ctrl, v)
        for n, v in cv.items()  # plant outputs -> controller inputs
        if v.causality == inp and n in pv and pv[n].causality == out
    ]
    pairs += [(ctrl, cv[n], plant, pv[n]) for n in ("u1", "u2", "u3")]  # torques -> plant
    for src, s, dst, d in pairs:
        if ex.connect_real_variables(src, s.reference, dst, d.reference) != 0:
            print(f"libcosim_one_step: cannot connect {s.name.decode()}", file=sys.stderr)
            return 1
    if len(pairs) != 13:
        print(
            f"libcosim_one_step: {len(pairs)} connections, the paper system has 13", file=sys.stderr
        )
        return 1
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer)
    if not ex.step(1):
        print("libcosim_one_step: the step failed", file=sys.stderr)
        return 1
    print(f"F_n(0.001 s) = {observer.last_real_values(plant, [pv['F_n'].reference])[0]!r}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print("usage: libcosim_one_step.py FMU_DIR", file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1]))
