"""The FMUs as other tools use them: any host, any number of runs, each FMU on its own code.

Every check runs in a process of its own, as a user's script or program would, so that nothing of
this test session (which imports the packages from the checkout) helps the FMUs. A check that holds
for both FMI versions runs on the FMI 2.0 and the FMI 3.0 build of the pair (``[fmi2]``,
``[fmi3]``: the ``fmi`` fixture).
"""

from __future__ import annotations

import importlib.metadata as md
import json
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from c_fmus import host_environment
from c_hosts import host_args
from fmpy import read_model_description
from fmpy_helpers import Opened, Opened3
from shadow_hosts import check_shadowed_run, run_shadowed

from orchestration.fmi.build import compile_binary

HERE = Path(__file__).resolve().parent
linux_gcc = pytest.mark.skipif(
    shutil.which("gcc") is None or not sys.platform.startswith("linux"), reason="needs gcc on Linux"
)


def _run(
    python: str | Path, code: str, *args, cwd: Path, env: dict | None = None, timeout: float = 300
) -> subprocess.CompletedProcess:
    r = subprocess.run(
        [str(python), "-c", code, *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=timeout,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return r


# ------------------------------------------------------------------ a venv with fmpy and pythonfmu
def _requirements(dist: md.Distribution) -> list[str]:
    names = []
    for req in dist.requires or []:
        if "extra ==" in req:
            continue
        names.append(re.match(r"[A-Za-z0-9_.\-]+", req).group())
    return names


def _closure(*roots: str) -> list[md.Distribution]:
    """The installed distributions ``roots`` need, themselves included."""
    seen: dict[str, md.Distribution] = {}
    todo = list(roots)
    while todo:
        name = todo.pop()
        try:
            dist = md.distribution(name)
        except md.PackageNotFoundError:
            continue  # a requirement for another platform or Python
        key = dist.metadata["Name"].lower()
        if key not in seen:
            seen[key] = dist
            todo.extend(_requirements(dist))
    return list(seen.values())


@pytest.fixture(scope="module")
def fmpy_only_python(tmp_path_factory) -> Path:
    """The python of a new venv in which only fmpy and pythonfmu (and what they need) are
    installed: robocosim's packages cannot be imported there."""
    root = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root / "v")], check=True)
    site = root / "site"
    site.mkdir()
    for dist in _closure("fmpy", "pythonfmu"):
        for top in {Path(str(f)).parts[0] for f in dist.files or []}:
            src = Path(dist.locate_file(top))
            if top != ".." and src.exists() and not (site / top).exists():
                (site / top).symlink_to(src)
    python = root / "v" / "bin" / "python"
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    Path(purelib, "only_fmpy_and_pythonfmu.pth").write_text(f"{site}\n")
    return python


_SIMULATE_THREE_TIMES = """
import importlib.util, json, sys
from fmpy import simulate_fmu
hidden = [m for m in ("plant_src", "controller_src", "orchestration") if importlib.util.find_spec(m)]
out = {"importable": hidden}
for path in sys.argv[1:]:
    runs = [simulate_fmu(path, stop_time=0.1) for _ in range(3)]
    out[path] = {"rows": [len(r) for r in runs], "last_time": float(runs[-1]["time"][-1]),
                 "identical": all(r.tobytes() == runs[0].tobytes() for r in runs)}
print(json.dumps(out))
"""


def test_simulate_fmu_three_times_in_a_venv_with_only_fmpy_and_pythonfmu(
    built_fmus, fmpy_only_python, tmp_path
):
    paths = [str(built_fmus["RobotPlant"]), str(built_fmus["CooperativeController"])]
    out = json.loads(
        _run(fmpy_only_python, _SIMULATE_THREE_TIMES, *paths, *paths[::-1], cwd=tmp_path).stdout
    )
    assert out.pop("importable") == []
    for path in paths:  # each FMU three times, then each again after the other
        assert out[path] == {
            "rows": [101, 101, 101],
            "last_time": pytest.approx(0.1),
            "identical": True,
        }


