"""Step-size sensitivity studies on the master's public API.

A study sweeps the communication step, the coupling scheme, the input extrapolation order and any
FMU parameter, each combination an independent co-simulation run in a worker process (locally, or
on a Dask cluster), judges each run (stable/diverged/failed), measures it (a study kind's own
metrics, distance from a reference, coupling defect and energy, observed order, cost), optionally
finds the largest stable step by bisection, and writes a study folder with a tidy CSV/JSON and a
report.

Entry points: :class:`StudyConfig` / :func:`load_config` (what to run), :func:`prepare` (build and
validate), :func:`run_study` (run and write), and ``robocosim study`` on the command line.

The names below are imported on first use (PEP 562), so that ``robocosim``, which registers the
``study`` subcommand from :mod:`orchestration.cli.study` on every start, does not import the study
engine (configuration, runner, metrics) unless it runs a study.
"""

from importlib import import_module

_LAZY = {
    "StudyConfig": "config",
    "load_config": "config",
    "StudyResult": "runner",
    "prepare": "runner",
    "run_study": "runner",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'orchestration.study' has no attribute '{name}'")
    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
