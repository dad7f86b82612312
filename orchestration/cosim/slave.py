"""The slave protocol: what the master asks of an instance (:class:`Slave`, which
:class:`~orchestration.fmi.instance.FmuInstance` satisfies), and fake slaves whose model is a few
Python functions (:class:`FakeModel`), to try a coupling setup or test an algorithm without FMUs.

A :class:`FakeModel` takes the place of an FMU file in a system::

    integ = FakeModel(inputs={"u": 0.0}, outputs=["y"], state=1.0,
                      step=lambda x, u, t, h: x + h * u["u"], out=lambda x, u: {"y": x})
    gain = FakeModel(inputs={"u": 0.0}, outputs=["y"], parameters={"k": 2.0},
                     out=lambda x, u: {"y": u["k"] * u["u"]}, feedthrough=True)
    system = System([Instance("integ", integ), Instance("gain", gain)],
                    [Connection("integ.y", "gain.u"), Connection("gain.y", "integ.u")])

``System.resolve`` checks it as it checks FMUs, and each run makes a :class:`FakeSlave` of it per
instance (kept in ``FakeModel.instances``, so a test can read their calls afterwards).

A fake slave is strict where an FMU may be lenient: a step whose currentCommunicationPoint is not
the instance's own time bit for bit, a step before initialization is over, a read after close or a
freed state restored is an fmi2Error (:class:`~orchestration.errors.FmuCallError`), so a master bug
shows at once.
"""

from __future__ import annotations

import copy
import ctypes
import math
from dataclasses import dataclass, field
from typing import (
    TYPE_CHECKING,
    Any,
    Callable,
    Mapping,
    NoReturn,
    Protocol,
    Sequence,
    runtime_checkable,
)

from orchestration.errors import FmuCallError, InputError
from orchestration.fmi.bare import Bare
from orchestration.fmi.inspect import InstanceInfo, VariableInfo
from orchestration.fmi.types import python_value

if TYPE_CHECKING:
    from orchestration.system.model import Instance

__all__ = ["Slave", "FakeModel", "FakeSlave", "Discard"]

#: FMI status codes (fmi2Status)
OK, DISCARD, ERROR = 0, 2, 3


@runtime_checkable
class Slave(Protocol):
    """One co-simulation instance as the master uses it (a session opens it, builds its readers and
    writers once, initializes it, steps it, and closes it). Times are in s; every failing call
    raises :class:`~orchestration.errors.FmuCallError` (status Error or Fatal, with the log)."""

    #: the instance's name
    name: str
    #: its log messages, oldest first, each "[Status] text"
    log: list[str]

    @property
    def unzip_dir(self) -> str | None:
        """A folder of the instance's own (the unzipped FMU) a watchdog must remove, or None."""

    @property
    def compiled(self) -> bool | None:
        """Whether the instance runs compiled models: True, False (it carries them but runs its
        plain Python), None (it carries none); recorded in a run's metadata."""

    def __enter__(self) -> Slave:
        """Instantiate, set up the experiment, set the parameters' values; returns itself."""

    def close(self) -> None:
        """Terminate and free the instance, as far as its state allows; safe to call twice."""

    def real_reader(self, names: Sequence[str]) -> Callable[..., Any]:
        """``read(time=None)`` -> the current values of the Real variables ``names``: the same
        buffer of C doubles on every call, overwritten in place (the fast path records from
        memory views of it)."""

    def real_writer(self, names: Sequence[str]) -> Callable[..., None]:
        """``write(values, time=None)`` sets the Real variables ``names`` from floats."""

    def typed_reader(self, names: Sequence[str]) -> Callable[..., list]:
        """``read(time=None)`` -> a list of the current Python values of ``names`` of any type
        (float; int for Integer and Enumeration; bool; str)."""

    def typed_writer(self, names: Sequence[str]) -> Callable[..., None]:
        """``write(values, time=None)`` sets ``names`` of any type from Python values."""

    def enter_initialization(self) -> None:
        """Enter initialization mode (connected values are exchanged in it)."""

    def exit_initialization(self) -> None:
        """Exit initialization mode: stepping may begin."""

    def stepper(self) -> Callable[[float, float], int]:
        """``step(currentCommunicationPoint, communicationStepSize) -> status`` (OK 0 or Warning
        1; anything worse raises)."""

    def trial_stepper(self) -> Callable[[float, float], int]:
        """As :meth:`stepper`, for a step that may be rolled back: returns Discard (2) as well."""

    def bare(self, function: Callable[..., Any]) -> Bare:
        """The FMI call behind a real reader, real writer or stepper this instance made, in parts
        (:class:`~orchestration.fmi.bare.Bare`), for a loop that makes the call itself."""

    def get_state(self, time: float | None = None) -> Any:
        """A new saved state of the whole instance (free it with :meth:`free_state`)."""

    def set_state(self, state: Any, time: float | None = None) -> None:
        """Restore a saved state (time, values, everything)."""

    def free_state(self, state: Any) -> None:
        """Free a saved state; never raises."""

    def terminated(self) -> bool:
        """After a Discard: whether the instance reports it cannot go on."""


