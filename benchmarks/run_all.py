"""Run every benchmark of the project in sequence (``make bench``)."""

import runpy
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
for name in (
    "model_cost.py",
    "fmu_overhead.py",
    "fmi3_cost.py",
    "master_overhead.py",
    "ssp_vs_fmpy.py",
    "integrator_accuracy.py",
    "study_parallel.py",
    "startup.py",
    "output_speed.py",
):
    print(f"\n===== {name} =====", flush=True)
    sys.argv = [name]
    runpy.run_path(str(HERE / name), run_name="__main__")
