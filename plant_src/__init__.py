"""Robot arm (paper Fig. 4) on a compliant, uneven surface with friction: model and integrator.

Plain Python floats only (no NumPy/SciPy at run time), so the same code runs in the monolithic
reference, in the tests and inside the RobotPlant FMU in any FMI host.
"""

from .integrator import ROS2, ROS34PW2, RosenbrockIntegrator, substep_count
from .kinematics import Geometry, ReachError, forward, forward_and_jacobian, inverse, jacobian
from .model import OUTPUT_NAMES, STATE_NAMES, PlantOutputs, PlantParameters, RobotPlant
from .parameters import Parameter, ParameterError, ParameterSet

__all__ = ["Geometry", "OUTPUT_NAMES", "Parameter", "ParameterError", "ParameterSet", "PlantOutputs",
           "PlantParameters", "ROS2", "ROS34PW2", "ReachError", "RobotPlant", "RosenbrockIntegrator",
           "STATE_NAMES", "forward", "forward_and_jacobian", "inverse", "jacobian", "substep_count"]
