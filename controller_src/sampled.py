"""The controller as a sampled (discrete-time) system over communication steps.

Rule of one step [t, t + H] with the measurements m held (zero-order hold):

    w(t + H) = w(t) + H * g(t + H, w(t), m)                (explicit in w, inputs sampled at t + H)
    outputs(t + H) = law(t + H, w(t + H), m)

where g is the adaptation law (Eqs. 29-30). The errors, the reference and the hidden layers depend only
on (t + H, m), so one evaluation of the law serves both lines. If the measurements change after a step
(a master sets new inputs before reading the outputs), the outputs are recomputed for them: the
controller has direct feedthrough from every measurement to every output.
"""

from __future__ import annotations

from controller_src.law import ControllerOutputs, CooperativeController

__all__ = ["SampledController"]


class SampledController:
    """State (time, weights, held measurements, cached outputs) of the sampled controller."""

    def __init__(self, controller: CooperativeController, measurements, t0: float = 0.0) -> None:
        self.controller = controller
        self.time = float(t0)
        self.weights = list(controller.initial_state())
        self.measurements = tuple(measurements)
        self._outputs: ControllerOutputs | None = None

    def set_measurements(self, m) -> None:
        m = tuple(m)
        if m != self.measurements:
            self.measurements = m
            self._outputs = None

    def outputs(self) -> ControllerOutputs:
        if self._outputs is None:
            self._outputs = self.controller.evaluate(self.time, self.weights, self.measurements)[0]
        return self._outputs

    def step(self, t: float, H: float) -> None:
        """Advance from ``t`` (must equal the current time) to ``t + H``."""
        t1 = t + H
        out, _, w = self.controller.evaluate(t1, self.weights, self.measurements, H)
        self.weights = w
        self.time = t1
        self._outputs = out

    def step_with(self, t: float, H: float, m) -> ControllerOutputs:
        """``set_measurements(m)``, ``step(t, H)`` and the new outputs, in one call (the
        measurements are not compared: the step computes the outputs for them anyway)."""
        self.measurements = tuple(m)
        self.step(t, H)
        return self.outputs()  # the step computed them

    def get_state(self):
        return (self.time, tuple(self.weights), self.measurements, self._outputs)

    def set_state(self, state) -> None:
        self.time, w, self.measurements, self._outputs = state
        self.weights = list(w)
