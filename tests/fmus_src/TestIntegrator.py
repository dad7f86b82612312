"""Test FMU: y' = u, integrated exactly over a step for a polynomial input
u(s) = u + du s + ddu s^2/2 (y += h u + h^2 du/2 + h^3 ddu/6); no direct feedthrough. du and ddu
are input-rate ports (the test declares them as derivatives in the model description).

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
        self.du = 0.0
        self.ddu = 0.0
        self.t = 0.0
        self.steps = 0.0
        self.last_h = 0.0
        self.register_variable(
            Real(
                "y0",
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                setter=self._set_y0,
            )
        )
        for name in ("u", "du", "ddu"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))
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
        h = step_size
        self.y += h * self.u + h * h * self.du / 2.0 + h * h * h * self.ddu / 6.0
        self.t = current_time + step_size
        self.steps += 1.0
        self.last_h = step_size
        return True
