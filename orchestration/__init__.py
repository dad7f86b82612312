"""Orchestration of the robot plant and the cooperative controller: scenario, monolithic reference,
in-process sampled loop, metrics, figures and the ``robocosim`` command line."""

__version__ = "0.1.0"

from .master import CoSimError, CoSimResult, Scheme, cosimulate  # noqa: E402
from .monolithic import MonolithicResult, run_monolithic  # noqa: E402
from .scenario import Scenario  # noqa: E402
from .system import Connection, Instance, System, load_system, paper_system  # noqa: E402

__all__ = ["CoSimError", "CoSimResult", "Connection", "Instance", "MonolithicResult", "Scenario",
           "Scheme", "System", "cosimulate", "load_system", "paper_system", "run_monolithic"]
