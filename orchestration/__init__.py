"""Orchestration of the robot plant and the cooperative controller: scenario, monolithic reference,
in-process sampled loop, metrics, figures and the ``robocosim`` command line."""

from .monolithic import MonolithicResult, run_monolithic
from .scenario import Scenario

__all__ = ["MonolithicResult", "Scenario", "run_monolithic"]
