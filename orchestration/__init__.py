"""FMI co-simulation of FMUs from Python: build, couple, run and study them.

Layers, each importing only those below it (checked by ``tests/test_layers.py``):

* ``cli``: the ``robocosim`` command line, one module per subcommand
* ``paper``, ``oscillator``: two system descriptions (the paper's robot and controller; a
  mass-spring test system with analytical results) with their reference runs and metrics
* ``study``: step-size sensitivity studies of any system
* ``output``: run folders and result files
* ``cosim``: the master: time grid, coupling plan, fixed-step and adaptive algorithms, recorder
* ``system``: system descriptions (Python, TOML/JSON, SSP) and their validation
* ``fmi``: building, inspecting and instantiating FMUs
* ``fmu_runtime``: what runs inside this project's FMUs (bundled into each of them)
* ``errors``: every exception, in one hierarchy

The public names below are imported on first use (PEP 562), so that a co-simulation does not pay
for importing SciPy (about 0.4 s), which only the monolithic reference needs; ``__version__`` is
read from the package metadata on first use.
"""

from importlib import import_module

_LAZY = {
    "CoSimError": "errors",
    "CoSimResult": "cosim.result",
    "Scheme": "cosim.plan",
    "cosimulate": "cosim.master",
    "cosimulate_adaptive": "cosim.adaptive",
    "MonolithicResult": "paper.monolithic",
    "run_monolithic": "paper.monolithic",
    "Scenario": "paper.scenario",
    "paper_system": "paper.wiring",
    "Connection": "system.model",
    "Instance": "system.model",
    "System": "system.model",
    "load_system": "system.files",
    "load_ssp": "system.ssp",
    "export_ssp": "system.ssp",
}

__all__ = sorted(_LAZY)


def _dist_info_version(distribution: str) -> str | None:
    """The version in the first ``<distribution>-*.dist-info`` on ``sys.path``, where
    :func:`importlib.metadata.version` would find it, read without importing
    :mod:`importlib.metadata` (about 0.1 s, a third of a 1-step run's own start-up); None for
    anything else (an egg-info, a zip on the path, no such folder)."""
    import os
    import re
    import sys

    def normalized(name: str) -> str:
        return re.sub(r"[-_.]+", "_", name).lower()

    wanted = normalized(distribution)
    for entry in sys.path:
        folder = entry or "."
        if not os.path.isdir(folder):
            if os.path.exists(folder):
                return None  # a zip archive on the path: importlib.metadata reads those
            continue
        try:
            names = os.listdir(folder)
        except OSError:
            continue
        for name in names:
            low = name.lower()
            if not low.endswith((".dist-info", ".egg-info")):
                continue
            if normalized(low.rpartition(".")[0].partition("-")[0]) != wanted:
                continue
            if not low.endswith(".dist-info"):
                return None  # an egg-info: left to importlib.metadata
            return _metadata_version(os.path.join(folder, name, "METADATA"))
    return None


def _metadata_version(path: str) -> str | None:
    """The ``Version`` header of the core metadata file ``path`` (None: unreadable, none)."""
    try:
        with open(path, encoding="utf-8") as f:
            for line in f:
                if not line.strip():
                    break
                key, _, value = line.partition(":")
                if key == "Version":
                    return value.strip()
    except OSError:
        pass
    return None


def installed_version(distribution: str) -> str | None:
    """The installed version of ``distribution`` (as :func:`importlib.metadata.version`, which
    is asked only when no plain dist-info folder answers), None when it is not installed."""
    found = _dist_info_version(distribution)
    if found is not None:
        return found
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(distribution)
    except PackageNotFoundError:
        return None


def _version() -> str:
    """The installed distribution's version (pyproject.toml is the one place it is written);
    from the source tree's pyproject.toml when the package is not installed."""
    found = installed_version("robocosim")
    if found is None:
        import tomllib
        from pathlib import Path

        pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
        found = tomllib.loads(pyproject.read_text())["project"]["version"]
    return found


def __getattr__(name: str):
    if name == "__version__":
        globals()[name] = value = _version()
        return value
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'orchestration' has no attribute '{name}'")
    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
