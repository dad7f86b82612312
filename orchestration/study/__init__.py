"""Step-size sensitivity studies on the master's public API (issue 6).

A study sweeps the communication step, the coupling scheme, the input extrapolation order and any
FMU parameter, each combination an independent co-simulation run in a worker process (locally, or
on a Dask cluster), judges each run (stable/diverged/failed), measures it (tracking quality,
distance from a reference, coupling defect and energy, observed order, cost), optionally finds the
largest stable step by bisection, and writes a study folder with a tidy CSV/JSON and a report.

Entry points: :class:`StudyConfig` / :func:`load_config` (what to run), :func:`prepare` (build and
validate), :func:`run_study` (run and write), and ``robocosim study`` on the command line.
"""

from .config import StudyConfig, load_config
from .runner import StudyResult, prepare, run_study

__all__ = ["StudyConfig", "StudyResult", "load_config", "prepare", "run_study"]
