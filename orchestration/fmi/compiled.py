"""The models compiled: ``plant_src`` and ``controller_src`` modules built as C extension modules.

The ``.py`` files stay the source of truth; the ``.pxd`` files beside them give Cython the types
(pure-Python mode). The compiled modules compute the same numbers bit for bit as the plain Python
(``tests/test_compiled.py``), which rests on the flags here: Python's own C flags with ``-O2``,
no floating-point contraction (no FMA), no fast math, ``sin``/``cos`` never merged into
``sincos``, and Cython's ``cpow`` (Python's power semantics). Never ``-O3 -march=native`` or
``-ffast-math``: they change the results from the first step.

Objects are cached by the hash of their sources (``.py``, every ``.pxd``) and of the build options
under ``$ROBOCOSIM_CACHE_DIR`` (default ``~/.cache/robocosim``), so an unchanged rebuild compiles
nothing. Without Cython or a C compiler nothing is compiled and :func:`toolchain_problem` says why.

The environment variable ``ROBOCOSIM_PURE_PYTHON=1`` makes every FMU and every in-process run use
the plain Python (:func:`pure_python_forced`).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.machinery
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

from orchestration.errors import BuildError
from orchestration.fmu_runtime import loader
from orchestration.fmu_runtime.loader import MANIFEST_FILE, PURE_PYTHON_ENV

ROOT = Path(__file__).resolve().parents[2]

#: the compiled modules: {name inside an FMU: source below the project root}. The models' modules,
#: and the FMU glue on the hot path (the slave base class, the two adapter scripts)
COMPILED: dict[str, str] = {
    "plant_src.kinematics": "plant_src/kinematics.py",
    "plant_src.model": "plant_src/model.py",
    "plant_src.integrator": "plant_src/integrator.py",
    "controller_src.reference": "controller_src/reference.py",
    "controller_src.rvfl": "controller_src/rvfl.py",
    "controller_src.law": "controller_src/law.py",
    "controller_src.sampled": "controller_src/sampled.py",
    "orchestration.fmu_runtime.slave": "orchestration/fmu_runtime/slave.py",
    "RobotPlant": "orchestration/paper/adapters/RobotPlant.py",
    "CooperativeController": "orchestration/paper/adapters/CooperativeController.py",
}
#: the packages whose .pxd files type the compiled modules
PACKAGES = ("plant_src", "controller_src")

#: C flags that keep IEEE semantics (added after Python's own flags, so they win)
IEEE_CFLAGS = (
    "-O2",
    "-ffp-contract=off",
    "-fno-fast-math",
    "-fno-builtin-sin",
    "-fno-builtin-cos",
)
#: Cython directives: Python 3 semantics, Python's power operator
CYTHON_DIRECTIVES = {"language_level": 3, "cpow": True}


def pure_python_forced() -> bool:
    """True if ``ROBOCOSIM_PURE_PYTHON`` is set to anything but empty or 0."""
    return os.environ.get(PURE_PYTHON_ENV, "") not in ("", "0")


def extension_suffix() -> str:
    """File ending of this Python's extension modules (``.cpython-311-x86_64-linux-gnu.so``)."""
    return importlib.machinery.EXTENSION_SUFFIXES[0]


def module_file(name: str) -> str:
    """The compiled module ``name``'s file below an FMU's resources/ (beside its .py)."""
    return name.replace(".", "/") + extension_suffix()


def cache_root() -> Path:
    base = os.environ.get("ROBOCOSIM_CACHE_DIR")
    if base:
        return Path(base)
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(xdg) / "robocosim"


def _compiler() -> list[str]:
    return (os.environ.get("CC") or "gcc").split()


def toolchain_problem() -> str | None:
    """Why nothing can be compiled here (no Cython, no C compiler), or None."""
    try:
        import Cython  # noqa: F401
    except ImportError:
        return "Cython is not installed"
    if shutil.which(_compiler()[0]) is None:
        return f"no C compiler '{_compiler()[0]}' found (set CC)"
    return None


def _cflags() -> list[str]:
    own = (sysconfig.get_config_var("CFLAGS") or "").split()
    keep = [f for f in own if not f.startswith("-O") and f != "-g"]
    return [*keep, "-fPIC", "-shared", *IEEE_CFLAGS]


@functools.cache
def _compiler_version(cc: tuple[str, ...]) -> str:
    r = subprocess.run([*cc, "--version"], capture_output=True, text=True)
    return (r.stdout.splitlines() or ["?"])[0]


def build_options() -> dict:
    """What the objects depend on besides their sources (part of the cache key and of the FMU's
    fingerprint, never the object bytes)."""
    import Cython

    return {
        "cython": Cython.__version__,
        "directives": CYTHON_DIRECTIVES,
        "cc": _compiler_version(tuple(_compiler())),
        "cflags": _cflags(),
        "python": extension_suffix(),
    }


