"""Parameters and gain presets of the cooperative neural position/force controller.

The controller knows only the robot's kinematics (its own copy, default = the plant's) and a NOMINAL
surface (height ``z_nom``, stiffness ``Ke_nom``); never the robot's dynamics or the true surface.

Presets (``PRESETS``):

* ``default`` (docs/model.md 5.3): Table 1 with K_Dtau, Gamma_tau and Gamma_n raised 100-fold,
  network inputs normalised to O(1), desired velocities as network inputs, input weights
  uniform on [-1, 1], path start angle 0.2 rad. These are the parameter defaults.
* ``paper-table1``: Table 1 exactly (K_Dtau = 1 kg/s, Gamma_tau = 5 I, Gamma_n = 0.003 I), everything
  else as ``default``. On this (assumed) robot the soft gains cannot hold the arm against gravity
  once -lambda cancels the surface's support: the arm falls through the elbow singularity.
"""

from __future__ import annotations

import math

from plant_src.parameters import Parameter, ParameterError, ParameterSet

__all__ = ["ControllerParameters", "PRESETS", "preset", "VELOCITY_DESIRED", "VELOCITY_MEASURED"]

VELOCITY_DESIRED = 0
VELOCITY_MEASURED = 1

_P = Parameter
CONTROLLER_SPECS: tuple[Parameter, ...] = (
    # the controller's own kinematic model (defaults = plant geometry)
    _P("d1", 0.349, "m", "controller's model of O0E", "finite"),
    _P("l1", 0.016, "m", "controller's model of EA", "nonnegative"),
    _P("l2", 0.221, "m", "controller's model of AB", "positive"),
    _P("l3", 0.221, "m", "controller's model of BC", "positive"),
    _P("d5", 0.145, "m", "controller's model of CD", "nonnegative"),
    # nominal surface (theoretical constraints)
    _P("z_nom", 0.10, "m", "nominal surface height; c_n_nom = -z_nom (Eq. 7)"),
    _P(
        "Ke_nom",
        1.0e4,
        "N/m",
        "nominal stiffness used in delta_0 = F_end/Ke_nom (Eq. 7)",
        "positive",
    ),
    # desired path: circle, cosine-blended trapezoidal time law (docs/model.md 4)
    _P("path_cx", 0.35, "m", "x of the centre of the circular path"),
    _P("path_cy", 0.0, "m", "y of the centre of the circular path"),
    _P("path_radius", 0.15, "m", "radius R of the circular path", "positive"),
    _P("path_theta0", 0.2, "rad", "start angle of the path on the circle (counter-clockwise)"),
    _P("path_duration", 80.0, "s", "duration T of one full circle", "positive"),
    _P("path_v_max", 0.012, "m/s", "plateau speed of the time law", "positive"),
    # desired normal force
    _P("F_max", 10.0, "N", "desired normal force after the ramp", "positive"),
    _P("force_ramp_time", 2.0, "s", "duration t_F of the cosine ramp of F_d", "positive"),
    # gains (Table 1; default preset raises K_Dtau, Gamma_tau, Gamma_n 100-fold)
    _P("K_Dtau1", 100.0, "kg/s", "PD gain K_Dtau1 (Eq. 15; Table 1: 1)", "positive"),
    _P("K_Dtau2", 100.0, "kg/s", "PD gain K_Dtau2 (Eq. 15; Table 1: 1)", "positive"),
    _P("K_Dn", 0.002, "s", "PD gain K_Dn (Eq. 15; Table 1)", "positive", assumed=False),
    _P(
        "Lambda_tau1",
        3.0,
        "1/s",
        "filter gain Lambda_tau1 (Eq. 9; Table 1)",
        "positive",
        assumed=False,
    ),
    _P(
        "Lambda_tau2",
        3.0,
        "1/s",
        "filter gain Lambda_tau2 (Eq. 9; Table 1)",
        "positive",
        assumed=False,
    ),
    _P("Lambda_n", 3.5, "1/s", "filter gain Lambda_n (Eq. 10; Table 1)", "positive", assumed=False),
    _P(
        "k_tau1",
        0.1,
        "1",
        "e-modification gain k_tau1 (Eq. 29; Table 1)",
        "nonnegative",
        assumed=False,
    ),
    _P(
        "k_tau2",
        0.1,
        "1",
        "e-modification gain k_tau2 (Eq. 29; Table 1)",
        "nonnegative",
        assumed=False,
    ),
    _P("k_n", 0.1, "1", "e-modification gain k_n (Eq. 30; Table 1)", "nonnegative", assumed=False),
    _P("K_tau", 1e-4, "N", "robust gain K_tau (Eq. 25; Table 1)", "nonnegative", assumed=False),
    _P("K_n", 1e-5, "N", "robust gain K_n (Eq. 26; Table 1)", "nonnegative", assumed=False),
    _P(
        "eps_robust_tau", 1e-5, "m/s", "smoothing of s_tau/||s_tau|| as s/(||s|| + eps)", "positive"
    ),
    _P("eps_robust_n", 1e-3, "N/s", "smoothing of s_n/|s_n| as s/(|s| + eps)", "positive"),
    _P(
        "Gamma_tau1",
        500.0,
        "1",
        "adaptation gain Gamma_tau1 = g I (Eq. 29; Table 1: 5)",
        "positive",
    ),
    _P(
        "Gamma_tau2",
        500.0,
        "1",
        "adaptation gain Gamma_tau2 = g I (Eq. 29; Table 1: 5)",
        "positive",
    ),
    _P("Gamma_n", 0.3, "1", "adaptation gain Gamma_n = g I (Eq. 30; Table 1: 0.003)", "positive"),
    _P(
        "w_delta",
        1.0e4,
        "N/m",
        "cooperation gain w_delta (Eq. 10; Table 1)",
        "nonnegative",
        assumed=False,
    ),
    # RVFL networks (Eq. 17): 15 bipolar-sigmoid neurons each (paper), the rest assumed
    _P(
        "n_hidden",
        15,
        "1",
        "hidden neurons per network (paper: 15)",
        kind=int,
        minimum=1,
        maximum=1000,
        assumed=False,
    ),
    _P(
        "network_seed",
        0,
        "1",
        "seed of the fixed random input weights",
        kind=int,
        minimum=0,
        maximum=2**31 - 1,
    ),
    _P("input_weight_range", 1.0, "1", "input weights uniform on [-range, range]", "positive"),
    _P(
        "sigmoid_slope",
        2.0,
        "1",
        "beta of the bipolar sigmoid 2/(1+exp(-beta z)) - 1 = tanh(beta z/2)",
        "positive",
    ),
    _P(
        "velocity_inputs",
        VELOCITY_DESIRED,
        "1",
        "velocities fed to the tangential network: 0 = desired, 1 = measured",
        kind=int,
        minimum=0,
        maximum=1,
    ),
)


