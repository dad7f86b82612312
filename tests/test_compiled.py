"""The compiled models against the plain Python: bit for bit on every recorded signal, in-process
and through the FMI 2.0 and FMI 3.0 FMUs; the FMUs' fallbacks to the plain Python."""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy_helpers import Opened
from script_fmus import rewrite_archive

from orchestration import cosimulate, cosimulate_adaptive, paper_system
from orchestration.fmi import compiled
from orchestration.fmu_runtime import loader
from orchestration.fmu_runtime.loader import MANIFEST_FILE, PLAIN_PYTHON, PURE_PYTHON_ENV
from orchestration.paper.fmus import build_fmus, compiled_objects, fmu_folder
from orchestration.paper.monolithic import run_monolithic
from orchestration.paper.sampled import run_sampled
from orchestration.paper.scenario import Scenario

pytestmark = pytest.mark.skipif(
    compiled.toolchain_problem() is not None, reason="no Cython or C compiler"
)


def _same(a: np.ndarray, b: np.ndarray) -> list[str]:
    """Names of the signals that differ (``==`` on every value, NaN never equal)."""
    assert a.dtype.names == b.dtype.names and len(a) == len(b)
    return [n for n in a.dtype.names if not np.array_equal(a[n], b[n])]


@pytest.fixture(scope="module")
def fmus3(tmp_path_factory, built_fmus):
    """The FMI 3.0 paper FMUs (compiled), beside the session's FMI 2.0 ones."""
    out = fmu_folder(tmp_path_factory.mktemp("fmus_c"), 3)
    build_fmus(out, fmi_version=3)
    return out


def test_the_session_fmus_carry_compiled_models(built_fmus):
    with zipfile.ZipFile(built_fmus["RobotPlant"]) as z:
        names = z.namelist()
        manifest = json.loads(z.read(f"resources/{MANIFEST_FILE}"))
    suffix = compiled.extension_suffix()
    assert f"resources/plant_src/model{suffix}" in names
    assert set(manifest["modules"]) == {
        "RobotPlant",  # the adapter script and the slave base class: the hot path's glue
        "orchestration.fmu_runtime.slave",
        "plant_src.kinematics",
        "plant_src.model",
        "plant_src.integrator",
    }
    assert f"resources/{loader.code_file()}" in names  # the marshalled code


def test_in_process_compiled_equals_plain(built_fmus, monkeypatch):
    """10 s of the sampled loop (80 s: see docs/fmus.md); run_sampled uses the compiled models."""
    assert compiled.models().compiled
    fast = run_sampled(Scenario.paper(), 0.001, stop_time=10.0)
    monkeypatch.setenv(PURE_PYTHON_ENV, "1")
    assert not compiled.models().compiled
    plain = run_sampled(Scenario.paper(), 0.001, stop_time=10.0)
    assert _same(fast, plain) == []


def _plant_trace(m, method, tolerance, **changes) -> list:
    """300 intervals of 1 ms of the plant alone under ramped inputs: the state, the integrator's
    statistics and every public evaluation of the model after each (reprs: types and signs too)."""
    plant = m.RobotPlant(Scenario.paper().plant.replace(**changes))
    integ = m.RosenbrockIntegrator(plant, method=method, tolerance=tolerance)
    x, rows = plant.initial_state(), []
    for n in range(300):
        u = (1.0 + 0.01 * n, -2.0, 3.0 - 0.02 * n)
        du, ddu = ((5.0, -3.0, 1.0), (0.0, 40.0, -20.0)) if n % 3 else ((0.0,) * 3, (0.0,) * 3)
        x = integ.advance(x, n / 1000, (n + 1) / 1000, u, du, ddu)
        t = (n + 1) / 1000
        rows.append(repr((x, integ.get_state(), plant.outputs(t, x), plant.derivative(t, x, u))))
        rows.append(repr((plant.evaluate(t, x, u), plant.evaluate(t, x, u, True))))
    return rows


@pytest.mark.parametrize(
    "method, tolerance, changes",
    [
        (None, None, {"disturbance_amplitude": 0.5, "defect_x": 0.5, "defect_edge_width": 0.05}),
        (None, 0.0, {"defect_edge_shape": 1, "defect_x": 0.5, "defect_edge_width": 0.05}),
        ("ROS2", None, {"defect_x": 0.5, "defect_edge_width": 0.0}),
    ],
)
def test_plant_and_integrator_compiled_equal_plain(
    built_fmus, monkeypatch, method, tolerance, changes
):
    """The paths the closed loops above do not take: ROS2, the fixed grid, input rates, the
    disturbance, the linear and the zero-width edge of the surface defect."""
    fast_models = compiled.models()
    assert fast_models.compiled
    monkeypatch.setenv(PURE_PYTHON_ENV, "1")
    plain_models = compiled.models()
    from plant_src import integrator

    meth = getattr(integrator, method) if method else None
    fast = _plant_trace(fast_models, meth, tolerance, **changes)
    assert fast == _plant_trace(plain_models, meth, tolerance, **changes)


