"""Small FMPy harness for the FMU tests: open an FMU (FMI 2.0 with a capturing logger, or FMI 3.0),
run the GS loop."""

from __future__ import annotations

import shutil
from fractions import Fraction

import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)


class Opened:
    """An instantiated FMU with name -> value reference maps and the messages it logged."""

    def __init__(self, path, instance_name: str) -> None:
        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.messages: list[tuple[int, str]] = []

        def logger(env, name, status, category, message):
            self.messages.append((status, message.decode(errors="replace")))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        # no fmpy.logging.addLoggerProxy: its proxy is process-global and delivers the messages of
        # every instance to the logger of the last one instantiated (measured here)
        self._cb = cb
        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=instance_name,
        )
        self.fmu.instantiate(loggingOn=True, callbacks=cb)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.inputs = [v.name for v in self.md.modelVariables if v.causality == "input"]

    def close(self) -> None:
        """Free the instance and remove the unzip folder."""
        if self.fmu is not None:
            self.fmu.freeInstance()
            self.fmu = None
        shutil.rmtree(self.dir, ignore_errors=True)

    def log_text(self) -> str:
        return "\n".join(m for _, m in self.messages)

    def get(self, names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def set(self, names, values):
        self.fmu.setReal([self.vr[n] for n in names], list(values))


class Opened3:
    """An instantiated FMI 3.0 FMU (FMPy) with name -> value reference map."""

    def __init__(self, path, instance_name: str) -> None:
        from fmpy.fmi3 import FMU3Slave

        md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU3Slave(
            guid=md.instantiationToken,
            unzipDirectory=self.dir,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=instance_name,
        )
        self.fmu.instantiate()

    def get(self, names):
        return self.fmu.getFloat64([self.vr[n] for n in names])

    def close(self) -> None:
        if self.fmu is not None:
            self.fmu.terminate()
            self.fmu.freeInstance()
            self.fmu = None
        shutil.rmtree(self.dir, ignore_errors=True)


def closed_loop(
    plant: Opened, controller: Opened, stop_time: float, step: Fraction, parameters=None
):
    """Gauss-Seidel loop through FMPy (plant first); rows (t, plant outputs, controller outputs)."""
    p, c = plant, controller
    for o in (p, c):
        o.fmu.setupExperiment(startTime=0.0, stopTime=stop_time)
        o.fmu.enterInitializationMode()
    meas = c.inputs
    moments = [n for n in p.inputs if n in c.outputs]  # u1..u3 (not the rate ports)

    def exchange():
        yp = p.get(p.outputs)
        c.set(meas, [yp[p.outputs.index(n)] for n in meas])
        yc = c.get(c.outputs)
        p.set(moments, [yc[c.outputs.index(n)] for n in moments])
        return yp, yc

    yp, yc = exchange()
    for o in (p, c):
        o.fmu.exitInitializationMode()
    rows = [[0.0, *yp, *yc]]
    for n in range(round(Fraction(stop_time) / step)):
        t = float(n * step)
        h = float((n + 1) * step) - t
        p.fmu.doStep(t, h)
        yp = p.get(p.outputs)
        c.set(meas, [yp[p.outputs.index(n_)] for n_ in meas])
        c.fmu.doStep(t, h)
        yc = c.get(c.outputs)
        p.set(moments, [yc[c.outputs.index(n_)] for n_ in moments])
        rows.append([float((n + 1) * step), *yp, *yc])
    return np.array(rows)
