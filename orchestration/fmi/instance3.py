"""One FMI 3.0 co-simulation instance on FMPy's ``FMU3Slave``, with the interface of
:class:`~orchestration.fmi.instance.FmuInstance` (which hands an FMU of FMI 3.0 to this class), so
that the master needs no FMI-3-specific code.

The differences it hides: FMI 3.0 has no fmi2SetupExperiment (start, stop time and tolerance go to
fmi3EnterInitializationMode, called by :meth:`enter_initialization`; start values are set right
after instantiation), its get and set calls take the number of values besides the number of value
references, its types are Float64, Int32, ... (the variable's ``fmi_type``; ``type`` is the FMI 2.0
family the master works with), fmi3DoStep reports ``terminateSimulation`` itself (kept for
:meth:`terminated`), and logging goes through a log-message callback of this instance.
"""

from __future__ import annotations

import ctypes
import os
import shutil
from typing import Any, Sequence

from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import (
    FMU3Slave,
    fmi3FMUState,
    fmi3IntermediateUpdateCallback,
    fmi3LogMessageCallback,
)

from orchestration.errors import STATUS_NAMES
from orchestration.fmi.instance import FmuInstance
from orchestration.fmi.types import python_value
from orchestration.fmi.unzip import unzip_fmu

#: the FMI 3.0 call of each type, its C type, and conversions from and to Python values
_CTYPE3: dict[str, type[ctypes._SimpleCData[Any]]] = {
    "Float64": ctypes.c_double,
    "Float32": ctypes.c_float,
    "Int8": ctypes.c_int8,
    "UInt8": ctypes.c_uint8,
    "Int16": ctypes.c_int16,
    "UInt16": ctypes.c_uint16,
    "Int32": ctypes.c_int32,
    "UInt32": ctypes.c_uint32,
    "Int64": ctypes.c_int64,
    "UInt64": ctypes.c_uint64,
    "Boolean": ctypes.c_bool,
    "String": ctypes.c_char_p,
}


def _call3(fmi_type: str) -> str:
    """The FMI 3.0 get/set family of a variable type (an Enumeration is an Int64)."""
    return "Int64" if fmi_type == "Enumeration" else fmi_type


def _from_c(call: str):
    if call == "Boolean":
        return lambda a: [bool(v) for v in a]
    if call == "String":
        return lambda a: ["" if v is None else v.decode("utf-8", "replace") for v in a]
    return lambda a: a[:]


def _to_c(call: str):
    if call in ("Float64", "Float32"):
        return float
    if call == "Boolean":
        return bool
    if call == "String":
        return lambda v: str(v).encode("utf-8")
    return int


