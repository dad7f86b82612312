"""Export the paper's two FMUs for another tool (FMPy, libcosim, OMSimulator, a C host).

Writes into OUTPUT (default ``exported/``):

* ``RobotPlant.fmu`` and ``CooperativeController.fmu`` (FMI 2.0 co-simulation, Linux x86-64);
* ``README.md``, generated from their model descriptions (every variable with its unit);
* ``RobotPlant_input.csv`` and ``CooperativeController_input.csv``: inputs recorded from a closed-loop
  run, to drive each FMU on its own;
* ``paper.ssp``: the coupled system as an SSP 1.0 archive (FMUs and connections inside), which
  libcosim and OMSimulator import.

It then checks the export the way another tool would see it: FMPy alone (no robocosim code) runs the
plant FMU open loop from its input file.

    python examples/export_fmus.py [OUTPUT] [--stop-time S]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import fmpy
import numpy as np

from orchestration import export_ssp, paper_system
from orchestration.paper.fmu_docs import fmus_readme, write_examples
from orchestration.paper.fmus import build_fmus


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("output", nargs="?", default="exported", type=Path)
    ap.add_argument("--stop-time", type=float, default=2.0, help="of the input files, s")
    args = ap.parse_args(argv)
    out = args.output

    fmus = build_fmus(out)  # compiles each FMU's C binary (needs gcc), about 5 s
    (out / "README.md").write_text(fmus_readme(out))
    inputs = write_examples(out, stop_time=args.stop_time)
    ssp = export_ssp(paper_system(out), out / "paper.ssp", name="paper")
    for path in [*fmus.values(), out / "README.md", *inputs, ssp]:
        print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB)")

    # what another tool does with it: FMPy drives the plant with the recorded joint moments
    plant = fmus["RobotPlant"]
    u = np.genfromtxt(out / "RobotPlant_input.csv", delimiter=",", names=True)
    res = fmpy.simulate_fmu(
        str(plant),
        stop_time=args.stop_time,
        output_interval=1e-3,
        step_size=1e-3,
        input=u,
        output=["F_n", "z_D"],
    )
    print(
        f"FMPy ran {plant.name} open loop to {res['time'][-1]:g} s: "
        f"final F_n = {res['F_n'][-1]:.3f} N, z_D = {res['z_D'][-1] * 1e3:.3f} mm"
    )
    print("run them elsewhere, e.g.:")
    print(f"  fmpy simulate {plant} --input-file {out / 'RobotPlant_input.csv'} --stop-time 2")
    print(f"  cosim run {ssp}            # libcosim's command line")
    print(f"  OMSimulator {ssp}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
