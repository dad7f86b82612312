"""A raw FMI host for tests/test_fmu_guard.py: FMPy's ctypes functions called directly (every
status returned, nothing raised), with one interface for FMI 2.0 and 3.0.

Scenarios whose call sequences crash a host if the FMU dereferences a bad pointer run in a child
process: ``python fmu_guard_host.py SCENARIO VERSION FMU`` prints one JSON object of what it saw.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import sys
from pathlib import Path

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2CoSimulation,
)
from fmpy.fmi3 import FMU3Slave, fmi3IntermediateUpdateCallback, fmi3LogMessageCallback

#: the calls whose names differ between the versions
_NAMES = {
    2: {"get": "fmi2GetReal", "set": "fmi2SetReal", "state": "FMUstate", "de": "DeSerialize"},
    3: {"get": "fmi3GetFloat64", "set": "fmi3SetFloat64", "state": "FMUState", "de": "Deserialize"},
}


class RawHost:
    """One instance of the FMU at ``path`` (FMI ``version`` 2 or 3), unzipped into ``unzip_dir``
    (a new temporary folder if None); ``messages`` holds (status, text) of everything logged."""

    def __init__(self, path, version: int, unzip_dir=None, name: str = "x") -> None:
        md = read_model_description(str(path))
        self.v = version
        self.guid = md.guid
        self.dir = extract(str(path), unzipdir=unzip_dir)
        self.messages: list[tuple[int, str]] = []
        cls = FMU2Slave if version == 2 else FMU3Slave
        self.fmu = cls(
            guid=md.guid,
            unzipDirectory=self.dir,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.f = self.fmu._functions
        self.n = _NAMES[version]
        self._byte = ctypes.c_char if version == 2 else ctypes.c_uint8  # fmi2Byte, fmi3Byte
        self.c = ctypes.c_void_p(self._instantiate(name))

    def _log(self, status: int, message: bytes) -> None:
        self.messages.append((status, message.decode(errors="replace") if message else ""))

    def _instantiate(self, name: str):
        if self.v == 2:
            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(lambda env, n, st, cat, msg: self._log(st, msg))
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            self._keep = cb
            uri = Path(self.dir, "resources").as_uri()  # bytes of the path as %XX escapes
            return self.f["fmi2Instantiate"](
                name.encode(),
                fmi2CoSimulation,
                self.guid.encode(),
                uri.encode(),
                ctypes.byref(cb),
                0,
                1,
            )
        self._keep = fmi3LogMessageCallback(lambda env, st, cat, msg: self._log(st, msg))
        path = os.fsencode(os.path.join(self.dir, "resources") + os.sep)  # the path's own bytes
        return self.f["fmi3InstantiateCoSimulation"](
            name.encode(),
            self.guid.encode(),
            path,
            False,
            True,
            False,
            False,
            None,
            0,
            None,
            self._keep,
            fmi3IntermediateUpdateCallback(),
        )

    def call(self, name: str, *args) -> int:
        return self.f[f"fmi{self.v}{name}"](self.c, *args)

    def last(self) -> str:
        return self.messages[-1][1] if self.messages else ""

    # ------------------------------------------------------------------ lifecycle
    def enter(self, start: float = 0.0) -> int:
        if self.v == 2:
            status = self.call("SetupExperiment", 0, 0.0, start, 0, 0.0)
            return status or self.call("EnterInitializationMode")
        return self.call("EnterInitializationMode", False, 0.0, start, False, 0.0)

    def init(self, start: float = 0.0) -> int:
        return self.enter(start) or self.call("ExitInitializationMode")

    def step(self, t: float, h: float) -> int:
        if self.v == 2:
            return self.call("DoStep", t, h, 1)
        flags = [ctypes.c_bool() for _ in range(3)]
        last = ctypes.c_double()
        return self.call("DoStep", t, h, False, *map(ctypes.byref, flags), ctypes.byref(last))

    def free(self) -> None:
        """fmi2FreeInstance / fmi3FreeInstance; the library stays loaded."""
        self.f[f"fmi{self.v}FreeInstance"](self.c)

    def close(self) -> None:
        self.fmu.freeLibrary()
        shutil.rmtree(self.dir, ignore_errors=True)

    # ------------------------------------------------------------------ variables
    def get(self, name: str) -> tuple[int, float]:
        value = ctypes.c_double()
        vr = (ctypes.c_uint * 1)(self.vr[name])
        status = self.f[self.n["get"]](self.c, vr, 1, ctypes.byref(value), *([1] * (self.v == 3)))
        return status, value.value

    def set(self, name: str, value: float) -> int:
        vr = (ctypes.c_uint * 1)(self.vr[name])
        values = (ctypes.c_double * 1)(value)
        return self.f[self.n["set"]](self.c, vr, 1, values, *([1] * (self.v == 3)))

    # ------------------------------------------------------------------ states
    def get_state(self, state: ctypes.c_void_p) -> int:
        """GetFMUstate into ``state`` (NULL: a new one; else overwritten)."""
        return self.call(f"Get{self.n['state']}", ctypes.byref(state))

    def set_state(self, state: ctypes.c_void_p) -> int:
        return self.call(f"Set{self.n['state']}", state)

    def free_state(self, state: ctypes.c_void_p) -> int:
        return self.call(f"Free{self.n['state']}", ctypes.byref(state))

    def serialize(self, state: ctypes.c_void_p) -> bytes | None:
        size = ctypes.c_size_t()
        if self.call(f"Serialized{self.n['state']}Size", state, ctypes.byref(size)):
            return None
        buf = (self._byte * size.value)()
        if self.call(f"Serialize{self.n['state']}", state, buf, size):
            return None
        return bytes(buf)

    def deserialize(self, data: bytes) -> ctypes.c_void_p | None:
        state = ctypes.c_void_p()
        buf = (self._byte * len(data)).from_buffer_copy(data)
        status = self.call(f"{self.n['de']}{self.n['state']}", buf, len(data), ctypes.byref(state))
        return None if status else state


# ------------------------------------------------------------------ child-process scenarios
def bad_pointers(path, version: int) -> dict:
    """Calls with a NULL instance and with a freed one; then the live instance still steps."""
    h = RawHost(path, version, name="live")
    h.init()
    live = h.c
    h.c = ctypes.c_void_p(None)
    seen = {
        "null": [h.step(0.0, 1e-3), h.get("y")[0], h.set("u", 1.0), h.call("Terminate")],
        "null_state": h.get_state(ctypes.c_void_p()),
    }
    h.free()  # FreeInstance(NULL): nothing to do
    g = RawHost(path, version, name="freed")
    g.init()
    g.free()
    seen["freed"] = [g.step(0.0, 1e-3), g.get("y")[0], g.call("Terminate"), g.call("Reset")]
    g.free()  # a second FreeInstance of the same pointer
    h.c = live
    seen["live_step"] = h.step(0.0, 1e-3)
    seen["messages"] = len(g.messages) + len(h.messages)
    h.free()
    return seen


def failed_reset(path, version: int) -> dict:
    """fmi2Reset whose new slave cannot be made; then every call but FreeInstance is refused."""
    h = RawHost(path, version)
    h.init()
    h.step(0.0, 1e-3)
    os.environ["ROBOCOSIM_TEST_NO_SLAVE"] = "1"
    try:
        seen = {"reset": h.call("Reset"), "reset_message": h.last()}
    finally:
        del os.environ["ROBOCOSIM_TEST_NO_SLAVE"]
    seen["after"] = [
        h.step(1e-3, 1e-3),
        h.get("y")[0],
        h.set("u", 1.0),
        h.get_state(ctypes.c_void_p()),
        h.call("Reset"),
        h.call("Terminate"),
    ]
    seen["after_message"] = h.last()
    h.free()
    return seen


if __name__ == "__main__":
    scenario, version, fmu = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    result = {"bad_pointers": bad_pointers, "failed_reset": failed_reset}[scenario](fmu, version)
    print(json.dumps(result))