# ------------------------------------------------------------------ host modules are never used
def test_host_modules_of_the_same_names_are_neither_used_nor_touched(fmi, built_fmus, tmp_path):
    """A host whose sys.path has packages plant_src, controller_src, orchestration and pythonfmu
    that raise on import runs the pair as this process (the checkout's packages loaded) runs it,
    and the FMI 3.0 pair as the FMI 2.0 pair runs."""
    from fmpy import simulate_fmu

    names = ("RobotPlant", "CooperativeController")
    paths = [str(fmi.fmus[n]) for n in names]
    out = run_shadowed(paths, tmp_path)
    check_shadowed_run(out)
    for name, p in zip(names, paths):
        column = "F_n" if name == "RobotPlant" else "u1"
        kw = dict(stop_time=0.05, step_size=1e-3, output_interval=1e-3)
        expected = simulate_fmu(p, **kw)[column].tolist()
        assert len(expected) == 51 and any(expected)
        assert out["rows"][p] == [expected, expected]
        if fmi.version != 2:
            assert simulate_fmu(str(built_fmus[name]), **kw)[column].tolist() == expected


def _patched(src: Path, dest: Path, member: str, old: bytes, new: bytes) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == member:
                assert old in data
                data = data.replace(old, new)
            zout.writestr(item, data)
    return dest


def _initialize(o, stop_time: float) -> None:
    """Take ``o`` (an Opened or Opened3) through initialization for 0 .. ``stop_time``."""
    if isinstance(o, Opened3):
        o.fmu.enterInitializationMode(startTime=0.0, stopTime=stop_time)
    else:
        o.fmu.setupExperiment(startTime=0.0, stopTime=stop_time)
        o.fmu.enterInitializationMode()
    o.fmu.exitInitializationMode()


def test_each_fmu_runs_the_code_it_carries_side_by_side(fmi, tmp_path):
    """A changed module inside a copy of the plant FMU (the default Ke doubled) takes effect in
    this process, where the checkout's plant_src is imported, and the original FMU, instantiated
    at the same time, keeps its own code."""
    import plant_src.model

    src = fmi.fmus["RobotPlant"]
    changed = _patched(
        src,
        tmp_path / "RobotPlant.fmu",
        "resources/plant_src/model.py",
        b'"Ke",\n        1.0e4,',
        b'"Ke",\n        2.0e4,',
    )
    a = fmi.opened(src, "original")
    b = None
    try:
        b = fmi.opened(changed, "changed")
        for o in (a, b):
            _initialize(o, 0.01)
        assert a.get(["Ke"]) == [1.0e4] and b.get(["Ke"]) == [2.0e4]
        for k in range(5):  # interleaved steps of both
            for o in (a, b):
                o.fmu.doStep(k * 1e-3, 1e-3)
        assert a.get(["Ke"]) == [1.0e4] and b.get(["Ke"]) == [2.0e4]
        fa, fb = a.get(["F_n"]), b.get(["F_n"])
        assert fa != fb  # the stiffer surface pushes back differently
    finally:
        a.close()
        if b is not None:
            b.close()
    assert (
        "site-packages" not in plant_src.model.__file__
        and "resources" not in plant_src.model.__file__
    )


def test_nothing_is_read_from_the_unzip_folder_after_instantiation(built_fmus):
    from fmpy import simulate_fmu

    expected = simulate_fmu(str(built_fmus["RobotPlant"]), stop_time=0.02)
    o = Opened(built_fmus["RobotPlant"], "plant")
    shutil.rmtree(o.dir)  # a host may delete it
    try:
        o.fmu.setupExperiment(startTime=0.0, stopTime=0.02)
        o.fmu.enterInitializationMode()
        o.fmu.exitInitializationMode()
        for k in range(20):
            o.fmu.doStep(k * 1e-3, (k + 1) * 1e-3 - k * 1e-3)
        assert o.get(["F_n", "z_D"]) == [expected["F_n"][-1], expected["z_D"][-1]]
    finally:
        o.close()


# ------------------------------------------------------------------ many runs in one process
_MANY_RUNS = """
import json, sys
from fmpy import simulate_fmu
from fmpy.ssp.simulation import simulate_ssp
from orchestration import cosimulate, paper_system
from orchestration.system.ssp import export_ssp

fmus, ssp = sys.argv[1], sys.argv[2]
system = paper_system(fmus)
co = [cosimulate(system, "1/1000", "gauss-seidel", stop_time=0.05).signals for _ in range(3)]
export_ssp(system, ssp)
sp = [simulate_ssp(ssp, stop_time=0.05, step_size=1e-3) for _ in range(2)]
fm = [simulate_fmu(fmus + "/RobotPlant.fmu", stop_time=0.05) for _ in range(2)]
co.append(cosimulate(system, "1/1000", "gauss-seidel", stop_time=0.05).signals)
print(json.dumps({"rows": [len(r) for r in co + sp + fm],
                  "same": [r.tobytes() == g[0].tobytes() for g in (co, sp, fm) for r in g],
                  "F_n": float(co[0]["plant.F_n"][-1])}))
"""


