"""Cooperative neural position/force controller (paper Eqs. 5-30): reference, RVFL networks, law.

Plain Python floats only (no NumPy/SciPy at run time). Uses the arm's kinematics from
``plant_src.kinematics`` (with its own, nominal geometry) and never the robot's dynamics. The public
names below are imported on first use (PEP 562).
"""

from importlib import import_module

_LAZY = {
    "INPUT_NAMES": "law",
    "OUTPUT_NAMES": "law",
    "ControllerOutputs": "law",
    "CooperativeController": "law",
    "Measurements": "law",
    "PRESETS": "parameters",
    "ControllerParameters": "parameters",
    "preset": "parameters",
    "Reference": "reference",
    "ReferenceGenerator": "reference",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'controller_src' has no attribute '{name}'")
    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
