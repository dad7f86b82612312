"""The FMUs as other tools use them: any host, any number of runs, each FMU on its own code.

Every check runs in a process of its own, as a user's script or program would, so that nothing of
this test session (which imports the packages from the checkout) helps the FMUs.
"""

from __future__ import annotations

import importlib.metadata as md
import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy_helpers import Opened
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
def test_host_modules_of_the_same_names_are_neither_used_nor_touched(built_fmus, tmp_path):
    """A host whose sys.path has packages of the FMUs' names that fail on import."""
    paths = [str(built_fmus[n]) for n in ("RobotPlant", "CooperativeController")]
    out = run_shadowed(paths, tmp_path)
    from fmpy import simulate_fmu

    for p in paths:  # the same values as in this process, where the checkout's packages are loaded
        r = simulate_fmu(p, stop_time=0.05, step_size=1e-3, output_interval=1e-3)
        expected = r["F_n" if "Plant" in p else "u1"].tolist()
        assert out["rows"][p] == [expected, expected]
    check_shadowed_run(out)


def _patched(src: Path, dest: Path, member: str, old: bytes, new: bytes) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == member:
                assert old in data
                data = data.replace(old, new)
            zout.writestr(item, data)
    return dest


def test_each_fmu_runs_the_code_it_carries_side_by_side(built_fmus, tmp_path):
    """A changed module inside a copy of the plant FMU (the default Ke doubled) takes effect in
    this process, where the checkout's plant_src is imported, and the original FMU, instantiated
    at the same time, keeps its own code."""
    import plant_src.model

    src = built_fmus["RobotPlant"]
    changed = _patched(
        src,
        tmp_path / "RobotPlant.fmu",
        "resources/plant_src/model.py",
        b'"Ke",\n        1.0e4,',
        b'"Ke",\n        2.0e4,',
    )
    a, b = Opened(src, "original"), Opened(changed, "changed")
    try:
        for o in (a, b):
            o.fmu.setupExperiment(startTime=0.0, stopTime=0.01)
            o.fmu.enterInitializationMode()
            o.fmu.exitInitializationMode()
        assert a.get(["Ke"]) == [1.0e4] and b.get(["Ke"]) == [2.0e4]
        for k in range(5):  # interleaved steps of both
            for o in (a, b):
                o.fmu.doStep(k * 1e-3, 1e-3)
        assert a.get(["Ke"]) == [1.0e4] and b.get(["Ke"]) == [2.0e4]
    finally:
        a.close()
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
def _c_host_args(exe: Path, fmus: dict, tmp_path: Path, n_steps: int) -> list[str]:
    from fmpy import extract

    dirs, guids, vr, outs, ins = {}, {}, {}, {}, {}
    for name, path in fmus.items():
        m = read_model_description(str(path))
        dirs[name] = extract(str(path), unzipdir=str(tmp_path / name))
        guids[name] = m.guid
        vr[name] = {v.name: v.valueReference for v in m.modelVariables}
        outs[name] = [v.name for v in m.modelVariables if v.causality == "output"]
        ins[name] = [v.name for v in m.modelVariables if v.causality == "input"]
    pout, cin = outs["RobotPlant"], ins["CooperativeController"]
    return [
        str(exe),
        dirs["RobotPlant"],
        guids["RobotPlant"],
        dirs["CooperativeController"],
        guids["CooperativeController"],
        str(n_steps),
        "1000",
        ",".join(str(vr["RobotPlant"][n]) for n in pout),
        ",".join(str(pout.index(n)) for n in cin),
        ",".join(str(vr["CooperativeController"][n]) for n in cin),
        ",".join(str(vr["CooperativeController"][f"u{i}"]) for i in (1, 2, 3)),
        ",".join(str(vr["RobotPlant"][f"u{i}"]) for i in (1, 2, 3)),
    ]


def _plain_environment() -> dict[str, str]:
    return {
        k: v
        for k, v in os.environ.items()
        if not k.startswith("PYTHON") and k not in ("LD_PRELOAD", "LD_LIBRARY_PATH")
    }