class FmuInstance3(FmuInstance):
    """Lifecycle of one FMI 3.0 co-simulation instance (use ``with``)."""

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "FmuInstance3":
        try:
            self._dir, self._unzipped = unzip_fmu(
                self.info.instance.fmu, str(self.info.instance.fmu)
            )
            self.fmu = self._load(FMU3Slave, self._unzipped)
            self._terminate_requested = False
            if not self._instantiate():  # the reason is in the log
                raise self._not_instantiated("fmi3InstantiateCoSimulation")
            self._alive = True
            self._raw()
            self._set_start_values()
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        """Terminate and free the instance (as far as its state allows) and remove the folder."""
        if self.fmu is not None:
            try:
                if self._alive and not self._fatal:
                    self.fmu._functions["fmi3Terminate"](self.fmu.component)  # status irrelevant
            finally:
                if not self._fatal:  # after fmi3Fatal nothing is freed (as for FMI 2.0)
                    if self._alive:
                        self.fmu._functions["fmi3FreeInstance"](self.fmu.component)
                    self.fmu.freeLibrary()
                self._alive = False
                self.fmu = None
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None

    def _instantiate(self) -> bool:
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

    def _logger(self):
        log = self.log

        def logger(env, status, category, message):
            text = message.decode(errors="replace") if message else ""
            log.append(f"[{STATUS_NAMES.get(status, status)}] {text}")

        return logger

    def _raw(self) -> None:
        fmu = self._loaded()
        raw = fmu._functions
        self._enter = raw["fmi3EnterInitializationMode"]
        self._exit = raw["fmi3ExitInitializationMode"]
        self._component = fmu.component
        self._component_ptr = ctypes.c_void_p(fmu.component)
        self._get_real = self._bare("fmi3GetFloat64")
        self._set_real = self._bare("fmi3SetFloat64")
        self._do_step = self._bare("fmi3DoStep")

    # ------------------------------------------------------------------ variables
    def _fmi_type(self, name: str) -> str:
        v = self.info.variables[name]
        return v.fmi_type or v.type

    def _set_start_values(self) -> None:
        by_call: dict[str, tuple[list[int], list]] = {}
        for name, value in self.info.instance.parameters.items():
            call = _call3(self._fmi_type(name))
            vrs, vals = by_call.setdefault(call, ([], []))
            vrs.append(self.vr(name))
            vals.append(python_value(self.info.variables[name].type, value))
        for call, (vrs, vals) in by_call.items():
            try:
                getattr(self.fmu, f"set{call}")(vrs, vals)
            except FMICallException as exc:
                self._check(exc.status, f"fmi3Set{call} (start values)", self.start_time)

    def _array_call(self, names: Sequence[str], function):
        """``(vrs, n, vals, size)`` ctypes arguments and the function for ``names`` (Float64)."""
        n = len(names)
        vrs = (ctypes.c_uint * n)(*[self.vr(x) for x in names])
        return function, vrs, ctypes.c_size_t(n), (ctypes.c_double * n)()

    def real_reader(self, names: Sequence[str]):
        """A function returning the current values of ``names`` (one raw fmi3GetFloat64 call)."""
        get, vrs, size, vals = self._array_call(names, self._get_real)
        comp, check = self._component_ptr, self._check

        def read(time: float | None = None) -> ctypes.Array:
            status = get(comp, vrs, size, vals, size)
            if status > 1:
                check(status, "fmi3GetFloat64", time)
            return vals

        return read

    def real_writer(self, names: Sequence[str]):
        """A function setting ``names`` from a sequence of floats (one raw fmi3SetFloat64 call)."""
        set_, vrs, size, vals = self._array_call(names, self._set_real)
        comp, check = self._component_ptr, self._check

        def write(values, time: float | None = None) -> None:
            vals[:] = values
            status = set_(comp, vrs, size, vals, size)
            if status > 1:
                check(status, "fmi3SetFloat64", time)

        return write

    def _typed_plan(self, names: Sequence[str], prefix: str):
        calls = sorted({_call3(self._fmi_type(x)) for x in names})
        plan = []
        for call in calls:
            pos = [k for k, x in enumerate(names) if _call3(self._fmi_type(x)) == call]
            n = len(pos)
            plan.append(
                (
                    f"fmi3{prefix}{call}",
                    (_from_c if prefix == "Get" else _to_c)(call),
                    pos,
                    self._bare(f"fmi3{prefix}{call}"),
                    (ctypes.c_uint * n)(*[self.vr(names[k]) for k in pos]),
                    ctypes.c_size_t(n),
                    (_CTYPE3[call] * n)(),
                )
            )
        return plan

    def typed_reader(self, names: Sequence[str]):
        """A function returning the current values of ``names``, of any type, as Python values in
        the order of ``names``: one raw fmi3Get<Type> call per type present."""
        plan = self._typed_plan(names, "Get")
        comp, check, width = self._component_ptr, self._check, len(names)

        def read(time: float | None = None) -> list:
            out = [None] * width
            for call, convert, pos, get, vrs, size, vals in plan:
                status = get(comp, vrs, size, vals, size)
                if status > 1:
                    check(status, call, time)
                for k, v in zip(pos, convert(vals)):
                    out[k] = v
            return out

        return read

    def typed_writer(self, names: Sequence[str]):
        """A function setting ``names``, of any type, from Python values in the order of
        ``names``: one raw fmi3Set<Type> call per type present."""
        plan = self._typed_plan(names, "Set")
        comp, check = self._component_ptr, self._check

        def write(values, time: float | None = None) -> None:
            for call, convert, pos, set_, vrs, size, vals in plan:
                vals[:] = [convert(values[k]) for k in pos]
                status = set_(comp, vrs, size, vals, size)
                if status > 1:
                    check(status, call, time)

        return write

    # ------------------------------------------------------------------ calls
    def enter_initialization(self) -> None:
        tol = self.tolerance
        self._check(
            self._enter(
                self._component,
                bool(tol),
                tol or 0.0,
                self.start_time,
                True,
                self.stop_time,
            ),
            "fmi3EnterInitializationMode",
            self.start_time,
        )

    def exit_initialization(self) -> None:
        self._check(self._exit(self._component), "fmi3ExitInitializationMode", self.start_time)

    def _step_function(self, no_set_prior: int, worst_accepted: int):
        """``step(t, h) -> status``: fmi3DoStep with ready ctypes arguments; a status above
        ``worst_accepted`` raises; terminateSimulation is kept for :meth:`terminated`."""
        do, comp, check = self._do_step, self._component_ptr, self._check
        t_, h_, flag = ctypes.c_double(), ctypes.c_double(), ctypes.c_bool(no_set_prior)
        event, term, early, last = (
            ctypes.c_bool(),
            ctypes.c_bool(),
            ctypes.c_bool(),
            ctypes.c_double(),
        )
        refs = [ctypes.byref(x) for x in (event, term, early, last)]
        me = self

        def step(t: float, h: float) -> int:
            t_.value = t
            h_.value = h
            status = do(comp, t_, h_, flag, *refs)
            if status:
                me._terminate_requested = term.value
                if status > worst_accepted:
                    check(status, "fmi3DoStep", t)
            return status

        return step

    # ------------------------------------------------------------------ rollback
    _STATE_CALLS = ("fmi3GetFMUState", "fmi3SetFMUState", "fmi3FreeFMUState")
    _STATE_TYPE = fmi3FMUState

    def terminated(self) -> bool:
        """terminateSimulation of the last fmi3DoStep that did not return OK."""
        return bool(self._terminate_requested)
