"""Test FMU: y' = u, integrated exactly for a held u (y += h u); no direct feedthrough.

Outputs also report its own time (t0 plus the sum of nothing: the last t + h) and its step count, so
tests can check the master's grid.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class TestIntegrator(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y0 = 1.0
        self.y = 1.0
        self.u = 0.0
        self.t = 0.0
        self.steps = 0.0
        self.last_h = 0.0
        self.register_variable(Real("y0", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, setter=self._set_y0))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        for name in ("y", "t", "steps", "last_h"):
            self.register_variable(Real(name, causality=Fmi2Causality.output))

    def _set_y0(self, value):
        self.y0 = self.y = value

    def setup_experiment(self, start_time, stop_time, tolerance):
        self.t = start_time

    def do_step(self, current_time, step_size):
        if current_time != self.t:
            self.log(f"currentCommunicationPoint {current_time!r} != own time {self.t!r}")
            return False
        self.y += step_size * self.u
        self.t = current_time + step_size
        self.steps += 1.0
        self.last_h = step_size
        return True