def _pxd_files() -> dict[str, bytes]:
    return {
        p.relative_to(ROOT).as_posix(): p.read_bytes()
        for pkg in PACKAGES
        for p in sorted((ROOT / pkg).glob("*.pxd"))
    }


def sources_key() -> str:
    """SHA-256 over the compiled modules' sources and every .pxd (cheap: no toolchain asked)."""
    h = hashlib.sha256()
    for name, rel in COMPILED.items():
        h.update(name.encode() + b"\0" + (ROOT / rel).read_bytes() + b"\0")
    for rel, data in _pxd_files().items():
        h.update(rel.encode() + b"\0" + data + b"\0")
    return h.hexdigest()


def _run(cmd: list[str], cwd: Path) -> str | None:
    """Run a build step; the last line of its complaint if it fails, else None."""
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    if r.returncode == 0:
        return None
    return (r.stderr.strip() or r.stdout.strip() or "no output").splitlines()[-1]


def _cythonize(names: list[str], tmp: Path) -> None:
    """C files for the modules ``names`` (laid out in ``tmp`` as in an FMU), each beside its
    ``.py``: one Cython process for all of them (Cython's start-up once), module by module only
    to name the one that fails."""
    directives = ",".join(f"{k}={v}" for k, v in CYTHON_DIRECTIVES.items())
    # relative sources: the objects record no temporary folder
    cmd = [sys.executable, "-m", "cython", "-X", directives]
    if _run([*cmd, *(n.replace(".", "/") + ".py" for n in names)], tmp) is None:
        return
    for name in names:
        last = _run([*cmd, name.replace(".", "/") + ".py"], tmp)
        if last is not None:
            raise BuildError(f"compiling {COMPILED[name]} failed: {last}")


def _cc(name: str, tmp: Path, dest: Path) -> None:
    """Compile module ``name``'s C file (see :func:`_cythonize`) to the extension module ``dest``."""
    c_file = name.replace(".", "/") + ".c"
    include = sysconfig.get_paths()["include"]
    last = _run([*_compiler(), *_cflags(), "-I", include, "-o", str(dest), c_file], tmp)
    if last is not None:
        raise BuildError(f"compiling {COMPILED[name]} failed: {last}")


def _compile_group(names: list[str], tmp: Path, built: Path) -> None:
    _cythonize(names, tmp)
    for name in names:
        _cc(name, tmp, built / f"{name}.so")


def _groups(names: list[str], jobs: int) -> list[list[str]]:
    """``names`` in ``jobs`` groups of about equal work (the source's size for the compile
    time), largest first: the longest compiles do not come last."""
    groups: list[list[str]] = [[] for _ in range(max(1, min(jobs, len(names))))]
    work = [0] * len(groups)
    for name in sorted(names, key=lambda n: -(ROOT / COMPILED[n]).stat().st_size):
        i = work.index(min(work))
        groups[i].append(name)
        work[i] += (ROOT / COMPILED[name]).stat().st_size
    return groups


def _layout(tmp: Path) -> None:
    """The compiled modules' sources in ``tmp`` under their names inside an FMU (packages with
    their ``__init__.py`` and ``.pxd`` files: Cython names a module after its packages)."""
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, tmp / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    for name, rel in COMPILED.items():
        dest = tmp / (name.replace(".", "/") + ".py")
        if not dest.exists():
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(ROOT / rel, dest)
            for parent in dest.relative_to(tmp).parents:
                if parent != Path("."):
                    (tmp / parent / "__init__.py").touch()


def _cached_file(name: str, options: dict) -> Path:
    """Where the cache keeps module ``name`` compiled: under the hash of its source, every .pxd
    (they cimport each other) and the build options."""
    h = hashlib.sha256(json.dumps(options, sort_keys=True).encode())
    h.update(name.encode() + b"\0" + (ROOT / COMPILED[name]).read_bytes() + b"\0")
    for rel, data in _pxd_files().items():
        h.update(rel.encode() + b"\0" + data + b"\0")
    return cache_root() / "compiled" / h.hexdigest()[:32] / module_file(name)


def _cache(options: dict | None = None) -> dict[str, Path]:
    options = options or build_options()
    return {name: _cached_file(name, options) for name in COMPILED}


def compile_models(jobs: int = 2) -> dict[str, Path]:
    """The compiled modules, {module name: extension module file}, from the cache or compiled now
    (in ``jobs`` parallel groups). Raises BuildError when compiling fails."""
    objects = _cache()
    missing = [name for name, f in objects.items() if not f.is_file()]
    if not missing:
        return objects
    with tempfile.TemporaryDirectory(prefix="robocosim_cython_") as tmp_dir:
        tmp = Path(tmp_dir)
        _layout(tmp)
        built = tmp / "objects"
        built.mkdir()
        from concurrent.futures import ThreadPoolExecutor  # here: a run compiling nothing skips it

        groups = _groups(missing, jobs)
        with ThreadPoolExecutor(max_workers=len(groups)) as pool:
            futures = [pool.submit(_compile_group, g, tmp, built) for g in groups]
            for f in futures:
                f.result()
        for name in missing:
            objects[name].parent.mkdir(parents=True, exist_ok=True)
            part = objects[name].with_name(objects[name].name + f".{os.getpid()}.tmp")
            shutil.copyfile(built / f"{name}.so", part)
            part.replace(objects[name])
    return objects


