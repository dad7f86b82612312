"""A minimal FMPy script (``benchmarks/startup.py`` times it): read both paper FMUs' model
descriptions, extract, instantiate, initialize, step each once by 1 ms, free, remove the folders.

    python benchmarks/fmpy_one_step.py FMU_DIR
"""

import shutil
import sys
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

opened = []
for name in ("RobotPlant", "CooperativeController"):
    path = str(Path(sys.argv[1]) / f"{name}.fmu")
    md = read_model_description(path)
    unzip = extract(path)
    fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=unzip,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=name,
    )
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0, stopTime=0.001)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    opened.append((fmu, unzip))
for fmu, _ in opened:
    fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.001)
for fmu, unzip in opened:
    fmu.terminate()
    fmu.freeInstance()
    shutil.rmtree(unzip, ignore_errors=True)
