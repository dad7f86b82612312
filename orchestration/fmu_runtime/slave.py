"""The base of the paper FMUs' slave classes (no physics, no control law).

``ModelSlave`` exposes a :class:`ParameterSet` as FMI parameters and a model's ports as inputs and
outputs, validates what the importer sets, turns failures into FMI statuses with a logged message,
and saves and restores the complete internal state. It runs inside the FMU, loaded by the FMU's
binary from the FMU's own resources (``loader.py``); only the adapter scripts import it.

Where each check runs and what status it gives. No callback raises (the binary would turn an
exception into fmi2Error): every refusal is logged at once with status fmi2Error (naming the
variable, the value and, for steps, the time), and ``do_step``, the only callback that can return a
non-OK status without an exception, refuses to advance with fmi2Discard (and fmi2Terminated) for as
long as the cause stands.

=====================================================  ===============================================
case                                                   what the importer sees
=====================================================  ===============================================
invalid parameter value (NaN, out of range, non-int)    error logged at fmi2SetReal/fmi2SetInteger (the
                                                       value is not taken); every fmi2DoStep: Discard
parameter set after initialization                     the same
inconsistent parameters (e.g. lc2 > l2)                error logged at fmi2ExitInitializationMode;
                                                       outputs NaN; every fmi2DoStep: Discard
non-finite input                                       fmi2DoStep: Discard
non-positive or non-finite communication step          fmi2DoStep: Discard
failure inside the model during a step                 fmi2DoStep: Discard, traceback logged
=====================================================  ===============================================
"""

from __future__ import annotations

import math
import struct
import traceback
from array import array

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

from plant_src.parameters import ParameterError, ParameterSet

__all__ = ["ModelSlave"]


