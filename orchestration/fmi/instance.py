"""One FMU instance on FMPy's ``FMU2Slave``, as a context manager that leaks nothing.

``FmuInstance`` unzips the FMU into its own temporary folder (:mod:`orchestration.fmi.unzip`:
marked as this process's, members checked by their declared sizes), instantiates it with logging
on and a logger of its own (messages kept per instance, see fmus/README.md on FMPy's global
proxy), sets up the experiment with start and stop time, sets parameters, and on exit terminates,
frees the instance and removes the folder, also when a call failed. The hot path uses FMPy's raw FMI
functions with preallocated ctypes arrays; every status is checked and a failure raises
:class:`FmuCallError` naming the instance, the call, the simulation time and the FMU's log.
"""

from __future__ import annotations

import ctypes
import os
import shutil
from typing import Any, Sequence

from fmpy import calloc, free
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2False,
    fmi2FMUstate,
    fmi2Terminated,
    fmi2True,
)

from orchestration.errors import STATUS_NAMES, FmuCallError, FmuFileError
from orchestration.fmi.inspect import InstanceInfo
from orchestration.fmi.types import CALL, CALLS, CTYPE, FROM_C, TO_C, python_value
from orchestration.fmi.unzip import unzip_fmu
from orchestration.fmu_runtime.loader import MANIFEST_FILE, PLAIN_PYTHON

# the call families, C types and conversions by variable type (one place for every layer)
_CALL, _CALLS, _CTYPE, _FROM_C, _TO_C = CALL, CALLS, CTYPE, FROM_C, TO_C


