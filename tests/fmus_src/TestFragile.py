"""Test FMU: y' = u, with faults to inject. The slave cannot be made (its constructor raises)
while the environment variable ROBOCOSIM_TEST_NO_SLAVE is set, so an fmi2Reset then fails; a step
with the input u = 13 raises inside do_step."""

import os

from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class TestFragile(Fmi2Slave):
    def __init__(self, **kwargs):
        if os.environ.get("ROBOCOSIM_TEST_NO_SLAVE"):
            raise RuntimeError("no slave (ROBOCOSIM_TEST_NO_SLAVE is set)")
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        if self.u == 13.0:
            raise ValueError("u = 13 breaks this step")
        self.y += step_size * self.u
        return True
