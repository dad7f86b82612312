"""The paper's system: the plant and controller FMUs, their parameters from the scenario, and
their connections."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from orchestration.system.model import Connection, Instance, System


def paper_system(
    fmu_dir: str | Path = "fmus",
    preset: str = "default",
    overrides: Mapping[str, Any] | None = None,
    build: bool = False,
) -> System:
    """The paper's system: instances ``plant`` and ``controller`` of the two FMUs, connected by name.

    ``fmu_dir`` is where ``RobotPlant.fmu`` and ``CooperativeController.fmu`` are (relative to the
    current folder). With ``build=True`` missing or stale ones are built there first (as
    ``robocosim run`` does); otherwise the system is only a description (a study fills in its own
    copies), and a missing FMU raises :class:`FmuFileError`, naming both ways to build it, where
    it is first read (``resolve()``, ``cosimulate``).

    Parameters come from :class:`orchestration.paper.scenario.Scenario` (preset, overrides, and the plant's
    initial pose derived from the path start), so the names and values match the monolithic run.
    Overrides of variables that are not model parameters (e.g. ``plant.max_internal_step`` is one,
    an unconnected input is not) are passed to the FMUs as they are.
    """
    from controller_src import INPUT_NAMES
    from controller_src.parameters import ControllerParameters
    from orchestration.paper.scenario import Scenario
    from plant_src import PlantParameters

    d = Path(fmu_dir)
    if build:
        from orchestration.paper.fmus import ensure_fmus

        ensure_fmus(d)
    overrides = dict(overrides or {})
    known = {"plant": PlantParameters.names(), "controller": ControllerParameters.names()}
    model_sets = {
        k: v
        for k, v in overrides.items()
        if k.partition(".")[2] in known.get(k.partition(".")[0], {})
    }
    sc = Scenario.paper(preset, model_sets)
    plant_defaults = PlantParameters().as_dict()
    ctrl_defaults = ControllerParameters().as_dict()
    plant = Instance(
        "plant",
        d / "RobotPlant.fmu",
        {k: v for k, v in sc.plant.as_dict().items() if v != plant_defaults[k]},
    )
    ctrl = Instance(
        "controller",
        d / "CooperativeController.fmu",
        {k: v for k, v in sc.controller.as_dict().items() if v != ctrl_defaults[k]},
    )
    conns = [Connection(f"plant.{n}", f"controller.{n}") for n in INPUT_NAMES]
    conns += [Connection(f"controller.u{i}", f"plant.u{i}") for i in (1, 2, 3)]
    # the adaptive step's default error control: the contact force and the tool position
    system = System(
        [plant, ctrl], conns, error_signals=["plant.F_n", "plant.x_D", "plant.y_D", "plant.z_D"]
    )
    for k, v in overrides.items():
        if k not in model_sets:
            system.set(k, v)
    return system
