"""The paper's scenario (Section 6): parameters of both models, presets, overrides, initial pose.

The plant's initial pose is derived from the controller's path start by inverse kinematics onto the
true surface (tool tip on the undeformed surface, at rest, zero force), so changing the path can never
leave the robot elsewhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from controller_src import ControllerParameters, ReferenceGenerator, preset
from plant_src import ParameterError, PlantParameters, ReachError, RobotPlant

__all__ = ["Scenario", "parse_assignment", "INITIAL_POSE"]

INITIAL_POSE = ("q1_0", "q2_0", "q3_0")


def parse_assignment(text: str) -> tuple[str, str, str]:
    """Split ``"model.name=value"`` into its three parts (raises ParameterError naming the text)."""
    if "=" not in text:
        raise ParameterError(f"--set '{text}' is not of the form instance.variable=value", text)
    key, value = text.split("=", 1)
    if "." not in key:
        raise ParameterError(f"--set '{text}': '{key}' is not of the form instance.variable", key)
    model, name = key.split(".", 1)
    return model.strip(), name.strip(), value.strip()


#: the plant's largest internal step is at least this share of the stop time: each sub-step then
#: advances time by at least 2^12 of its representable steps (a double resolves 2^-52 of it)
TIME_RESOLUTION = 2.0**-40


def _check_resolved(max_step: float, stop_time: float) -> None:
    """Refuse a plant step that time cannot resolve over the run (ParameterError naming it)."""
    if max_step < TIME_RESOLUTION * stop_time:
        raise ParameterError(
            f"plant parameter 'max_internal_step' = {max_step!r} s is below what time resolves "
            f"over a run to {stop_time:g} s: it must be >= {TIME_RESOLUTION * stop_time:.3g} s "
            f"(2^-40 of the stop time)",
            "max_internal_step",
            max_step,
        )


@dataclass(frozen=True)
class Scenario:
    """Parameters of the paper scenario.

    Attributes
    ----------
    plant, controller : parameter sets (the plant's initial pose already derived)
    stop_time : float
        End of the run, s (default: the path duration).
    preset : str
        Name of the controller gain preset the parameters started from.
    """

    plant: PlantParameters
    controller: ControllerParameters
    stop_time: float
    preset: str = "default"
    overrides: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def paper(
        cls,
        preset_name: str = "default",
        overrides: Mapping[str, Any] | None = None,
        stop_time: float | None = None,
    ) -> "Scenario":
        """Build the scenario from a preset and ``{"model.name": value}`` overrides."""
        overrides = dict(overrides or {})
        plant_values: dict[str, Any] = {}
        ctrl_values = preset(preset_name)
        for key, value in overrides.items():
            model, _, name = key.partition(".")
            if model == "plant":
                if name in INITIAL_POSE:
                    raise ParameterError(
                        f"plant.{name} is derived from the controller's path start (inverse "
                        f"kinematics onto the surface); set controller.path_theta0 or the path "
                        f"instead",
                        key,
                        value,
                    )
                PlantParameters.spec(name)
                plant_values[name] = value
            elif model == "controller":
                ControllerParameters.spec(name)
                ctrl_values[name] = value
            else:
                raise ParameterError(
                    f"unknown model '{model}' in '{key}' (known: plant, controller)", key, value
                )
        controller = ControllerParameters(ctrl_values)
        plant = PlantParameters(plant_values)
        x0, y0 = ReferenceGenerator(controller).start_point()
        try:
            q0 = RobotPlant(plant).pose_on_surface(x0, y0)
        except ReachError as exc:
            raise ParameterError(
                f"start pose out of reach: the path start (controller.path_cx, path_cy, path_radius, "
                f"path_theta0 = {controller.path_cx!r}, {controller.path_cy!r}, "
                f"{controller.path_radius!r}, {controller.path_theta0!r}) gives {exc}",
                "controller.path_theta0",
                controller.path_theta0,
            ) from None
        plant = plant.replace(**dict(zip(INITIAL_POSE, q0)))
        T = controller.path_duration if stop_time is None else float(stop_time)
        if not (math.isfinite(T) and T > 0.0):
            raise ParameterError(
                f"stop time {stop_time!r} s must be finite and > 0", "stop_time", stop_time
            )
        _check_resolved(plant.max_internal_step, T)
        return cls(plant, controller, T, preset_name, overrides)

    def parameters(self) -> dict[str, dict[str, float | int]]:
        return {"plant": self.plant.as_dict(), "controller": self.controller.as_dict()}