def test_cosimulate_simulate_ssp_and_simulate_fmu_many_times_in_one_process(built_fmus, tmp_path):
    fmus = Path(built_fmus["RobotPlant"]).parent
    out = json.loads(
        _run(sys.executable, _MANY_RUNS, fmus, tmp_path / "paper.ssp", cwd=tmp_path).stdout
    )
    assert out["rows"] == [51] * 4 + [50] * 2 + [51] * 2
    assert all(out["same"]), out["same"]


# ------------------------------------------------------------------ hosts without Python
@linux_gcc
def test_c_host_has_no_python_until_the_fmu_loads_it(host):
    """The host links no libpython (the FMU binary loads it: tests/test_fmu_c_host.py runs it)."""
    r = subprocess.run(["ldd", str(host)], capture_output=True, text=True, check=True)
    assert "python" not in r.stdout


@linux_gcc
@pytest.mark.valgrind
@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="needs valgrind")
def test_c_host_under_valgrind_no_invalid_access_in_the_fmu_libraries(fmi, host, tmp_path):
    args = host_args(host, fmi.fmus, tmp_path, n_steps=20)
    # PYTHONMALLOC=malloc: valgrind cannot follow CPython's own allocator
    env = {**host_environment(), "PYTHONMALLOC": "malloc"}
    r = subprocess.run(
        ["valgrind", "--error-exitcode=0", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "ERROR SUMMARY" in r.stderr and len(r.stdout.splitlines()) == 20
    blocks = re.split(r"==\d+== \n", r.stderr)
    binaries = f"binaries/{fmi.platform}"
    bad = [b for b in blocks if re.search(r"Invalid (read|write|free)", b) and binaries in b]
    assert bad == [], "\n".join(bad)[:3000]


def _rebinarized(fmi, dest: Path, tmp_path: Path, **python) -> Path:
    """A copy of ``fmi``'s plant whose binary looks for another Python (``python_config``
    entries), with the same GUID or instantiation token."""
    src = fmi.fmus["RobotPlant"]
    m = read_model_description(str(src))
    ident = m.coSimulation.modelIdentifier
    token = m.guid if fmi.version == 2 else m.instantiationToken
    lib = compile_binary(tmp_path / f"{ident}.so", token, ident, python=python, source=fmi.runtime)
    member = f"binaries/{fmi.platform}/{ident}.so"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        assert member in zin.namelist()
        for item in zin.infolist():
            data = lib.read_bytes() if item.filename == member else zin.read(item.filename)
            zout.writestr(item, data)
    return dest


@linux_gcc
def test_c_host_without_the_python_library_gets_a_clear_message(fmi, host, tmp_path):
    plant = _rebinarized(
        fmi,
        tmp_path / "RobotPlant.fmu",
        tmp_path,
        libpython="/nonexistent/libpython3.11.so.1.0",
        soname="libpython3.11-missing.so.1.0",
    )
    fmus = {**fmi.fmus, "RobotPlant": plant}
    r = subprocess.run(
        host_args(host, fmus, tmp_path / "u", 5),
        capture_output=True,
        text=True,
        env=host_environment(),
        timeout=120,
    )
    # the host's "fmi2Instantiate failed" or host3's "plant refused", with a message: not a crash
    assert r.returncode == fmi.refused, r.stderr
    assert "this FMU needs the shared library of Python 3.11 and found none" in r.stderr
    assert "/nonexistent/libpython3.11.so.1.0" in r.stderr and "libpython3.11-missing" in r.stderr


@linux_gcc
def test_fmu_for_another_python_is_refused_in_one_line(fmi, tmp_path):
    """The FMI 2.0 pair from a folder (``--fmu-dir``), the FMI 3.0 pair from a system file."""
    from cli_helpers import robocosim
    from system_files import paper_toml

    (tmp_path / "fmus").mkdir()
    plant = _rebinarized(fmi, tmp_path / "fmus" / "RobotPlant.fmu", tmp_path, version="3.10")
    shutil.copy(fmi.fmus["CooperativeController"], tmp_path / "fmus")
    if fmi.version == 2:
        where = ["--fmu-dir", str(tmp_path / "fmus")]
    else:
        ours = fmi.fmus["RobotPlant"]
        system_file = paper_toml(tmp_path / "p3.toml", ours.parent.parent, fmi.version)
        text = system_file.read_text()
        assert f'fmu = "{ours}"' in text
        system_file.write_text(text.replace(f'fmu = "{ours}"', f'fmu = "{plant}"'))
        where = ["--system", str(system_file)]
    r = robocosim(
        "run",
        *where,
        "--stop-time",
        "0.01",
        "--no-figures",
        "--output",
        str(tmp_path / "out"),
        cwd=tmp_path,
    )
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip()
    assert "\n" not in line and "instance 'plant'" in line
    assert "this FMU was built for Python 3.10, the host process runs Python 3.11" in line


#: every function an FMI 2.0 co-simulation FMU exports (the standard's common and CS functions)
FMI2_CS_FUNCTIONS = """fmi2GetTypesPlatform fmi2GetVersion fmi2SetDebugLogging fmi2Instantiate
fmi2FreeInstance fmi2SetupExperiment fmi2EnterInitializationMode fmi2ExitInitializationMode
fmi2Terminate fmi2Reset fmi2GetReal fmi2GetInteger fmi2GetBoolean fmi2GetString fmi2SetReal
fmi2SetInteger fmi2SetBoolean fmi2SetString fmi2GetFMUstate fmi2SetFMUstate fmi2FreeFMUstate
fmi2SerializedFMUstateSize fmi2SerializeFMUstate fmi2DeSerializeFMUstate
fmi2GetDirectionalDerivative fmi2SetRealInputDerivatives fmi2GetRealOutputDerivatives
fmi2DoStep fmi2CancelStep fmi2GetStatus fmi2GetRealStatus fmi2GetIntegerStatus
fmi2GetBooleanStatus fmi2GetStringStatus""".split()


#: the FMI 3.0 co-simulation functions a host calls (all of them must be exported)
FMI3_CS_FUNCTIONS = """fmi3GetVersion fmi3SetDebugLogging fmi3InstantiateCoSimulation
fmi3FreeInstance fmi3EnterInitializationMode fmi3ExitInitializationMode fmi3Terminate fmi3Reset
fmi3GetFloat64 fmi3SetFloat64 fmi3GetInt32 fmi3SetInt32 fmi3GetBoolean fmi3SetBoolean
fmi3GetString fmi3SetString fmi3GetFMUState fmi3SetFMUState fmi3FreeFMUState
fmi3SerializedFMUStateSize fmi3SerializeFMUState fmi3DeserializeFMUState fmi3EnterStepMode
fmi3DoStep fmi3GetOutputDerivatives fmi3EnterEventMode fmi3EnterConfigurationMode
fmi3ExitConfigurationMode fmi3GetDirectionalDerivative""".split()


def _fmi3_header_functions() -> set[str]:
    """Every function of the FMI 3.0 standard, from FMPy's copy of fmi3Functions.h."""
    import fmpy

    header = (Path(fmpy.__file__).parent / "c-code" / "fmi3Functions.h").read_text()
    return set(re.findall(r"#define (fmi3\w+)\s+fmi3FullName\(\1\)", header))


@pytest.mark.skipif(shutil.which("nm") is None, reason="needs nm")
@pytest.mark.parametrize("name", ["RobotPlant", "CooperativeController"])
def test_the_binary_exports_the_fmi_functions_and_nothing_of_python(fmi, tmp_path, name):
    """FMI 2.0: the common and co-simulation functions; FMI 3.0: the whole API (the model exchange
    ones refuse), nothing else."""
    with zipfile.ZipFile(fmi.fmus[name]) as z:
        lib = tmp_path / f"{name}.so"
        lib.write_bytes(z.read(f"binaries/{fmi.platform}/{name}.so"))
    defined = subprocess.run(
        ["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True, check=True
    ).stdout.split()
    exported = sorted(n for n in defined if n.startswith(f"fmi{fmi.version}"))
    if fmi.version == 2:
        assert exported == sorted(FMI2_CS_FUNCTIONS)
    else:
        assert set(FMI3_CS_FUNCTIONS) <= set(exported), sorted(
            set(FMI3_CS_FUNCTIONS) - set(exported)
        )
        standard = _fmi3_header_functions()
        assert len(standard) > 70 and set(FMI3_CS_FUNCTIONS) <= standard
        assert exported == sorted(standard)
    assert not [n for n in defined if n.startswith(("Py", "_Py"))]  # no Python defined
    undefined = subprocess.run(
        ["nm", "-D", "--undefined-only", str(lib)], capture_output=True, text=True, check=True
    ).stdout
    assert "Py" not in undefined  # Python is looked up at run time, not linked
