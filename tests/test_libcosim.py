"""The two FMUs in a real engine: libcosim (through libcosimpy) against robocosim's Jacobi master.

libcosim's fixed-step algorithm is Jacobi with an exchange of the connected values in initialization
mode and integer-nanosecond time, which is what ``cosimulate(..., scheme="jacobi")`` does on its
exact time grid; so the paper system, run 10 s at H = 1 ms in both, gives the same contact force and
tool position (to 1e-12; they were bit-identical).

libcosimpy 0.0.6's ``time_series_real_samples`` drops the last sample (it trims by counting step
numbers equal to 0, and the t = 0 sample has step number 0); the samples are read here by calling
the C library's ``cosim_observer_slave_get_real_samples`` directly, which returns how many it read.
"""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

libcosimpy = pytest.importorskip("libcosimpy")

from libcosimpy._internal import libcosimc, wrap_function  # noqa: E402
from libcosimpy.CosimEnums import CosimVariableType  # noqa: E402
from libcosimpy.CosimExecution import CosimExecution  # noqa: E402
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level  # noqa: E402
from libcosimpy.CosimObserver import CosimObserver  # noqa: E402
from libcosimpy.CosimSlave import CosimLocalSlave  # noqa: E402

from orchestration import cosimulate, paper_system  # noqa: E402

H_NS = 1_000_000  # 1 ms in libcosim's nanoseconds
STOP_S = 10.0
N_STEPS = 10_000
SIGNALS = ["F_n", "x_D", "y_D", "z_D"]


def _real_samples(observer: CosimObserver, slave: int, vr: int, n: int):
    """(times in ns, step numbers, values) of ``n`` samples from step 0, read by the C function
    (int64_t cosim_observer_slave_get_real_samples(cosim_observer*, cosim_slave_index,
    cosim_value_reference, cosim_step_number fromStep, size_t nSamples, double values[],
    cosim_step_number steps[], cosim_time_point times[]), libcosimc's cosim.h)."""
    get = wrap_function(
        lib=libcosimc(),
        funcname="cosim_observer_slave_get_real_samples",
        argtypes=[
            ctypes.c_void_p,
            ctypes.c_int,
            ctypes.c_uint32,
            ctypes.c_int64,
            ctypes.c_size_t,
            ctypes.POINTER(ctypes.c_double),
            ctypes.POINTER(ctypes.c_int64),
            ctypes.POINTER(ctypes.c_int64),
        ],
        restype=ctypes.c_int64,
    )
    values, steps, times = (ctypes.c_double * n)(), (ctypes.c_int64 * n)(), (ctypes.c_int64 * n)()
    ptr = ctypes.cast(observer.ptr(), ctypes.c_void_p)
    read = get(ptr, slave, vr, 0, n, values, steps, times)
    assert read >= 0, libcosimpy._internal.get_last_error_message()
    return (np.array(times[:read]), np.array(steps[:read]), np.array(values[:read]))


def _set_initial(execution: CosimExecution, slave: int, var, value) -> None:
    """Give a variable the start value robocosim's master gives it (parameters or inputs)."""
    from orchestration.fmi.types import CALL, python_value

    call = CALL.get(var.type, "String").lower()
    set_initial = getattr(execution, f"{call}_initial_value")
    ok = set_initial(slave, var.value_reference, python_value(var.type, value))
    assert ok, f"libcosim refused the initial value of {var.name}"


def run_libcosim(fmu_dir) -> dict[str, np.ndarray]:
    """The paper system (robocosim's ``paper_system``: its FMUs, parameters and connections) in
    libcosim, 10 s at 1 ms; the plant's F_n, x_D, y_D, z_D at every communication point."""
    resolved = paper_system(fmu_dir).resolve()
    log_output_level(CosimLogLevel.WARNING)  # libcosim logs every FMU load at debug level
    execution = CosimExecution.from_step_size(H_NS)
    index = {}
    for name, info in resolved.infos.items():
        slave = CosimLocalSlave(fmu_path=str(info.instance.fmu), instance_name=name)
        index[name] = execution.add_local_slave(slave)
        assert index[name] >= 0, libcosimpy._internal.get_last_error_message()
        for pname, value in info.instance.parameters.items():
            _set_initial(execution, index[name], info.variables[pname], value)
    for si, sv, ti, tv in resolved.connections:
        src, dst = resolved.infos[si].variables[sv], resolved.infos[ti].variables[tv]
        assert src.type == dst.type == "Real", (si, sv, ti, tv)
        ok = execution.connect_real_variables(
            index[si], src.value_reference, index[ti], dst.value_reference
        )
        assert ok == 0, libcosimpy._internal.get_last_error_message()
    observer = CosimObserver.create_time_series(buffer_size=N_STEPS + 10)
    assert execution.add_observer(observer)
    plant = resolved.infos["plant"].variables
    for s in SIGNALS:
        assert observer.start_time_series(
            index["plant"], plant[s].value_reference, CosimVariableType.REAL
        )
    assert execution.simulate_until(int(STOP_S * 1e9)), (
        libcosimpy._internal.get_last_error_message()
    )
    out = {}
    for s in SIGNALS:
        times, steps, values = _real_samples(
            observer, index["plant"], plant[s].value_reference, N_STEPS + 5
        )
        out["time_ns"], out["step"], out[s] = times, steps, values
    return out


@pytest.mark.slow
def test_libcosim_matches_jacobi(built_fmus):
    fmu_dir = next(iter(built_fmus.values())).parent
    theirs = run_libcosim(fmu_dir)
    ours = cosimulate(
        paper_system(fmu_dir),
        step="1/1000",
        scheme="jacobi",
        stop_time=STOP_S,
        record=[f"plant.{s}" for s in SIGNALS],
    ).signals
    # the same grid: t = 0 (after initialization) and every step to 10 s
    assert len(ours) == N_STEPS + 1
    np.testing.assert_array_equal(theirs["step"], np.arange(N_STEPS + 1))
    np.testing.assert_array_equal(theirs["time_ns"], np.arange(N_STEPS + 1) * H_NS)
    np.testing.assert_allclose(ours["time"], theirs["time_ns"] * 1e-9, rtol=0, atol=1e-12)
    # a run that does something: the tool is pressed into the surface
    assert np.max(ours["plant.F_n"]) > 5.0
    for s in SIGNALS:
        diff = np.max(np.abs(ours[f"plant.{s}"] - theirs[s]))
        assert diff <= 1e-12, f"{s}: max |robocosim - libcosim| = {diff:.3g}"
