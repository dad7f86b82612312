"""Cooperative neural position/force controller (paper Eqs. 5-30): reference, RVFL networks, law.

Plain Python floats only (no NumPy/SciPy at run time). Uses the arm's kinematics from
``plant_src.kinematics`` (with its own, nominal geometry) and never the robot's dynamics.
"""

from .law import INPUT_NAMES, OUTPUT_NAMES, ControllerOutputs, CooperativeController, Measurements
from .parameters import PRESETS, ControllerParameters, preset
from .reference import Reference, ReferenceGenerator

__all__ = ["INPUT_NAMES", "OUTPUT_NAMES", "ControllerOutputs", "ControllerParameters",
           "CooperativeController", "Measurements", "PRESETS", "Reference", "ReferenceGenerator",
           "preset"]