def fmu_entries(names, objects: dict[str, Path]) -> dict[str, bytes]:
    """resources/ entries for an FMU with the modules ``names``: each compiled module beside its
    ``.py`` and the manifest the FMU's loader checks (source hash, object hash, Python)."""
    entries, modules = {}, {}
    for name in sorted(names):
        data = objects[name].read_bytes()
        entries[f"resources/{module_file(name)}"] = data
        modules[name] = {
            "file": module_file(name),
            "source_sha256": hashlib.sha256((ROOT / COMPILED[name]).read_bytes()).hexdigest(),
            "object_sha256": hashlib.sha256(data).hexdigest(),
        }
    manifest = {"python": extension_suffix(), "modules": modules}
    entries[f"resources/{MANIFEST_FILE}"] = (json.dumps(manifest, indent=1) + "\n").encode()
    return entries


def guid_content(arcname: str, data: bytes) -> bytes:
    """What of an FMU entry its GUID / instantiation token hashes: compiled objects not at all
    (their bytes differ from build to build), the manifest without the object hashes; the
    sources and build options stand for them."""
    if arcname.startswith("resources/") and arcname.endswith(extension_suffix()):
        return b""
    if arcname == f"resources/{loader.code_file()}":
        return b""  # derived from the sources (and the Python, part of the build's fingerprint)
    if arcname == f"resources/{MANIFEST_FILE}":
        manifest = json.loads(data)
        for entry in manifest["modules"].values():
            entry.pop("object_sha256", None)
        return json.dumps(manifest, sort_keys=True).encode()
    return data


class Models:
    """The model classes an in-process run uses: from the compiled modules when they are built
    for the current sources (``robocosim build`` puts them in the cache), else the plain Python.
    ``compiled`` says which; ``note`` why not, when compiled modules exist but cannot run."""

    def __init__(self, modules: dict, compiled: bool, note: str | None = None) -> None:
        self.compiled, self.note = compiled, note
        self.RobotPlant = modules["plant_src.model"].RobotPlant
        self.RosenbrockIntegrator = modules["plant_src.integrator"].RosenbrockIntegrator
        self.CooperativeController = modules["controller_src.law"].CooperativeController
        self.SampledController = modules["controller_src.sampled"].SampledController


_MODELS: dict[str, Models] = {}
_NAMES = ("plant_src.model", "plant_src.integrator", "controller_src.law", "controller_src.sampled")


def _plain_models(note: str | None = None) -> Models:
    import importlib

    return Models({n: importlib.import_module(n) for n in _NAMES}, False, note)


def _cached_objects() -> dict[str, Path] | None:
    """The compiled modules of the current sources in the cache, or None if not all are there."""
    if toolchain_problem():
        return None
    objects = _cache()
    return objects if all(f.is_file() for f in objects.values()) else None


def models() -> Models:
    """The model classes for in-process runs (see :class:`Models`); ``ROBOCOSIM_PURE_PYTHON``
    forces the plain Python. The compiled modules are imported once per process, under private
    names (the host's ``plant_src`` and ``controller_src`` stay the plain Python)."""
    if pure_python_forced():
        return _plain_models()
    objects = _cached_objects()
    if objects is None:
        return _plain_models()
    key = "inprocess_" + sources_key()[:24]
    if key not in _MODELS:
        files = {
            p.relative_to(ROOT).as_posix(): p.read_bytes()
            for pkg in PACKAGES
            for p in sorted((ROOT / pkg).glob("*.py"))
        }
        extensions = {n: str(objects[n]) for n in COMPILED if n.split(".")[0] in PACKAGES}
        try:
            holder = loader.import_private(files, str(ROOT), _NAMES, key, extensions)
            _MODELS[key] = Models(holder.modules, True)
        except Exception as exc:  # noqa: BLE001 - any failure of a compiled module: plain Python
            return _plain_models(f"compiled models failed to load ({exc}): {loader.PLAIN_PYTHON}")
    return _MODELS[key]


def code_entry(entries: dict[str, bytes]) -> dict[str, bytes]:
    """The resources/ entry with the code of every ``.py`` of ``entries`` marshalled for the
    building Python, so that instantiating the FMU compiles no Python source (the loader compiles
    the sources instead for another Python or a source that differs)."""
    files = {n[len("resources/") :]: b for n, b in entries.items() if n.startswith("resources/")}
    return {f"resources/{loader.code_file()}": loader.marshal_code(files)}