class ModelSlave(Fmi2Slave):
    """Base of the adapters. Subclasses set ``PARAMETERS`` (a ParameterSet class), ``INPUTS`` and
    ``OUTPUTS`` (tuples of ``Port``), ``FEEDTHROUGH`` (whether the outputs depend directly on the
    inputs) and implement ``_build(params)`` (model at ``self._start_time``), ``_step(t, h)``
    (returns the new outputs, or None to have them computed by ``_output_values()``),
    ``_output_values()``, ``_model_state()`` and ``_restore_model_state(state)``.

    The real inputs and outputs live in two arrays of doubles that the FMU's binary reads and
    writes itself (``_robocosim_io``): a host's get or set of only inputs and outputs does not
    enter Python. ``self._fresh[0]`` says whether ``self._outputs`` holds the outputs of the
    current state and inputs; whatever changes them clears it. The binary stores the outputs
    itself: those a step returns, and those of :meth:`_current_outputs` before it reads stale
    ones; :meth:`_fill_outputs` does the same for a host of the class itself. The arrays are
    never replaced or resized (the binary holds their addresses): they are written in place."""

    PARAMETERS: type[ParameterSet]
    INPUTS: tuple = ()
    OUTPUTS: tuple = ()
    FEEDTHROUGH = False

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self._rejected: list[str] = []  # logged refusals that block stepping
        self._values = self.PARAMETERS().as_dict()
        self._inputs = array("d", [0.0] * len(self.INPUTS))
        self._outputs = array("d", [math.nan] * len(self.OUTPUTS))
        self._fresh = array("i", [0])
        self._initialized = False
        self._start_time = 0.0
        self._params: ParameterSet | None = None
        self._model_error: str | None = None
        for spec in self.PARAMETERS.SPECS:
            cls = Integer if spec.kind is int else Real
            self.register_variable(
                cls(
                    spec.name,
                    causality=Fmi2Causality.parameter,
                    variability=Fmi2Variability.fixed,
                    description=f"{spec.description} [{spec.unit}]",
                    getter=(lambda n=spec.name: self._values[n]),
                    setter=(lambda v, n=spec.name: self._set_parameter(n, v)),
                )
            )
        self._in0 = len(self.vars)  # value references: parameters, inputs,
        self._out0 = self._in0 + len(self.INPUTS)  # outputs, each contiguous
        for i, port in enumerate(self.INPUTS):
            self.register_variable(
                Real(
                    port.name,
                    causality=Fmi2Causality.input,
                    start=0.0,
                    description=f"{port.description} [{port.unit}]",
                    getter=(lambda i=i: self._inputs[i]),
                    setter=(lambda v, i=i: self._set_input(i, v)),
                )
            )
        for i, port in enumerate(self.OUTPUTS):
            self.register_variable(
                Real(
                    port.name,
                    causality=Fmi2Causality.output,
                    description=f"{port.description} [{port.unit}]",
                    getter=(lambda i=i: self._output(i)),
                )
            )
        self._nan_outputs = (math.nan,) * len(self.OUTPUTS)
        # writes a sequence of floats into the outputs in place (the fastest way from a tuple)
        self._store_outputs = struct.Struct(f"={len(self.OUTPUTS)}d").pack_into
        self._robocosim_io = self._io_arrays()
        self._get_plan = self._set_plan = (None, None)  # (value references, plan), see _plan

    def _io_arrays(self) -> tuple:
        """For the binary: (first input reference, inputs, their address, first output
        reference, outputs, their address, feedthrough, address of the fresh flag, views that
        keep the arrays alive and unresizable)."""
        views = (memoryview(self._inputs), memoryview(self._outputs), memoryview(self._fresh))
        return (
            self._in0,
            len(self.INPUTS),
            self._inputs.buffer_info()[0],
            self._out0,
            len(self.OUTPUTS),
            self._outputs.buffer_info()[0],
            int(self.FEEDTHROUGH),
            self._fresh.buffer_info()[0],
            views,
        )

    # ------------------------------------------------------------------ checks and logging
    def _reject(self, message: str) -> None:
        """Log a refusal; from now on every do_step is refused with it."""
        self.log(message, Fmi2Status.error)
        self._rejected.append(message)

    def _discard(self, message: str) -> bool:
        self.log(message, Fmi2Status.error)
        return False

    # ------------------------------------------------------------------ variables
    def _set_parameter(self, name: str, value) -> None:
        if self._initialized:
            return self._reject(
                f"parameter '{name}' cannot be set to {value!r} after "
                f"initialization (variability fixed)"
            )
        try:
            value = self.PARAMETERS.spec(name).validate(value, self.PARAMETERS.OWNER)
        except ParameterError as exc:
            return self._reject(str(exc))
        if value != self._values[name]:
            self._values[name] = value
            self._params = None
            self._fresh[0] = 0

    def _set_input(self, i: int, value: float) -> None:
        self._inputs[i] = value
        if self.FEEDTHROUGH:
            self._fresh[0] = 0

    def _ensure_model(self) -> bool:
        """Build the model from the parameters if needed; False if they are inconsistent."""
        if self._params is None:
            try:
                params = self.PARAMETERS(self._values)
            except ParameterError as exc:
                if self._model_error != str(exc):
                    self._model_error = str(exc)
                    self.log(str(exc), Fmi2Status.error)
                return False
            self._model_error = None
            self._build(params)
            self._params = params
            self._fresh[0] = 0
        return True

    def _current_outputs(self, values=None):
        """The outputs (``values`` if the step gave them, else computed), NaN with the reason
        logged if the parameters are inconsistent or the evaluation fails."""
        if self._params is None and not self._ensure_model():
            return self._nan_outputs
        try:
            values = self._output_values() if values is None else values
            return values if isinstance(values, tuple) else tuple(values)
        except Exception:  # noqa: BLE001 - never raise into pythonfmu
            self.log(f"output evaluation failed:\n{traceback.format_exc()}", Fmi2Status.error)
            return self._nan_outputs

    def _fill_outputs(self) -> None:
        """Compute the outputs into ``self._outputs`` and mark them fresh (what the binary does
        with :meth:`_current_outputs`, for a host of the slave class itself)."""
        self._store_outputs(self._outputs, 0, *self._current_outputs())  # in place: see above
        self._fresh[0] = 1

    def _output(self, i: int) -> float:
        if not self._fresh[0]:
            self._fill_outputs()
        return self._outputs[i]

    # The binary serves gets and sets of only inputs and outputs itself. For a host of the slave
    # class itself (a test, a benchmark), reading the outputs together and setting the inputs
    # together skip pythonfmu's one getter/setter per variable: a caller repeats the same list of
    # references, so the plan for the last list is kept (a slice when they are consecutive, else
    # one index per reference, else the generic way).
    def _plan(self, vrs, lo: int, hi: int):
        vrs = list(vrs)
        if not vrs or min(vrs) < lo or max(vrs) >= hi:
            return vrs, None
        a = vrs[0] - lo
        if vrs == list(range(vrs[0], vrs[0] + len(vrs))):
            return vrs, (a, a + len(vrs))
        return vrs, [vr - lo for vr in vrs]

    def get_real(self, vrs):
        if vrs != self._get_plan[0]:
            self._get_plan = self._plan(vrs, self._out0, self._out0 + len(self.OUTPUTS))
        plan = self._get_plan[1]
        if plan is None:
            return super().get_real(vrs)
        if not self._fresh[0]:
            self._fill_outputs()
        values = self._outputs
        if type(plan) is tuple:
            return values[plan[0] : plan[1]].tolist()
        return [values[i] for i in plan]

    def set_real(self, vrs, values):
        if vrs != self._set_plan[0]:
            self._set_plan = self._plan(vrs, self._in0, self._out0)
        plan = self._set_plan[1]
        if plan is None or (type(plan) is tuple and len(values) != plan[1] - plan[0]):
            return super().set_real(vrs, values)
        inputs = self._inputs
        if type(plan) is tuple:
            inputs[plan[0] : plan[1]] = array("d", values)  # in place: the same length
        else:
            for i, v in zip(plan, values):
                inputs[i] = v
        if self.FEEDTHROUGH:
            self._fresh[0] = 0

    # ------------------------------------------------------------------ FMI callbacks
    def setup_experiment(self, start_time: float, stop_time, tolerance) -> None:
        self._start_time = float(start_time)
        self._params = None  # (re)build the model at the start time
        self._fresh[0] = 0

    def exit_initialization_mode(self) -> None:
        self._ensure_model()  # logs inconsistent parameters; do_step then refuses
        self._initialized = True

    def do_step(self, current_time: float, step_size: float):
        """False if the step was refused or failed (logged), else the new outputs: the binary
        stores them in the IO arrays (a host reads them next; no second call into Python)."""
        if self._rejected:
            return self._discard(f"refusing to step at t = {current_time!r} s: {self._rejected[0]}")
        if self._params is None and not self._ensure_model():
            return self._discard(f"refusing to step at t = {current_time!r} s: {self._model_error}")
        # x - x is 0.0 exactly for finite x, NaN for NaN and infinities: no function call
        if not (step_size > 0.0 and step_size - step_size == 0.0):
            return self._discard(
                f"communicationStepSize = {step_size!r} at "
                f"currentCommunicationPoint = {current_time!r} s must be finite "
                f"and > 0"
            )
        total = sum(self._inputs)  # one check; the loop only to name the input
        if total - total != 0.0:
            for port, v in zip(self.INPUTS, self._inputs):
                if not math.isfinite(v):
                    return self._discard(
                        f"input '{port.name}' = {v!r} at t = {current_time!r} s is not finite"
                    )
        self._fresh[0] = 0
        try:
            values = self._step(current_time, step_size)
        except Exception:  # noqa: BLE001 - every failure becomes a logged fmi2Discard
            return self._discard(
                f"step from t = {current_time!r} s by {step_size!r} s failed:\n"
                f"{traceback.format_exc()}"
            )
        return self._current_outputs(values)

    # ------------------------------------------------------------------ state
    def _get_fmu_state(self) -> dict:
        if not self._ensure_model():
            return {"values": dict(self._values), "invalid": self._model_error}
        return {
            "values": dict(self._values),
            "inputs": list(self._inputs),
            "start_time": self._start_time,
            "initialized": self._initialized,
            "model": self._model_state(),
        }

    def _set_fmu_state(self, state: dict) -> None:
        if "invalid" in state:
            return self._reject(
                f"cannot restore a state saved with invalid parameters: {state['invalid']}"
            )
        self._values = dict(state["values"])
        self._start_time = float(state["start_time"])
        self._params = None
        self._ensure_model()  # the saved parameters were consistent
        self._inputs[:] = array("d", state["inputs"])  # in place, as every write of them
        self._initialized = bool(state["initialized"])
        self._restore_model_state(state["model"])
        self._fresh[0] = 0

    # ------------------------------------------------------------------ to implement
    def _build(self, params: ParameterSet) -> None:
        raise NotImplementedError

    def _step(self, t: float, h: float) -> tuple | None:
        raise NotImplementedError

    def _output_values(self):
        raise NotImplementedError

    def _model_state(self):
        raise NotImplementedError

    def _restore_model_state(self, state) -> None:
        raise NotImplementedError
