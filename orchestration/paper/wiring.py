"""The paper's system: the plant and controller FMUs, their parameters from the scenario, and
their connections."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from orchestration.paper.connections import CONNECTIONS
from orchestration.paper.fmus import PAPER_FMUS
from orchestration.system.model import Connection, Instance, System

#: the adaptive step's default error control: the contact force and the tool position
ERROR_SIGNALS = ("plant.F_n", "plant.x_D", "plant.y_D", "plant.z_D")


def paper_system(
    fmu_dir: str | Path = "fmus",
    preset: str = "default",
    overrides: Mapping[str, Any] | None = None,
    build: bool = False,
    fmi_version: int = 2,
    stop_time: float | None = None,
) -> System:
    """The paper's system: instances ``plant`` and ``controller`` of the two FMUs, connected by name.

    ``fmu_dir`` is where ``RobotPlant.fmu`` and ``CooperativeController.fmu`` are (relative to the
    current folder). With ``build=True`` missing or stale ones are built there first (as
    ``robocosim run`` does); otherwise the system is only a description (a study fills in its own
    copies), and a missing FMU raises :class:`FmuFileError`, naming both ways to build it, where
    it is first read (``resolve()``, ``cosimulate``).

    ``fmi_version`` 3: the FMI 3.0 variants of the FMUs, in ``fmu_dir/fmi3/`` (``robocosim build``
    writes them there); the results are the same bit for bit.

    ``stop_time`` (s; default the path's duration) is only checked against the parameters (the
    plant's ``max_internal_step`` must resolve time over the run); the run sets its own.

    Parameters come from :class:`orchestration.paper.scenario.Scenario` (preset, overrides, and the plant's
    initial pose derived from the path start), so the names and values match the monolithic run.
    Overrides of variables that are not model parameters (e.g. ``plant.max_internal_step`` is one,
    an unconnected input is not) are passed to the FMUs as they are.
    """
    from orchestration.paper.fmus import ensure_fmus, fmu_folder
    from orchestration.paper.scenario import Scenario

    d = fmu_folder(fmu_dir, fmi_version)
    if build:
        ensure_fmus(d, fmi_version=fmi_version)
    overrides = dict(overrides or {})
    fmus = {f.instance: f for f in PAPER_FMUS.values()}
    model_sets = _model_parameters(overrides, fmus)
    sc = Scenario.paper(preset, model_sets, stop_time)
    values = {"plant": sc.plant, "controller": sc.controller}
    instances = []
    for name, fmu in fmus.items():
        defaults = fmu.parameter_set()().as_dict()
        changed = {k: v for k, v in values[name].as_dict().items() if v != defaults[k]}
        instances.append(Instance(name, d / fmu.file_name, changed))
    system = System(
        instances, [Connection(s, t) for s, t in CONNECTIONS], error_signals=list(ERROR_SIGNALS)
    )
    for k, v in overrides.items():
        if k not in model_sets:
            system.set(k, v)
    return system


def _model_parameters(overrides: dict[str, Any], fmus: dict) -> dict[str, Any]:
    """The overrides ("instance.name") of the models' parameters (the scenario's to set)."""
    known = {name: f.parameter_set().names() for name, f in fmus.items()}
    return {
        k: v
        for k, v in overrides.items()
        if k.partition(".")[2] in known.get(k.partition(".")[0], {})
    }
