"""Point mass m x'' = F, integrated exactly over each communication step for the polynomial force
F(s) = F + dF s + ddF s^2/2 (0 <= s <= h; dF = ddF = 0 is the zero-order hold):

    x(t + h) = x + v h + (F h^2/2 + dF h^3/6 + ddF h^4/24) / m,
    v(t + h) = v + (F h + dF h^2/2 + ddF h^3/6) / m.

Input F [N] and its input-rate ports dF [N/s], ddF [N/s^2] (declared as derivatives of F and dF
when the FMU is completed: orchestration.oscillator.system); outputs x [m], v [m/s]; parameters
m [kg] (default 1), x0 [m] (default 0.1), v0 [m/s] (default 0). No direct feedthrough: x and v at a
communication point do not depend on the inputs set at that point. Plain floats only: no NumPy in
code an FMU runs (a host machine then needs no Python packages), and floats are faster for a model
this small.
"""
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.default_experiment import DefaultExperiment


class MassBody(Fmi2Slave):
    author = "robocosim"
    description = "Point mass x'' = F/m, exact over a step for a polynomial force (no feedthrough)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.m = 1.0     # kg
        self.x0 = 0.1    # m
        self.v0 = 0.0    # m/s
        self.x = 0.1     # m
        self.v = 0.0     # m/s
        self.F = 0.0     # N
        self.dF = 0.0    # N/s
        self.ddF = 0.0   # N/s^2
        self.register_variable(Real("m", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed,
                                    description="mass [kg]"))
        self.register_variable(Real("x0", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, setter=self._set_x0,
                                    description="initial position [m]"))
        self.register_variable(Real("v0", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, setter=self._set_v0,
                                    description="initial velocity [m/s]"))
        self.register_variable(Real("F", causality=Fmi2Causality.input,
                                    description="force on the mass [N]"))
        self.register_variable(Real("dF", causality=Fmi2Causality.input,
                                    description="rate of the force over the step [N/s]"))
        self.register_variable(Real("ddF", causality=Fmi2Causality.input,
                                    description="second derivative of the force over the step "
                                                "[N/s^2]"))
        self.register_variable(Real("x", causality=Fmi2Causality.output,
                                    initial=Fmi2Initial.exact, description="position [m]"))
        self.register_variable(Real("v", causality=Fmi2Causality.output,
                                    initial=Fmi2Initial.exact, description="velocity [m/s]"))

    def _set_x0(self, value):
        self.x0 = self.x = float(value)

    def _set_v0(self, value):
        self.v0 = self.v = float(value)

    def do_step(self, current_time, step_size):
        if not self.m > 0.0:
            self.log(f"mass m = {self.m!r} kg must be > 0")
            return False
        h = step_size
        a = self.F / self.m      # m/s^2
        da = self.dF / self.m    # m/s^3
        dda = self.ddF / self.m  # m/s^4
        self.x += self.v * h + h * h * (0.5 * a + h * (da / 6.0 + h * dda / 24.0))
        self.v += h * (a + h * (0.5 * da + h * dda / 6.0))
        return True
