"""pythonfmu adapter of the controller: FMI 2.0 co-simulation slave ``CooperativeController``.

No control law here: parameters, ports and equations come from ``controller_src`` (see its README).
Over a communication step [t, t + h] the measurements are held; the weights advance by the sampled
update of ``controller_src.sampled`` and the outputs are those at t + h. Outputs depend directly on
the inputs: set new measurements and the outputs are recomputed.
"""

from pythonfmu.default_experiment import DefaultExperiment

from controller_src.law import INPUT_PORTS, OUTPUT_PORTS, ControllerOutputs
from controller_src.law import CooperativeController as ControlLaw
from controller_src.parameters import ControllerParameters
from controller_src.sampled import SampledController
from orchestration.fmu_runtime.slave import ModelSlave


class CooperativeController(ModelSlave):
    """Cooperative neural position/force controller (Gierlak, Eqs. 5-30)."""

    PARAMETERS = ControllerParameters
    INPUTS = INPUT_PORTS
    OUTPUTS = OUTPUT_PORTS
    FEEDTHROUGH = True  # every output depends on every measurement
    description = (
        "Cooperative neural position/force controller: filtered errors, RVFL networks "
        "with online adaptation, robust term, interaction-force compensation"
    )
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=80.0, step_size=1e-3)

    def _build(self, params):
        self.sampled = SampledController(ControlLaw(params), self._inputs, self._start_time)

    def _step(self, t, h):
        return self.sampled.step_with(t, h, self._inputs)  # the new outputs

    def _output_values(self):
        self.sampled.set_measurements(self._inputs)
        return self.sampled.outputs()

    def _model_state(self):
        time, weights, measurements, outputs = self.sampled.get_state()
        return {
            "time": time,
            "weights": list(weights),
            "measurements": list(measurements),
            "outputs": None if outputs is None else list(outputs),
        }

    def _restore_model_state(self, state):
        out = state["outputs"]
        self.sampled.set_state(
            (
                state["time"],
                tuple(state["weights"]),
                tuple(state["measurements"]),
                None if out is None else ControllerOutputs(*out),
            )
        )