@pytest.fixture(scope="module")
def c_host(tmp_path_factory) -> Path:
    exe = tmp_path_factory.mktemp("host") / "host"
    subprocess.run(
        ["gcc", "-O1", "-o", str(exe), str(HERE / "c_host" / "host.c"), "-ldl"], check=True
    )
    return exe


@linux_gcc
def test_c_host_has_no_python_until_the_fmu_loads_it(c_host):
    """The host links no libpython (the FMU binary loads it: tests/test_fmu_c_host.py runs it)."""
    r = subprocess.run(["ldd", str(c_host)], capture_output=True, text=True, check=True)
    assert "python" not in r.stdout


@linux_gcc
@pytest.mark.valgrind
@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="needs valgrind")
def test_c_host_under_valgrind_no_invalid_access_in_the_fmu_libraries(built_fmus, c_host, tmp_path):
    args = _c_host_args(c_host, built_fmus, tmp_path, n_steps=20)
    # PYTHONMALLOC=malloc: valgrind cannot follow CPython's own allocator
    env = {**_plain_environment(), "PYTHONMALLOC": "malloc"}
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
    bad = [
        b for b in blocks if re.search(r"Invalid (read|write|free)", b) and "binaries/linux64" in b
    ]
    assert bad == [], "\n".join(bad)[:3000]


def _rebinarized(src: Path, dest: Path, tmp_path: Path, **python) -> Path:
    """A copy of the FMU whose binary looks for another Python (``python_config`` entries)."""
    m = read_model_description(str(src))
    ident = m.coSimulation.modelIdentifier
    lib = compile_binary(tmp_path / f"{ident}.so", m.guid, ident, python=python)
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for item in zin.infolist():
            data = (
                lib.read_bytes()
                if item.filename == f"binaries/linux64/{ident}.so"
                else zin.read(item.filename)
            )
            zout.writestr(item, data)
    return dest


@linux_gcc
def test_c_host_without_the_python_library_gets_a_clear_message(built_fmus, c_host, tmp_path):
    plant = _rebinarized(
        built_fmus["RobotPlant"],
        tmp_path / "RobotPlant.fmu",
        tmp_path,
        libpython="/nonexistent/libpython3.11.so.1.0",
        soname="libpython3.11-missing.so.1.0",
    )
    fmus = {"RobotPlant": plant, "CooperativeController": built_fmus["CooperativeController"]}
    r = subprocess.run(
        _c_host_args(c_host, fmus, tmp_path / "u", 5),
        capture_output=True,
        text=True,
        env=_plain_environment(),
        timeout=120,
    )
    assert r.returncode == 3  # the host's "fmi2Instantiate failed", not a crash
    assert "this FMU needs the shared library of Python 3.11 and found none" in r.stderr
    assert "/nonexistent/libpython3.11.so.1.0" in r.stderr and "libpython3.11-missing" in r.stderr


def test_fmu_for_another_python_is_refused_in_one_line(built_fmus, tmp_path):
    from cli_helpers import robocosim

    (tmp_path / "fmus").mkdir()
    _rebinarized(
        built_fmus["RobotPlant"], tmp_path / "fmus" / "RobotPlant.fmu", tmp_path, version="3.10"
    )
    shutil.copy(built_fmus["CooperativeController"], tmp_path / "fmus")
    r = robocosim(
        "run",
        "--fmu-dir",
        str(tmp_path / "fmus"),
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


@pytest.mark.skipif(shutil.which("nm") is None, reason="needs nm")
@pytest.mark.parametrize("name", ["RobotPlant", "CooperativeController"])
def test_the_binary_exports_the_fmi2_functions_and_nothing_of_python(built_fmus, tmp_path, name):
    with zipfile.ZipFile(built_fmus[name]) as z:
        lib = tmp_path / f"{name}.so"
        lib.write_bytes(z.read(f"binaries/linux64/{name}.so"))
    defined = subprocess.run(
        ["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True, check=True
    ).stdout.split()
    assert sorted(n for n in defined if n.startswith("fmi2")) == sorted(FMI2_CS_FUNCTIONS)
    undefined = subprocess.run(
        ["nm", "-D", "--undefined-only", str(lib)], capture_output=True, text=True, check=True
    ).stdout
    assert "Py" not in undefined  # Python is looked up at run time, not linked