class FmuInstance:
    """Lifecycle of one FMU instance (use ``with``); an FMI 3.0 FMU gets an
    :class:`~orchestration.fmi.instance3.FmuInstance3`, which has the same methods."""

    def __new__(cls, info: InstanceInfo, *args, **kwargs):
        if cls is FmuInstance and info.fmi_version.startswith("3"):
            from orchestration.fmi.instance3 import FmuInstance3

            return super().__new__(FmuInstance3)
        return super().__new__(cls)

    def __init__(
        self,
        info: InstanceInfo,
        start_time: float,
        stop_time: float,
        tolerance: float | None = None,
    ) -> None:
        self.info = info
        self.name = info.instance.name
        self.start_time = start_time
        self.stop_time = stop_time
        self.tolerance = tolerance
        self.log: list[str] = []
        self._dir: str | None = None  # the marked folder made for the FMU, removed at close
        self._unzipped: str | None = None  # the FMU's files, in it
        self.fmu: FMU2Slave | None = None
        self._alive = False
        self._fatal = False

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "FmuInstance":
        try:
            self._dir, self._unzipped = unzip_fmu(
                self.info.instance.fmu, str(self.info.instance.fmu)
            )
            self.fmu = self._load(FMU2Slave, self._unzipped)
            self._callbacks = self._make_callbacks()
            try:
                self.fmu.instantiate(loggingOn=True, callbacks=self._callbacks)
            except Exception:  # FMPy: "Failed to instantiate model"; the reason is in the log
                raise self._not_instantiated("fmi2Instantiate") from None
            self._alive = True
            self._raw()
            self._check(
                self._setup(
                    self.fmu.component,
                    fmi2True if self.tolerance else fmi2False,
                    self.tolerance or 0.0,
                    self.start_time,
                    fmi2True,
                    self.stop_time,
                ),
                "fmi2SetupExperiment",
                self.start_time,
            )
            self._set_start_values()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Terminate and free the instance (as far as its state allows) and remove the folder."""
        if self.fmu is not None:
            try:
                if self._alive and not self._fatal:
                    self.fmu._functions["fmi2Terminate"](self.fmu.component)  # status irrelevant
            finally:
                # after fmi2Fatal the FMI pseudo-code frees nothing: the instance and library
                # are left loaded
                if not self._fatal:
                    if self._alive:
                        self.fmu._functions["fmi2FreeInstance"](self.fmu.component)
                    self.fmu.freeLibrary()
                self._alive = False
                self.fmu = None
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None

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

    def _make_callbacks(self) -> fmi2CallbackFunctions:
        log = self.log

        def logger(env, name, status, category, message):
            text = message.decode(errors="replace") if message else ""
            log.append(f"[{STATUS_NAMES.get(status, status)}] {text}")

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        return cb

    def _not_instantiated(self, call: str) -> FmuFileError:
        """The one-line error of an instantiation that failed: the FMU's last log line."""
        why = self.log[-1].strip() if self.log else f"{call} failed and logged nothing"
        return FmuFileError(
            f"instance '{self.name}': {self.info.instance.fmu} cannot be instantiated: {why}"
        )

    def _raw(self) -> None:
        # FMPy's fmi2* methods raise on any non-OK status and log; the ctypes functions behind
        # them (argument types already declared by FMPy) return the status for us to check
        fmu = self._loaded()
        raw = fmu._functions
        self._enter = raw["fmi2EnterInitializationMode"]
        self._exit = raw["fmi2ExitInitializationMode"]
        self._setup = raw["fmi2SetupExperiment"]
        self._component = fmu.component
        # The calls of every step go through fresh function pointers of the same library without
        # declared argument types, and get arguments that are already ctypes objects of the exact
        # C types (fmi2Component, arrays, size_t, fmi2Real, fmi2Boolean): ctypes then converts
        # nothing, which saves about 0.7-1 us a call (benchmarks/fmu_overhead.py)
        self._component_ptr = ctypes.c_void_p(fmu.component)
        self._get_real = self._bare("fmi2GetReal")
        self._set_real = self._bare("fmi2SetReal")
        self._do_step = self._bare("fmi2DoStep")

    def _loaded(self) -> Any:
        """The FMU's FMPy object, while it is loaded (from open to close)."""
        if self.fmu is None:
            raise RuntimeError(f"instance '{self.name}': its FMU is not loaded")
        return self.fmu

    def _bare(self, name: str):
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

    def _set_start_values(self) -> None:
        """Set the instance's parameters and start values: one fmi2Set<Type> call per type."""
        by_type: dict[str, tuple[list[int], list]] = {}
        for name, value in self.info.instance.parameters.items():
            v = self.info.variables[name]
            vrs, vals = by_type.setdefault(v.type, ([], []))
            vrs.append(v.value_reference)
            vals.append(python_value(v.type, value))
        for typ, (vrs, vals) in by_type.items():
            call = CALL.get(typ, "String")
            try:
                getattr(self.fmu, f"set{call}")(vrs, vals)
            except FMICallException as exc:
                self._check(exc.status, f"fmi2Set{typ} (start values)", self.start_time)

    def real_reader(self, names: Sequence[str]):
        """A function returning the current values of ``names`` (one raw fmi2GetReal call)."""
        n = len(names)
        vrs = (ctypes.c_uint * n)(*[self.vr(x) for x in names])
        vals = (ctypes.c_double * n)()
        size = ctypes.c_size_t(n)
        get, comp, check = self._get_real, self._component_ptr, self._check

        def read(time: float | None = None) -> ctypes.Array:
            status = get(comp, vrs, size, vals)
            if status > 1:
                check(status, "fmi2GetReal", time)
            return vals

        return read

    def real_writer(self, names: Sequence[str]):
        """A function setting ``names`` from a sequence of floats (one raw fmi2SetReal call)."""
        n = len(names)
        vrs = (ctypes.c_uint * n)(*[self.vr(x) for x in names])
        vals = (ctypes.c_double * n)()
        size = ctypes.c_size_t(n)
        set_, comp, check = self._set_real, self._component_ptr, self._check

        def write(values, time: float | None = None) -> None:
            vals[:] = values
            status = set_(comp, vrs, size, vals)
            if status > 1:
                check(status, "fmi2SetReal", time)

        return write

    def typed_reader(self, names: Sequence[str]):
        """A function returning the current values of ``names``, of any FMI 2.0 type, as a list of
        Python values in the order of ``names`` (float; int for Integer and Enumeration; bool;
        str): one raw fmi2Get<Type> call per type present, each with its own value references."""
        groups = [
            (call, [k for k, x in enumerate(names) if _CALL[self._type(x)] == call])
            for call in _CALLS
        ]
        plan = []
        for call, pos in groups:
            if not pos:
                continue
            n = len(pos)
            vrs = (ctypes.c_uint * n)(*[self.vr(names[k]) for k in pos])
            vals = (_CTYPE[call] * n)()
            plan.append(
                (
                    f"fmi2Get{call}",
                    _FROM_C[call],
                    pos,
                    self._bare(f"fmi2Get{call}"),
                    vrs,
                    ctypes.c_size_t(n),
                    vals,
                )
            )
        comp, check, width = self._component_ptr, self._check, len(names)

        def read(time: float | None = None) -> list:
            out = [None] * width
            for call, convert, pos, get, vrs, size, vals in plan:
                status = get(comp, vrs, size, vals)
                if status > 1:
                    check(status, call, time)
                for k, v in zip(pos, convert(vals)):
                    out[k] = v
            return out

        return read

    def typed_writer(self, names: Sequence[str]):
        """A function setting ``names``, of any FMI 2.0 type, from a sequence of Python values in
        the order of ``names``: one raw fmi2Set<Type> call per type present."""
        plan = []
        for call in _CALLS:
            pos = [k for k, x in enumerate(names) if _CALL[self._type(x)] == call]
            if not pos:
                continue
            n = len(pos)
            vrs = (ctypes.c_uint * n)(*[self.vr(names[k]) for k in pos])
            plan.append(
                (
                    f"fmi2Set{call}",
                    _TO_C[call],
                    pos,
                    self._bare(f"fmi2Set{call}"),
                    vrs,
                    ctypes.c_size_t(n),
                    (_CTYPE[call] * n)(),
                )
            )
        comp, check = self._component_ptr, self._check

        def write(values, time: float | None = None) -> None:
            for call, convert, pos, set_, vrs, size, vals in plan:
                # the array keeps the encoded strings alive until the next write
                vals[:] = [convert(values[k]) for k in pos]
                status = set_(comp, vrs, size, vals)
                if status > 1:
                    check(status, call, time)

        return write

    def _type(self, name: str) -> str:
        return self.info.variables[name].type

    # ------------------------------------------------------------------ calls
    def enter_initialization(self) -> None:
        self._check(self._enter(self._component), "fmi2EnterInitializationMode", self.start_time)

    def exit_initialization(self) -> None:
        self._check(self._exit(self._component), "fmi2ExitInitializationMode", self.start_time)

    def stepper(self):
        """A function ``step(t, h)`` calling the raw fmi2DoStep with status checks."""
        return self._step_function(fmi2True, 1)

    # ------------------------------------------------------------------ rollback
    def trial_stepper(self):
        """A function ``step(t, h) -> status`` for steps that may be rolled back: the raw fmi2DoStep
        with noSetFMUStatePriorToCurrentPoint = fmi2False; returns OK (0), Warning (1) or Discard
        (2) and raises on Error and Fatal."""
        return self._step_function(fmi2False, 2)

    def _step_function(self, no_set_prior: int, worst_accepted: int):
        """``step(t, h) -> status``: fmi2DoStep with ready ctypes arguments; a status above
        ``worst_accepted`` raises."""
        do, comp, check = self._do_step, self._component_ptr, self._check
        t_, h_, flag = ctypes.c_double(), ctypes.c_double(), ctypes.c_int(no_set_prior)

        def step(t: float, h: float) -> int:
            t_.value = t
            h_.value = h
            status = do(comp, t_, h_, flag)
            if status > worst_accepted:
                check(status, "fmi2DoStep", t)
            return status

        return step

    #: the FMU-state calls and their state type (FMI 3.0: :class:`FmuInstance3` has its own)
    _STATE_CALLS = ("fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate")
    _STATE_TYPE = fmi2FMUstate

    def get_state(self, time: float | None = None):
        """fmi2GetFMUstate (fmi3GetFMUState): a new saved state (free it with
        :meth:`free_state`)."""
        state = self._STATE_TYPE()
        call = self._STATE_CALLS[0]
        self._check(
            self._loaded()._functions[call](self._component, ctypes.byref(state)), call, time
        )
        return state

    def set_state(self, state, time: float | None = None) -> None:
        """fmi2SetFMUstate (fmi3SetFMUState): restore a saved state."""
        call = self._STATE_CALLS[1]
        self._check(self._loaded()._functions[call](self._component, state), call, time)

    def free_state(self, state) -> None:
        """fmi2FreeFMUstate (fmi3FreeFMUState); status ignored: nothing is left to do about a
        failure."""
        if self.fmu is not None and state:
            self.fmu._functions[self._STATE_CALLS[2]](self._component, ctypes.byref(state))

    def terminated(self) -> bool:
        """fmi2GetBooleanStatus(fmi2Terminated), after a step returned fmi2Discard (False if the FMU
        cannot say)."""
        value = fmi2Boolean(fmi2False)
        if self.fmu is None:
            return False
        try:
            status = self.fmu._functions["fmi2GetBooleanStatus"](
                self._component, fmi2Terminated, ctypes.byref(value)
            )
        except (KeyError, AttributeError):
            return False
        return status <= 1 and bool(value.value)
