"""Orchestration of the robot plant and the cooperative controller: scenario, monolithic reference,
in-process sampled loop, metrics, figures and the ``robocosim`` command line.

The public names below are imported on first use (PEP 562), so that a co-simulation does not pay
for importing SciPy (about 0.4 s), which only the monolithic reference needs.
"""

from importlib import import_module

__version__ = "0.1.0"

_LAZY = {
    "CoSimError": "master", "CoSimResult": "master", "Scheme": "master", "cosimulate": "master",
    "MonolithicResult": "monolithic", "run_monolithic": "monolithic",
    "Scenario": "scenario",
    "Connection": "system", "Instance": "system", "System": "system", "load_system": "system",
    "paper_system": "system",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'orchestration' has no attribute '{name}'")
    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