class ControllerParameters(ParameterSet):
    """All controller parameters; defaults = the ``default`` preset."""

    SPECS = CONTROLLER_SPECS
    OWNER = "controller"

    # the values, for type checkers: one attribute per declaration in SPECS, of its kind (tested)
    d1: float
    l1: float
    l2: float
    l3: float
    d5: float
    z_nom: float
    Ke_nom: float
    path_cx: float
    path_cy: float
    path_radius: float
    path_theta0: float
    path_duration: float
    path_v_max: float
    F_max: float
    force_ramp_time: float
    K_Dtau1: float
    K_Dtau2: float
    K_Dn: float
    Lambda_tau1: float
    Lambda_tau2: float
    Lambda_n: float
    k_tau1: float
    k_tau2: float
    k_n: float
    K_tau: float
    K_n: float
    eps_robust_tau: float
    eps_robust_n: float
    Gamma_tau1: float
    Gamma_tau2: float
    Gamma_n: float
    w_delta: float
    n_hidden: int
    network_seed: int
    input_weight_range: float
    sigmoid_slope: float
    velocity_inputs: int

    def _check_consistency(self) -> None:
        ta = self.ramp_time
        if not 0.0 < ta <= 0.5 * self.path_duration:
            raise ParameterError(
                f"controller parameters path_duration = {self.path_duration!r} s and path_v_max = "
                f"{self.path_v_max!r} m/s do not fit a circle of radius {self.path_radius!r} m: the "
                f"ramp time T - 2 pi R/v_max = {ta:.6g} s must lie in (0, T/2]",
                "path_v_max",
                self.path_v_max,
            )

    @property
    def path_length(self) -> float:
        return 2.0 * math.pi * self.path_radius

    @property
    def ramp_time(self) -> float:
        """t_a = T - L/v_max of the cosine-blended trapezoid, s."""
        return self.path_duration - self.path_length / self.path_v_max


PRESETS: dict[str, dict[str, float]] = {
    "default": {},
    "paper-table1": {
        "K_Dtau1": 1.0,
        "K_Dtau2": 1.0,
        "Gamma_tau1": 5.0,
        "Gamma_tau2": 5.0,
        "Gamma_n": 0.003,
    },
}


def preset(name: str) -> dict[str, float]:
    """Controller parameter values of preset ``name`` (a complete dict)."""
    try:
        changes = PRESETS[name]
    except KeyError:
        raise ParameterError(
            f"unknown preset '{name}' (known: {', '.join(PRESETS)})", "preset", name
        ) from None
    values = ControllerParameters().as_dict()
    values.update(changes)
    return values