def test_monolithic_reference_compiled_equals_plain(built_fmus, monkeypatch):
    scenario = Scenario.paper(stop_time=0.5)
    fast = run_monolithic(scenario)
    monkeypatch.setenv(PURE_PYTHON_ENV, "1")
    plain = run_monolithic(scenario)
    assert fast.info["compiled"] and not plain.info["compiled"]
    assert _same(fast.signals, plain.signals) == []
    assert np.array_equal(fast.states, plain.states)


def test_compiled_controller_equals_plain_on_weights_of_every_scale(built_fmus):
    """The controller's law on random weights over many binades, with zeros, tiny, infinite and
    NaN ones: the compiled build's typed-array loop and weight norms (CPython's hypot algorithm,
    compiled) give the plain Python's numbers."""
    from controller_src.law import CooperativeController as Plain

    assert compiled.models().compiled
    fast, plain = compiled.models().CooperativeController(), Plain()
    rng = np.random.default_rng(8)
    m = (0.06, 0.03, -0.81, 0.01, -0.02, 0.03, -0.3, 0.2, 9.0, 1.5)
    for i in range(400):
        w = rng.normal(size=45) * np.exp(rng.uniform(-300, 300, size=45) * (i % 3 == 0))
        w[rng.integers(45, size=i % 5)] = (0.0, 1e-200, math.inf, math.nan, 5e-324)[i % 5]
        for step in (0.0, 1e-3):
            a, b = fast.evaluate(3.0, w.tolist(), m, step), plain.evaluate(3.0, w.tolist(), m, step)
            assert np.array_equal(a[0], b[0], equal_nan=True), (i, step)
            assert np.array_equal(a[-1], b[-1], equal_nan=True), (i, step)


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_fmus_compiled_equal_plain(built_fmus, fmus3, monkeypatch, version, scheme):
    folder = built_fmus["RobotPlant"].parent if version == 2 else fmus3
    fast = cosimulate(paper_system(folder), "0.001", scheme, stop_time=1.0)
    monkeypatch.setenv(PURE_PYTHON_ENV, "1")
    plain = cosimulate(paper_system(folder), "0.001", scheme, stop_time=1.0)
    assert fast.metadata["compiled"] == {"plant": True, "controller": True}
    assert plain.metadata["compiled"] == {"plant": False, "controller": False}
    assert _same(fast.signals, plain.signals) == []


def test_adaptive_steps_with_rollback_compiled_equal_plain(built_fmus, monkeypatch):
    """Step doubling saves and restores the FMUs' states (through the compiled code)."""
    system = paper_system(built_fmus["RobotPlant"].parent)
    fast = cosimulate_adaptive(system, rtol=1e-4, atol=1e-6, stop_time=0.3)
    monkeypatch.setenv(PURE_PYTHON_ENV, "1")
    plain = cosimulate_adaptive(system, rtol=1e-4, atol=1e-6, stop_time=0.3)
    assert fast.metadata["adaptive"]["rollbacks"] > 0  # rollbacks happened
    assert fast.metadata["compiled"]["plant"] and not plain.metadata["compiled"]["plant"]
    assert _same(fast.signals, plain.signals) == []


# ---------------------------------------------------------------------- fallbacks
def _steps(path: Path) -> tuple[list[float], list[str]]:
    """Outputs of the plant FMU after 20 steps of 1 ms under fixed moments; its log lines."""
    o = Opened(path, "plant")
    try:
        o.fmu.setupExperiment(startTime=0.0, stopTime=1.0)
        o.fmu.enterInitializationMode()
        o.fmu.exitInitializationMode()
        o.set(["u1", "u2", "u3"], [0.1, 5.0, 1.0])
        for n in range(20):
            o.fmu.doStep(n * 1e-3, 1e-3)
        return o.get(o.outputs), [m for _, m in o.messages]
    finally:
        o.close()


SO = "resources/plant_src/model" + compiled.extension_suffix()


def _damage(e):
    e[SO] = e[SO][:1000] + bytes(100) + e[SO][1100:]


def _stale(e):
    e["resources/plant_src/model.py"] += b"\n# edited after the build\n"


def _other_python(e):
    manifest = json.loads(e[f"resources/{MANIFEST_FILE}"])
    manifest["python"] = ".cpython-399-x86_64-linux-gnu.so"
    e[f"resources/{MANIFEST_FILE}"] = json.dumps(manifest).encode()


def _unloadable(e):
    """An object that passes the checks but does not load (its recorded hash made to match)."""
    e[SO] = b"not an ELF file"
    manifest = json.loads(e[f"resources/{MANIFEST_FILE}"])
    manifest["modules"]["plant_src.model"]["object_sha256"] = hashlib.sha256(e[SO]).hexdigest()
    e[f"resources/{MANIFEST_FILE}"] = json.dumps(manifest).encode()