class Discard(Exception):
    """Raised by a :class:`FakeModel`'s ``step`` to discard the step (fmi2Discard) with this
    message; ``terminate=True``: the instance reports itself terminated as well."""

    def __init__(self, message: str = "step discarded", terminate: bool = False) -> None:
        super().__init__(message)
        self.terminate = terminate


def _family(model: str, name: str, value: Any) -> str:
    """The FMI 2.0 type of a start value: bool Boolean, int Integer, float Real, str String."""
    for typ, family in ((bool, "Boolean"), (int, "Integer"), (float, "Real"), (str, "String")):
        if isinstance(value, typ):
            return family
    raise InputError(f"{model}: start value {value!r} of '{name}' is not a float, int, bool or str")


def _named(values: Sequence[str] | Mapping[str, Any]) -> dict[str, Any]:
    """``values`` as name -> start value (a sequence of names: Real, 0.0)."""
    return dict(values) if isinstance(values, Mapping) else {n: 0.0 for n in values}


@dataclass(eq=False)
class FakeModel:
    """A model as Python functions, used in place of an FMU file (``Instance(name, model)``).

    Parameters
    ----------
    inputs, parameters : mapping of name -> start value (float Real, int Integer, bool Boolean,
        str String), or a sequence of names (Real, start 0.0)
    outputs : the same; an output's start value only gives its type
    state : the model's state at instantiation (copied per instance; any Python value)
    step : ``step(state, u, t, h) -> new state``: one step from ``t`` of ``h`` s with ``u``, the
        current values of inputs and parameters by name; default: the state stays. It may raise
        :class:`Discard`; any other exception is an fmi2Error with its text logged.
    out : ``out(state, u) -> outputs`` (a mapping by name, or a sequence in ``outputs`` order);
        default: every output keeps its start value
    feedthrough : whether outputs depend directly on inputs: False (none), True (every output on
        every input), or output -> the inputs it depends on
    derivatives : input -> the input it is the derivative of (input-rate ports for extrapolation)
    init : ``init(u) -> state``, if given, makes the state on entering initialization mode
    can_get_set_state, can_variable_step : the capabilities it declares (default True)
    stop_time : its default experiment's stop time, s (None: none)
    name : its model name
    """

    inputs: Sequence[str] | Mapping[str, Any] = ()
    outputs: Sequence[str] | Mapping[str, Any] = ()
    parameters: Sequence[str] | Mapping[str, Any] = ()
    state: Any = None
    step: Callable[[Any, Mapping[str, Any], float, float], Any] | None = None
    out: Callable[[Any, Mapping[str, Any]], Any] | None = None
    feedthrough: bool | Mapping[str, Sequence[str]] = False
    derivatives: Mapping[str, str] = field(default_factory=dict)
    init: Callable[[Mapping[str, Any]], Any] | None = None
    can_get_set_state: bool = True
    can_variable_step: bool = True
    stop_time: float | None = None
    name: str = "FakeModel"
    #: the instances made of this model, newest last (readable after their run)
    instances: list["FakeSlave"] = field(default_factory=list, repr=False)

    def __repr__(self) -> str:
        return f"FakeModel({self.name!r})"

    def variables(self) -> dict[str, VariableInfo]:
        """Every variable as the master sees an FMU's: parameters, inputs, outputs, in order."""
        out: dict[str, VariableInfo] = {}
        groups = (("parameter", self.parameters), ("input", self.inputs), ("output", self.outputs))
        for causality, values in groups:
            for name, start in _named(values).items():
                if name in out:
                    raise InputError(f"{self!r}: variable '{name}' is declared twice")
                typ = _family(repr(self), name, start)
                variability = "fixed" if causality == "parameter" else "discrete"
                if typ == "Real" and causality != "parameter":
                    variability = "continuous"
                out[name] = VariableInfo(
                    name, len(out), typ, causality, variability, start, self.derivatives.get(name)
                )
        inputs = [n for n, v in out.items() if v.causality == "input"]
        for rate, of in self.derivatives.items():
            if rate not in inputs or of not in inputs:
                raise InputError(f"{self!r}: derivative {rate} of {of}: both must be inputs")
        return out

    def dependencies(self) -> dict[str, list[str] | None]:
        """output -> the inputs it depends on directly (None: every input)."""
        outs, inputs = list(_named(self.outputs)), list(_named(self.inputs))
        if not isinstance(self.feedthrough, Mapping):
            return {o: None if self.feedthrough else [] for o in outs}
        for o, deps in self.feedthrough.items():
            bad = [x for x in [o] if x not in outs] + [d for d in deps if d not in inputs]
            if bad:
                raise InputError(f"{self!r}: feedthrough {o} <- {list(deps)}: unknown '{bad[0]}'")
        return {o: list(self.feedthrough.get(o, [])) for o in outs}

    def instance_info(self, instance: "Instance") -> InstanceInfo:
        """What the master needs of ``instance`` (a system's :meth:`System.resolve` asks)."""
        deps = self.dependencies()
        return InstanceInfo(
            instance,
            self.name,
            f"fake:{self.name}",
            self.variables(),
            any(d is None or d for d in deps.values()),
            self.stop_time,
            self.can_get_set_state,
            self.can_variable_step,
            deps,
            self.name,
        )

    def instantiate(self, info: InstanceInfo, start_time: float, stop_time: float) -> "FakeSlave":
        """A new instance of this model (a session calls it in place of opening an FMU)."""
        slave = FakeSlave(self, info, start_time, stop_time)
        self.instances.append(slave)
        return slave


