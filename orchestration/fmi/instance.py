"""One FMU instance on FMPy's ``FMU2Slave`` or ``FMU3Slave``, as a context manager that leaks nothing.

:func:`open_instance` makes the :class:`FmuInstance` of an FMU's FMI version: one lifecycle, and a
table per version (:data:`FMI2`, :data:`FMI3`) of what differs: FMPy's slave class, the prefix of the
FMI calls, the names of the value types, whether the experiment is set up by fmi2SetupExperiment or
passed to fmi3EnterInitializationMode, whether get and set take the number of values, and how the
instance knows it terminated. The instance unzips the FMU into its own temporary folder
(:mod:`orchestration.fmi.unzip`: marked as this process's, members checked by their declared sizes),
instantiates it with logging on and a logger of its own (messages kept per instance, see
fmus/README.md on FMPy's global proxy), sets up the experiment with start and stop time, sets
parameters, and on exit terminates, frees the instance and removes the folder, also when a call
failed. The hot path uses FMPy's raw FMI functions with preallocated ctypes arrays; every status is
checked and a failure raises :class:`FmuCallError` naming the instance, the call, the simulation time
and the FMU's log.
"""

from __future__ import annotations

import ctypes
import os
import shutil
from dataclasses import dataclass
from functools import partial
from typing import Any, Callable, Sequence

from fmpy import calloc, free
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2FMUstate,
    fmi2Terminated,
)
from fmpy.fmi3 import (
    FMU3Slave,
    fmi3FMUState,
    fmi3IntermediateUpdateCallback,
    fmi3LogMessageCallback,
)

from orchestration.errors import STATUS_NAMES, FmuCallError, FmuFileError
from orchestration.fmi.bare import Bare
from orchestration.fmi.inspect import InstanceInfo, VariableInfo
from orchestration.fmi.types import (
    CALL,
    CALLS,
    CTYPE,
    CTYPE3,
    FROM_C,
    FROM_C3,
    TO_C,
    TO_C3,
    call3,
    python_value,
)
from orchestration.fmi.unzip import unzip_fmu
from orchestration.fmu_runtime.loader import MANIFEST_FILE, PLAIN_PYTHON


@dataclass(frozen=True)
class FmiVersion:
    """What differs between FMI 2.0 and 3.0 for :class:`FmuInstance`."""

    prefix: str  # of every FMI call: fmi2, fmi3
    slave_class: type  # FMPy's
    real: str  # the call family of a Real: Real, Float64
    family: Callable[[VariableInfo], str]  # the get/set family of a variable
    families: Callable[[set[str]], list[str]]  # the families present, in the order of the calls
    ctype: dict[str, type[ctypes._SimpleCData[Any]]]
    from_c: dict[str, Callable[[Any], list]]
    to_c: dict[str, Callable[[Any], Any]]
    counted: bool  # get and set take the number of values after the values (FMI 3.0)
    setup_in_enter: bool  # no fmi2SetupExperiment: the experiment goes to EnterInitializationMode
    flag_type: type[ctypes._SimpleCData[Any]]  # of DoStep's noSetFMUStatePriorToCurrentPoint
    step_reports_terminate: bool  # fmi3DoStep's terminateSimulation (else fmi2GetBooleanStatus)
    state: str  # FMUstate, FMUState: the state calls' spelling
    state_type: type


#: FMI 2.0: FMU2Slave, fmi2SetupExperiment, fmi2Get/Set<Real, Integer, Boolean, String>
FMI2 = FmiVersion(
    prefix="fmi2",
    slave_class=FMU2Slave,
    real="Real",
    family=lambda v: CALL[v.type],
    families=lambda present: [c for c in CALLS if c in present],
    ctype=CTYPE,
    from_c=FROM_C,
    to_c=TO_C,
    counted=False,
    setup_in_enter=False,
    flag_type=ctypes.c_int,
    step_reports_terminate=False,
    state="FMUstate",
    state_type=fmi2FMUstate,
)

#: FMI 3.0: FMU3Slave, the experiment in fmi3EnterInitializationMode, fmi3Get/Set<Float64, ...>
FMI3 = FmiVersion(
    prefix="fmi3",
    slave_class=FMU3Slave,
    real="Float64",
    family=lambda v: call3(v.fmi_type or v.type),
    families=sorted,
    ctype=CTYPE3,
    from_c=FROM_C3,
    to_c=TO_C3,
    counted=True,
    setup_in_enter=True,
    flag_type=ctypes.c_bool,
    step_reports_terminate=True,
    state="FMUState",
    state_type=fmi3FMUState,
)