FAULTS = {
    "missing": (lambda e: e.pop(SO), "compiled module plant_src.model is missing or damaged"),
    "damaged": (_damage, "compiled module plant_src.model is missing or damaged"),
    "stale": (_stale, "compiled module plant_src.model is stale (its source differs)"),
    "other python": (_other_python, "compiled modules built for .cpython-399"),
    "unloadable": (_unloadable, "compiled modules failed to load ("),
    "unreadable manifest": (
        lambda e: e.update({f"resources/{MANIFEST_FILE}": b'{"python": 1}'}),
        f"{MANIFEST_FILE} is unreadable",
    ),
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_a_bad_compiled_module_runs_the_plain_python_with_one_line(built_fmus, tmp_path, fault):
    change, line = FAULTS[fault]
    good, good_log = _steps(built_fmus["RobotPlant"])
    assert not any(PLAIN_PYTHON in m for m in good_log)
    bad = rewrite_archive(built_fmus["RobotPlant"], tmp_path / "RobotPlant.fmu", change)
    values, log = _steps(bad)
    notes = [m for m in log if PLAIN_PYTHON in m]
    assert len(notes) == 1 and line in notes[0], log
    if fault != "stale":  # the same numbers from the plain Python
        assert values == good


def test_the_environment_variable_forces_the_plain_python(built_fmus, monkeypatch):
    good, _ = _steps(built_fmus["RobotPlant"])
    monkeypatch.setenv(PURE_PYTHON_ENV, "1")
    values, log = _steps(built_fmus["RobotPlant"])
    assert [m for m in log if PLAIN_PYTHON in m] == [f"{PURE_PYTHON_ENV} is set: {PLAIN_PYTHON}"]
    assert values == good


# ---------------------------------------------------------------------- build
def test_guid_comes_from_sources_and_options_not_object_bytes(built_fmus, tmp_path):
    """Another compilation (other object bytes) of the same sources keeps the GUID."""
    from fmpy import read_model_description

    entries = {}
    with zipfile.ZipFile(built_fmus["RobotPlant"]) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    from orchestration.fmi.compiled import guid_content

    changed = dict(entries)
    changed[SO] = entries[SO] + b"\0"
    assert guid_content(SO, changed[SO]) == guid_content(SO, entries[SO]) == b""
    manifest = f"resources/{MANIFEST_FILE}"
    other = json.loads(entries[manifest])
    other["modules"]["plant_src.model"]["object_sha256"] = "0" * 64
    assert guid_content(manifest, json.dumps(other).encode()) == guid_content(
        manifest, entries[manifest]
    )
    assert read_model_description(str(built_fmus["RobotPlant"])).guid


def test_pure_python_build_and_no_cython(tmp_path, monkeypatch):
    """--pure-python builds plain FMUs; without Cython the build says so in one line."""
    from cli_helpers import robocosim

    out = tmp_path / "p"
    r = robocosim("build", "--pure-python", "--fmi-version", "2", "--fmu-dir", str(out))
    assert r.returncode == 0, r.stderr
    with zipfile.ZipFile(out / "RobotPlant.fmu") as z:
        assert not any(n.endswith(compiled.extension_suffix()) for n in z.namelist())
    notes = []
    monkeypatch.setitem(sys.modules, "Cython", None)  # import Cython fails
    assert compiled_objects(note=notes.append) is None  # what build_fmus then bundles: nothing
    assert notes == [
        "Cython is not installed: building plain-Python FMUs (the models run uncompiled)"
    ]


# ---------------------------------------------------------------------- start-up
COUNT_COMPILES = """
import builtins, sys
from fmpy import simulate_fmu
compiled = []
real = builtins.compile
def counting(source, filename, *args, **kwargs):
    if str(filename).startswith("<FMU resources>"):
        compiled.append(filename)
    return real(source, filename, *args, **kwargs)
builtins.compile = counting
simulate_fmu(sys.argv[1], stop_time=0.002, output_interval=0.001)
print(len(compiled))
"""


def _compiles(fmu: Path) -> int:
    """Python sources the FMU compiles when a fresh process instantiates and steps it."""
    r = subprocess.run(
        [sys.executable, "-c", COUNT_COMPILES, str(fmu)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    return int(r.stdout.split()[-1])


def test_instantiation_compiles_no_python_source(built_fmus, tmp_path):
    assert _compiles(built_fmus["RobotPlant"]) == 0
    code = f"resources/{loader.code_file()}"
    bare = rewrite_archive(
        built_fmus["RobotPlant"], tmp_path / "RobotPlant.fmu", lambda e: e.pop(code)
    )
    assert _compiles(bare) > 0  # without the marshalled code, from the sources
