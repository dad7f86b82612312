"""The paper's wiring, in one table: which plant output feeds which controller input and back.

The controller measures the plant's outputs of the same names (its inputs ``q1 .. dF_n``); the
plant takes the controller's joint moments ``u1 .. u3`` (its inputs that are no input-rate port).
Every closed loop of the paper reads this table: the co-simulated system
(:func:`orchestration.paper.wiring.paper_system`), the monolithic reference and the in-process
sampled loop (:func:`measurements`, :func:`moments`) and the FMUs' example inputs.
"""

from __future__ import annotations

from operator import attrgetter

from controller_src.law import INPUT_NAMES as _CONTROLLER_INPUTS
from plant_src.model import INPUT_PORTS as _PLANT_INPUTS

__all__ = ["CONNECTIONS", "sources_of", "measurements", "moments"]

#: (source, target) as "instance.variable", in the targets' input order
CONNECTIONS: tuple[tuple[str, str], ...] = tuple(
    (f"plant.{n}", f"controller.{n}") for n in _CONTROLLER_INPUTS
) + tuple(
    (f"controller.{p.name}", f"plant.{p.name}") for p in _PLANT_INPUTS if p.derivative_of is None
)


def sources_of(instance: str) -> list[str]:
    """The outputs ("instance.variable") that feed ``instance``, in its input order."""
    return [s for s, t in CONNECTIONS if t.partition(".")[0] == instance]


def _getter(instance: str) -> attrgetter:
    return attrgetter(*(s.partition(".")[2] for s in sources_of(instance)))


#: the controller's inputs (a tuple in ``controller_src.INPUT_NAMES`` order) from the plant's
#: outputs (a ``PlantOutputs``)
measurements = _getter("controller")

#: the plant's joint moments (u1, u2, u3) from the controller's outputs (``ControllerOutputs``)
moments = _getter("plant")
