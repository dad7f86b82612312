"""Robot arm (paper Fig. 4) on a compliant, uneven surface with friction: model and integrator.

Plain Python floats only (no NumPy/SciPy at run time), so the same code runs in the monolithic
reference, in the tests and inside the RobotPlant FMU in any FMI host. The public names below are
imported on first use (PEP 562): ``from plant_src.parameters import ...`` loads that module only.
"""

from importlib import import_module

_LAZY = {
    "ROS2": "integrator",
    "ROS34PW2": "integrator",
    "RosenbrockIntegrator": "integrator",
    "substep_count": "integrator",
    "Geometry": "kinematics",
    "ReachError": "kinematics",
    "forward": "kinematics",
    "forward_and_jacobian": "kinematics",
    "inverse": "kinematics",
    "jacobian": "kinematics",
    "OUTPUT_NAMES": "model",
    "STATE_NAMES": "model",
    "PlantOutputs": "model",
    "PlantParameters": "model",
    "RobotPlant": "model",
    "Parameter": "parameters",
    "ParameterError": "parameters",
    "ParameterSet": "parameters",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'plant_src' has no attribute '{name}'")
    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
