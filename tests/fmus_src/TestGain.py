"""Test FMU: y = k u (direct feedthrough); do_step only counts."""
import sys

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

# pythonfmu 0.7 drops one reference to this dictionary per instantiation: hold one more each time
# the script runs (plant_src.fmi_support.pin_script_globals explains; not imported, to keep
# this FMU free of robocosim)
sys.__dict__.setdefault("_test_fmu_pinned_globals", []).append(globals())


class TestGain(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = 2.0
        self.u = 0.0
        self.steps = 0.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output, getter=lambda: self.k * self.u))
        self.register_variable(Real("steps", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.steps += 1.0
        return True
