"""pythonfmu adapter of the robot plant: FMI 2.0 co-simulation slave ``RobotPlant``.

No physics here: parameters, ports and equations come from ``plant_src`` (see its README). Over a
communication step [t, t + h] the input moments u1..u3 are held and the state is advanced by the
plant's Rosenbrock-W integrator to exactly t + h.
"""

from pythonfmu.default_experiment import DefaultExperiment

from orchestration.fmu_runtime.slave import ModelSlave
from plant_src.integrator import RosenbrockIntegrator
from plant_src.model import INPUT_PORTS, OUTPUT_PORTS, PlantParameters
from plant_src.model import RobotPlant as PlantModel


class RobotPlant(ModelSlave):
    """3-DOF arm on a compliant, uneven surface with friction (Gierlak, Section 6)."""

    PARAMETERS = PlantParameters
    INPUTS = INPUT_PORTS
    OUTPUTS = OUTPUT_PORTS
    description = (
        "3-DOF arm (paper Fig. 4) on a compliant surface with a 1 mm depression and dry "
        "friction; inputs: joint moments; outputs: tool position, velocity, contact force"
    )
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=80.0, step_size=1e-3)

    def _build(self, params):
        self.model = PlantModel(params)
        self.integrator = RosenbrockIntegrator(self.model)
        self.time = self._start_time
        self.x = self.model.initial_state()

    def _step(self, t, h):
        ins = tuple(self._inputs)  # u1..u3, their rates, their second derivatives (extrapolation)
        self.x = self.integrator.advance(self.x, t, t + h, ins[0:3], ins[3:6], ins[6:9])
        self.time = t + h

    def _output_values(self):
        return self.model.outputs(self.time, self.x)

    def _model_state(self):
        return {
            "time": self.time,
            "x": list(self.x),
            "integrator": list(self.integrator.get_state()),
        }

    def _restore_model_state(self, state):
        self.time = state["time"]
        self.x = tuple(state["x"])
        h_next, taken, rejected = state["integrator"]
        self.integrator.set_state((h_next, int(taken), int(rejected)))