def fmi_version(info: InstanceInfo) -> FmiVersion:
    """The table of an instance's FMI version."""
    return FMI3 if info.fmi_version.startswith("3") else FMI2


def open_instance(
    info: InstanceInfo,
    start_time: float,
    stop_time: float,
    tolerance: float | None = None,
) -> "FmuInstance":
    """The :class:`FmuInstance` of ``info``, for its FMU's FMI version (enter it with ``with``)."""
    return FmuInstance(fmi_version(info), info, start_time, stop_time, tolerance)


class FmuInstance:
    """Lifecycle of one FMU instance of the FMI version ``calls`` (use ``with``; made by
    :func:`open_instance`)."""

    def __init__(
        self,
        calls: FmiVersion,
        info: InstanceInfo,
        start_time: float,
        stop_time: float,
        tolerance: float | None = None,
    ) -> None:
        self.calls = calls
        self.info = info
        self.name = info.instance.name
        self.start_time = start_time
        self.stop_time = stop_time
        self.tolerance = tolerance
        self.log: list[str] = []
        self._dir: str | None = None  # the marked folder made for the FMU, removed at close
        self._unzipped: str | None = None  # the FMU's files, in it
        self.fmu: Any = None  # FMPy's FMU2Slave or FMU3Slave, while loaded
        self._alive = False
        self._fatal = False
        self._terminate_requested = False  # fmi3DoStep's terminateSimulation
        self._bare: dict[Callable, Bare] = {}  # the real readers', writers' and steppers'

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "FmuInstance":
        p = self.calls.prefix
        try:
            self._dir, self._unzipped = unzip_fmu(
                self.info.instance.fmu, str(self.info.instance.fmu)
            )
            self.fmu = self._load(self.calls.slave_class, self._unzipped)
            instantiate = self._instantiate3 if self.calls is FMI3 else self._instantiate2
            if not instantiate():  # the reason is in the log
                raise self._not_instantiated(
                    f"{p}InstantiateCoSimulation" if self.calls is FMI3 else f"{p}Instantiate"
                )
            self._alive = True
            self._raw()
            if not self.calls.setup_in_enter:
                status = self._setup(self.fmu.component, *self._experiment())
                self._check(status, f"{p}SetupExperiment", self.start_time)
            self._set_start_values()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Terminate and free the instance (as far as its state allows) and remove the folder."""
        p = self.calls.prefix
        if self.fmu is not None:
            try:
                if self._alive and not self._fatal:
                    self.fmu._functions[f"{p}Terminate"](self.fmu.component)  # status irrelevant
            finally:
                # after Fatal the FMI pseudo-code frees nothing: the instance and library
                # are left loaded
                if not self._fatal:
                    if self._alive:
                        self.fmu._functions[f"{p}FreeInstance"](self.fmu.component)
                    self.fmu.freeLibrary()
                self._alive = False
                self.fmu = None
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None
        self._bare.clear()  # its functions refer to the instance: no cycle outlives it

    def _experiment(self) -> tuple:
        """toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime."""
        return (bool(self.tolerance), self.tolerance or 0.0, self.start_time, True, self.stop_time)

    @property
    def compiled(self) -> bool | None:
        """Whether the instance runs compiled models: None if its FMU carries none (or it is
        not unzipped), False if it carries them but logged that it runs its plain Python."""
        if (
            self._dir is None
            or self._unzipped is None
            or not os.path.isfile(os.path.join(self._unzipped, "resources", MANIFEST_FILE))
        ):
            return None
        return not any(PLAIN_PYTHON in line for line in self.log)

    @property
    def unzip_dir(self) -> str | None:
        """The folder the FMU is unzipped into (None once removed)."""
        return self._dir

    def _model_identifier(self) -> str:
        if self.info.model_identifier is not None:  # read with the model description by resolve
            return self.info.model_identifier
        from fmpy import read_model_description

        return read_model_description(str(self.info.instance.fmu)).coSimulation.modelIdentifier

    def _load(self, slave_class, unzipped: str):
        """FMPy's ``slave_class`` on the FMU unpacked in ``unzipped``; a binary that cannot be
        loaded (a library it needs is missing, not a shared library) or lacks an FMI function is
        a one-line :class:`FmuFileError`."""
        try:
            cwd = os.getcwd()
        except OSError:
            cwd = None
        try:
            return slave_class(
                guid=self.info.guid,
                unzipDirectory=unzipped,
                modelIdentifier=self._model_identifier(),
                instanceName=self.name,
            )
        except Exception as exc:  # noqa: BLE001 - FMPy raises Exception and AttributeError
            raise self._not_loaded(exc, unzipped) from None
        finally:
            if cwd is not None and os.getcwd() != cwd:  # FMPy leaves a failed library's folder
                os.chdir(cwd)

    def _not_loaded(self, exc: Exception, unzipped: str) -> FmuFileError:
        """The one-line error of a binary FMPy could not load: the loader's reason."""
        from fmpy import sharedLibraryExtension

        from orchestration.fmi.inspect import _platform_folder

        folder = _platform_folder(self.info.fmi_version)
        binary = f"binaries/{folder}/{self._model_identifier()}{sharedLibraryExtension}"
        cause = exc.__context__ if isinstance(exc.__context__, OSError) else exc
        why = str(cause).replace(os.path.join(unzipped, binary) + ": ", "")
        why = why.replace(os.path.join(unzipped, binary), binary).strip() or repr(cause)
        if isinstance(exc, AttributeError) and "undefined symbol: " in why:
            why = f"it lacks the FMI function {why.rpartition('undefined symbol: ')[2]}"
        return FmuFileError(
            f"instance '{self.name}': {self.info.instance.fmu} cannot be loaded: its binary "
            f"'{binary}': {why.splitlines()[0]}"
        )

    def _logger(self):
        """The FMU's log messages into :attr:`log` (FMI 2.0 passes the instance name too: the
        status is the third argument from the end and the message the last, in both)."""
        log = self.log

        def logger(*args):
            status, message = args[-3], args[-1]
            text = message.decode(errors="replace") if message else ""
            log.append(f"[{STATUS_NAMES.get(status, status)}] {text}")

        return logger

    def _instantiate2(self) -> bool:
        """fmi2Instantiate through FMPy, logging on, with callbacks of this instance."""
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(self._logger())
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks = cb  # kept from the GC while the instance lives
        try:
            self.fmu.instantiate(loggingOn=True, callbacks=cb)
        except Exception:  # FMPy: "Failed to instantiate model"; the reason is in the log
            return False
        return True

    def _instantiate3(self) -> bool:
        """fmi3InstantiateCoSimulation as FMPy's instantiate calls it (logging on), but with the
        resource path's own bytes: FMPy encodes it as UTF-8, which a folder name need not be (a
        temporary folder with the byte 0xFF)."""
        fmu = self._loaded()
        fmu.logMessage = fmi3LogMessageCallback(self._logger())  # kept from the GC by FMPy's slot
        fmu.intermediateUpdate = fmi3IntermediateUpdateCallback()
        path = os.fsencode(os.path.join(fmu.unzipDirectory, "resources") + os.sep)
        name, token = fmu.instanceName.encode("utf-8"), fmu.guid.encode("utf-8")
        none = (ctypes.c_uint32 * 0)()
        args = (False, True, False, False, none, 0, None, fmu.logMessage, fmu.intermediateUpdate)
        fmu.component = fmu._functions["fmi3InstantiateCoSimulation"](name, token, path, *args)
        return bool(fmu.component)

    def _not_instantiated(self, call: str) -> FmuFileError:
        """The one-line error of an instantiation that failed: the FMU's last log line."""
        why = self.log[-1].strip() if self.log else f"{call} failed and logged nothing"
        return FmuFileError(
            f"instance '{self.name}': {self.info.instance.fmu} cannot be instantiated: {why}"
        )

    def _raw(self) -> None:
        # FMPy's fmi2*/fmi3* methods raise on any non-OK status and log; the ctypes functions
        # behind them (argument types already declared by FMPy) return the status for us to check
        fmu, p = self._loaded(), self.calls.prefix
        raw = fmu._functions
        self._enter = raw[f"{p}EnterInitializationMode"]
        self._exit = raw[f"{p}ExitInitializationMode"]
        self._setup = raw.get(f"{p}SetupExperiment")
        self._component = fmu.component
        # The calls of every step go through fresh function pointers of the same library without
        # declared argument types, and get arguments that are already ctypes objects of the exact
        # C types (the instance, arrays, size_t, doubles, booleans): ctypes then converts
        # nothing, which saves about 0.7-1 us a call (benchmarks/fmu_overhead.py)
        self._component_ptr = ctypes.c_void_p(fmu.component)
        self._do_step = self._function(f"{p}DoStep")

    def _loaded(self) -> Any:
        """The FMU's FMPy object, while it is loaded (from open to close)."""
        if self.fmu is None:
            raise RuntimeError(f"instance '{self.name}': its FMU is not loaded")
        return self.fmu

    def _function(self, name: str):
        function = self._loaded().dll[
            name
        ]  # item access makes a new pointer (attributes are cached)
        function.restype = ctypes.c_int
        return function

    def _check(self, status: int, call: str, time: float | None) -> None:
        if status > 1:
            if status == 4:
                self._fatal = True
            raise FmuCallError(self.name, call, time, status, list(self.log))

    # ------------------------------------------------------------------ variables
    def vr(self, name: str) -> int:
        return self.info.variables[name].value_reference

    def _family(self, name: str) -> str:
        return self.calls.family(self.info.variables[name])

    def _set_start_values(self) -> None:
        """Set the instance's parameters and start values: one Set<Type> call per call family."""
        by_family: dict[str, tuple[list[int], list]] = {}
        for name, value in self.info.instance.parameters.items():
            v = self.info.variables[name]
            vrs, vals = by_family.setdefault(self.calls.family(v), ([], []))
            vrs.append(v.value_reference)
            vals.append(python_value(v.type, value))
        for family, (vrs, vals) in by_family.items():
            try:
                getattr(self.fmu, f"set{family}")(vrs, vals)
            except FMICallException as exc:
                call = f"{self.calls.prefix}Set{family} (start values)"
                self._check(exc.status, call, self.start_time)

    def _array_call(self, function, names: Sequence[str], ctype) -> tuple[Callable, Any]:
        """``function`` bound to the instance, the value references of ``names``, their number
        and a new array of ``ctype`` (and the number of values, FMI 3.0): a call without
        arguments, and the array."""
        n = len(names)
        vrs = (ctypes.c_uint * n)(*[self.vr(x) for x in names])
        vals, size = (ctype * n)(), ctypes.c_size_t(n)
        counted = (size,) if self.calls.counted else ()
        return partial(function, self._component_ptr, vrs, size, vals, *counted), vals

    def real_reader(self, names: Sequence[str]):
        """A function returning the current values of ``names`` (one raw Get<Real> call)."""
        name = f"{self.calls.prefix}Get{self.calls.real}"
        get, vals = self._array_call(self._function(name), names, ctypes.c_double)
        check = self._check

        def read(time: float | None = None) -> ctypes.Array:
            status = get()
            if status > 1:
                check(status, name, time)
            return vals

        self._bare[read] = Bare(get, self._status_check(name), vals)
        return read

    def real_writer(self, names: Sequence[str]):
        """A function setting ``names`` from a sequence of floats (one raw Set<Real> call)."""
        name = f"{self.calls.prefix}Set{self.calls.real}"
        set_, vals = self._array_call(self._function(name), names, ctypes.c_double)
        check = self._check

        def write(values, time: float | None = None) -> None:
            vals[:] = values
            status = set_()
            if status > 1:
                check(status, name, time)

        self._bare[write] = Bare(set_, self._status_check(name), vals)
        return write

    def _status_check(self, name: str) -> Callable[[int, float], None]:
        """``check(status, time)``: raises for a status of call ``name`` above Warning."""
        check = self._check

        def status_check(status: int, time: float) -> None:
            if status > 1:
                check(status, name, time)

        return status_check

    def bare(self, function: Callable) -> Bare:
        """The FMI call behind a real reader, real writer or stepper this instance made."""
        return self._bare[function]

    def _typed_plan(self, names: Sequence[str], direction: str) -> list[tuple]:
        """Per call family present in ``names``: (call name, conversion, positions in ``names``,
        the bound raw call, its array)."""
        c = self.calls
        plan = []
        for family in c.families({self._family(x) for x in names}):
            pos = [k for k, x in enumerate(names) if self._family(x) == family]
            name = f"{c.prefix}{direction}{family}"
            convert = (c.from_c if direction == "Get" else c.to_c)[family]
            call, vals = self._array_call(
                self._function(name), [names[k] for k in pos], c.ctype[family]
            )
            plan.append((name, convert, pos, call, vals))
        return plan

    def typed_reader(self, names: Sequence[str]):
        """A function returning the current values of ``names``, of any type, as a list of
        Python values in the order of ``names`` (float; int for Integer and Enumeration; bool;
        str): one raw Get<Type> call per call family present."""
        plan = self._typed_plan(names, "Get")
        check, width = self._check, len(names)

        def read(time: float | None = None) -> list:
            out = [None] * width
            for call, convert, pos, get, vals in plan:
                status = get()
                if status > 1:
                    check(status, call, time)
                for k, v in zip(pos, convert(vals)):
                    out[k] = v
            return out

        return read

    def typed_writer(self, names: Sequence[str]):
        """A function setting ``names``, of any type, from a sequence of Python values in the
        order of ``names``: one raw Set<Type> call per call family present."""
        plan = self._typed_plan(names, "Set")
        check = self._check

        def write(values, time: float | None = None) -> None:
            for call, convert, pos, set_, vals in plan:
                # the array keeps the encoded strings alive until the next write
                vals[:] = [convert(values[k]) for k in pos]
                status = set_()
                if status > 1:
                    check(status, call, time)

        return write

    # ------------------------------------------------------------------ calls
    def enter_initialization(self) -> None:
        """EnterInitializationMode (FMI 3.0: with the experiment's times and tolerance)."""
        args = self._experiment() if self.calls.setup_in_enter else ()
        call = f"{self.calls.prefix}EnterInitializationMode"
        self._check(self._enter(self._component, *args), call, self.start_time)

    def exit_initialization(self) -> None:
        call = f"{self.calls.prefix}ExitInitializationMode"
        self._check(self._exit(self._component), call, self.start_time)

    def stepper(self):
        """A function ``step(t, h)`` calling the raw DoStep with status checks."""
        return self._step_function(True, 1)

    # ------------------------------------------------------------------ rollback
    def trial_stepper(self):
        """A function ``step(t, h) -> status`` for steps that may be rolled back: the raw DoStep
        with noSetFMUStatePriorToCurrentPoint false; returns OK (0), Warning (1) or Discard (2)
        and raises on Error and Fatal."""
        return self._step_function(False, 2)

    def _step_function(self, no_set_prior: bool, worst_accepted: int):
        """``step(t, h) -> status``: DoStep with ready ctypes arguments; a status above
        ``worst_accepted`` raises; fmi3DoStep's terminateSimulation is kept for
        :meth:`terminated`."""
        check, name = self._check, f"{self.calls.prefix}DoStep"
        t_, h_, flag = ctypes.c_double(), ctypes.c_double(), self.calls.flag_type(no_set_prior)
        term = ctypes.c_bool() if self.calls.step_reports_terminate else None
        outputs: tuple = ()
        if term is not None:  # eventHandlingNeeded, terminateSimulation, earlyReturn, lastTime
            outputs = tuple(ctypes.byref(x) for x in (ctypes.c_bool(), term, ctypes.c_bool()))
            outputs += (ctypes.byref(ctypes.c_double()),)
        do = partial(self._do_step, self._component_ptr, t_, h_, flag, *outputs)
        me = self

        def after(status: int, t: float) -> None:
            """A status other than OK: note terminateSimulation, raise above the accepted."""
            if term is not None:
                me._terminate_requested = term.value
            if status > worst_accepted:
                check(status, name, t)

        def step(t: float, h: float) -> int:
            t_.value = t
            h_.value = h
            status = do()
            if status:
                after(status, t)
            return status

        self._bare[step] = Bare(do, after, None, t_, h_)
        return step

    def _state_call(self, verb: str) -> Any:
        return self._loaded()._functions[f"{self.calls.prefix}{verb}{self.calls.state}"]

    def get_state(self, time: float | None = None):
        """fmi2GetFMUstate (fmi3GetFMUState): a new saved state (free it with
        :meth:`free_state`)."""
        state = self.calls.state_type()
        status = self._state_call("Get")(self._component, ctypes.byref(state))
        self._check(status, f"{self.calls.prefix}Get{self.calls.state}", time)
        return state

    def set_state(self, state, time: float | None = None) -> None:
        """fmi2SetFMUstate (fmi3SetFMUState): restore a saved state."""
        status = self._state_call("Set")(self._component, state)
        self._check(status, f"{self.calls.prefix}Set{self.calls.state}", time)

    def free_state(self, state) -> None:
        """fmi2FreeFMUstate (fmi3FreeFMUState); status ignored: nothing is left to do about a
        failure."""
        if self.fmu is not None and state:
            self._state_call("Free")(self._component, ctypes.byref(state))

    def terminated(self) -> bool:
        """Whether the FMU asked to end the simulation, after a step that did not return OK:
        fmi3DoStep's terminateSimulation, fmi2GetBooleanStatus(fmi2Terminated) (False if the
        FMU cannot say)."""
        if self.calls.step_reports_terminate:
            return bool(self._terminate_requested)
        value = fmi2Boolean(0)
        if self.fmu is None:
            return False
        try:
            status = self.fmu._functions["fmi2GetBooleanStatus"](
                self._component, fmi2Terminated, ctypes.byref(value)
            )
        except (KeyError, AttributeError):
            return False
        return status <= 1 and bool(value.value)
