"""Test FMU: y = k u (direct feedthrough); do_step only counts."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class TestGain(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = 2.0
        self.u = 0.0
        self.steps = 0.0
        self.register_variable(
            Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        )
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(
            Real("y", causality=Fmi2Causality.output, getter=lambda: self.k * self.u)
        )
        self.register_variable(Real("steps", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.steps += 1.0
        return True
