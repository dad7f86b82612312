"""Linear spring and damper between a moving point and the origin:

    F = -(k x + c v).

Inputs x [m], v [m/s]; output F [N] (direct feedthrough: F at a communication point is computed
from the inputs set at that point); parameters k [N/m] (default 100), c [N s/m] (default 2).
Coupled to MassBody (m = 1 kg) it is the oscillator with omega = 10 rad/s and damping ratio 0.1.
Plain floats only: no NumPy in code an FMU runs (a host machine then needs no Python packages, and
floats are faster for a model this small).
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.default_experiment import DefaultExperiment


class SpringDamper(Fmi2Slave):
    author = "robocosim"
    description = "Spring-damper force F = -(k x + c v) (direct feedthrough)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = 100.0   # N/m
        self.c = 2.0     # N s/m
        self.x = 0.0     # m
        self.v = 0.0     # m/s
        self.register_variable(Real("k", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed,
                                    description="spring stiffness [N/m]"))
        self.register_variable(Real("c", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed,
                                    description="damping coefficient [N s/m]"))
        self.register_variable(Real("x", causality=Fmi2Causality.input,
                                    description="position [m]"))
        self.register_variable(Real("v", causality=Fmi2Causality.input,
                                    description="velocity [m/s]"))
        self.register_variable(Real("F", causality=Fmi2Causality.output,
                                    getter=lambda: -(self.k * self.x + self.c * self.v),
                                    description="force on the mass [N]"))

    def do_step(self, current_time, step_size):
        return True