def _no_status(status: int, time: float) -> None:
    """A fake's calls raise their errors themselves: a status is nothing to act on."""


class _Saved:
    """A saved state of a :class:`FakeSlave`: the model state, the values, the time."""

    def __init__(self, state: Any, values: dict, time: float) -> None:
        self.state, self.values, self.time, self.freed = state, values, time, False


class FakeSlave:
    """One instance of a :class:`FakeModel` in a run; a :class:`Slave`.

    ``history`` lists every step call as (t, h, the input and parameter values it stepped with,
    status); ``saved`` the states saved and not freed yet; ``time`` its own time, s."""

    def __init__(
        self, model: FakeModel, info: InstanceInfo, start_time: float, stop_time: float
    ) -> None:
        self.model, self.info, self.name = model, info, info.instance.name
        self.start_time, self.stop_time = start_time, stop_time
        self.log: list[str] = []
        self.history: list[tuple[float, float, dict, int]] = []
        self.saved: list[_Saved] = []
        self.values: dict[str, Any] = {}
        self.state: Any = None
        self.time = start_time
        self.mode = "new"  # then instantiated, initialization, stepping, closed
        self._terminated = False
        self._outputs = list(_named(model.outputs))
        self._bare: dict[Callable, Bare] = {}

    # ------------------------------------------------------------------ lifecycle
    @property
    def unzip_dir(self) -> str | None:
        return None

    @property
    def compiled(self) -> bool | None:
        return None  # a model given in Python: nothing compiled

    def __enter__(self) -> "FakeSlave":
        for name, v in self.info.variables.items():
            if v.causality in ("parameter", "input"):
                self.values[name] = v.start
        for name, value in self.info.instance.parameters.items():
            self.values[name] = python_value(self.info.variables[name].type, value)
        self.state = copy.deepcopy(self.model.state)
        self.mode = "instantiated"
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.mode = "closed"
        self._bare.clear()  # its functions refer to the instance: no cycle outlives it

    def _fail(self, call: str, time: float | None, message: str, status: int = ERROR) -> NoReturn:
        """Log ``message`` and raise the FmuCallError of ``call``."""
        self.log.append(f"[{'Discard' if status == DISCARD else 'Error'}] {message}")
        raise FmuCallError(self.name, call, time, status, list(self.log))

    def _need(self, call: str, time: float | None, *modes: str) -> None:
        if self.mode not in modes:
            self._fail(call, time, f"{call} called in state '{self.mode}'")

    # ------------------------------------------------------------------ variables
    def _outs(self, time: float | None, call: str) -> dict[str, Any]:
        """Every output's current value, from the model's ``out`` (an exception in it, or a result
        without every output, is an fmi2Error)."""
        variables = self.info.variables
        if self.model.out is None:
            return {n: variables[n].start for n in self._outputs}
        try:
            got = self.model.out(self.state, self.values)
            outs = (
                dict(got)
                if isinstance(got, Mapping)
                else dict(zip(self._outputs, got, strict=True))
            )
        except Exception as exc:  # noqa: BLE001 - the model's failure is the FMU's fmi2Error
            self._fail(call, time, f"out: {type(exc).__name__}: {exc}")
        missing = [n for n in self._outputs if n not in outs]
        if missing:
            self._fail(call, time, f"out gave no value of output '{missing[0]}'")
        return outs

    def _current(self, names: Sequence[str], time: float | None, call: str) -> list:
        """The current values of ``names``, each of its variable's type."""
        self._need(call, time, "instantiated", "initialization", "stepping")
        outs = self._outs(time, call) if any(n in self._outputs for n in names) else {}
        variables = self.info.variables
        try:
            return [
                python_value(variables[n].type, outs[n] if n in outs else self.values[n])
                for n in names
            ]
        except (TypeError, ValueError) as exc:
            self._fail(call, time, f"out: {type(exc).__name__}: {exc}")

    def real_reader(self, names: Sequence[str]):
        names = list(names)
        vals = (ctypes.c_double * len(names))()

        def read(time: float | None = None) -> ctypes.Array:
            vals[:] = self._current(names, time, "fmi2GetReal")
            return vals

        def call() -> int:  # at its own time, the end of the step just made
            read(self.time)
            return OK

        self._bare[read] = Bare(call, _no_status, vals)
        return read

    def typed_reader(self, names: Sequence[str]):
        names = list(names)

        def read(time: float | None = None) -> list:
            return self._current(names, time, "fmi2Get")

        return read

    def _writer(self, names: Sequence[str], call: str, convert):
        names = list(names)
        for n in names:
            if self.info.variables[n].causality not in ("input", "parameter"):
                raise ValueError(f"'{self.name}.{n}' is not an input or parameter")

        def write(values, time: float | None = None) -> None:
            self._need(call, time, "instantiated", "initialization", "stepping")
            for n, v in zip(names, values, strict=True):
                self.values[n] = convert(n, v)

        return write

    def real_writer(self, names: Sequence[str]):
        write = self._writer(names, "fmi2SetReal", lambda n, v: float(v))
        vals = (ctypes.c_double * len(names))()

        def call() -> int:  # at its own time, the start of the step to come
            write(vals, self.time)
            return OK

        self._bare[write] = Bare(call, _no_status, vals)
        return write

    def typed_writer(self, names: Sequence[str]):
        variables = self.info.variables
        return self._writer(names, "fmi2Set", lambda n, v: python_value(variables[n].type, v))

    # ------------------------------------------------------------------ calls
    def enter_initialization(self) -> None:
        self._need("fmi2EnterInitializationMode", self.start_time, "instantiated")
        if self.model.init is not None:
            self.state = self.model.init(self.values)
        self.mode = "initialization"

    def exit_initialization(self) -> None:
        self._need("fmi2ExitInitializationMode", self.start_time, "initialization")
        self.mode = "stepping"

    def stepper(self):
        return self._stepper(trial=False)

    def trial_stepper(self):
        return self._stepper(trial=True)

    def _stepper(self, trial: bool):
        def step(t: float, h: float) -> int:
            return self._step(t, h, trial)

        t_, h_ = ctypes.c_double(), ctypes.c_double()
        self._bare[step] = Bare(lambda: step(t_.value, h_.value), _no_status, None, t_, h_)
        return step

    def bare(self, function: Callable[..., Any]) -> Bare:
        """A fake's bare calls raise their errors themselves and name its own time: the start of
        the step to come for a writer, the end of the step made for a reader."""
        return self._bare[function]

    def _step(self, t: float, h: float, trial: bool) -> int:
        self._need("fmi2DoStep", t, "stepping")
        if t != self.time:
            self._fail(
                "fmi2DoStep", t, f"currentCommunicationPoint {t!r} != own time {self.time!r}"
            )
        if not (h > 0 and math.isfinite(h)):
            self._fail("fmi2DoStep", t, f"communicationStepSize {h!r} is not > 0")
        try:
            new = self.model.step(self.state, self.values, t, h) if self.model.step else self.state
        except Discard as exc:
            self.history.append((t, h, dict(self.values), DISCARD))
            self._terminated = exc.terminate
            if not trial:
                self._fail("fmi2DoStep", t, str(exc), DISCARD)
            self.log.append(f"[Discard] {exc}")
            return DISCARD
        except Exception as exc:  # noqa: BLE001 - the model's failure is the FMU's fmi2Error
            self.history.append((t, h, dict(self.values), ERROR))
            self._fail("fmi2DoStep", t, f"{type(exc).__name__}: {exc}")
        self.history.append((t, h, dict(self.values), OK))
        self.state, self.time = new, t + h
        return OK

    # ------------------------------------------------------------------ rollback
    def get_state(self, time: float | None = None) -> _Saved:
        self._need("fmi2GetFMUstate", time, "initialization", "stepping")
        if not self.model.can_get_set_state:
            self._fail("fmi2GetFMUstate", time, "canGetAndSetFMUstate is false")
        saved = _Saved(copy.deepcopy(self.state), dict(self.values), self.time)
        self.saved.append(saved)
        return saved

    def set_state(self, state: _Saved, time: float | None = None) -> None:
        self._need("fmi2SetFMUstate", time, "initialization", "stepping")
        if not isinstance(state, _Saved) or state.freed or state not in self.saved:
            self._fail("fmi2SetFMUstate", time, "not a live state of this instance")
        # like a pythonfmu FMU, the terminated status is not part of the state
        self.state, self.values, self.time = (
            copy.deepcopy(state.state),
            dict(state.values),
            state.time,
        )

    def free_state(self, state: _Saved) -> None:
        if isinstance(state, _Saved) and state in self.saved:
            state.freed = True
            self.saved.remove(state)

    def terminated(self) -> bool:
        return self._terminated
