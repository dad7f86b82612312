"""Test FMU: the integrator y' = u whose do_step hangs (sleeps sleep_s seconds) when the step is
above hang_above or below hang_below, as an FMU that never returns."""

import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class TestSleeper(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.hang_above = 1e9
        self.hang_below = 0.0
        self.sleep_s = 600.0
        self.u = 0.0
        self.y = 1.0
        for name in ("hang_above", "hang_below", "sleep_s"):
            self.register_variable(
                Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
            )
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        if step_size > self.hang_above or step_size < self.hang_below:
            time.sleep(self.sleep_s)
        self.y += step_size * self.u
        return True
