"""Build any pythonfmu slave script as an FMU that runs in any FMI 2.0 host (the paper's two FMUs:
:mod:`orchestration.paper.fmus`).

pythonfmu 0.7 writes the model description from the slave class. Its native binary is not used:
each FMU gets this project's binary (``fmu_runtime/fmi2.c`` on the core ``cosim_core.c``, compiled
here with the C compiler, ``$CC`` or ``gcc``), which loads libpython by itself when the host has no Python and loads the FMU's
code from its own ``resources/`` under private module names (``fmu_runtime/loader.py``). The build
records the Python it was made with (version, shared library, installation prefix): the host
machine needs that Python version installed, nothing else. Besides, pythonfmu writes no units, no
output dependencies, no initial unknowns, a random GUID and a time stamp; after its build each FMU is
rewritten so that

* every Real variable carries its SI unit (``UnitDefinitions`` with base-unit exponents),
* ``ModelStructure/Outputs`` declares the dependencies: the plant's outputs depend on no input (no
  direct feedthrough), the controller's on all of its inputs; ``InitialUnknowns`` lists the outputs,
* the GUID is derived from the FMU's content and the archive is written in a fixed order with fixed
  time stamps, so identical sources give identical bytes (on one machine: the recorded Python
  paths are part of the content),
* ``resources/robocosim_build.json`` records the fingerprint of the sources, so a stale FMU is
  rebuilt, and the Python the binary looks for.

The pythonfmu build runs in a child process, so the builder's imports never leak into the caller.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from orchestration.durable import write_bytes
from orchestration.errors import BuildError
from orchestration.fmi.compiled import guid_content

ROOT = Path(__file__).resolve().parents[2]


RUNTIME = Path(__file__).resolve().parents[1] / "fmu_runtime"


#: file in an FMU's resources/ that records the fingerprint of its sources
BUILD_INFO_FILE = "robocosim_build.json"


#: SI base-unit exponents (kg, m, s, rad) of every unit the models use
UNIT_BASE: dict[str, dict[str, int]] = {
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/s": {"kg": 1, "m": 1, "s": -3},
    "N/m": {"kg": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m/s": {"kg": 1, "m": 2, "s": -3},
    "N.m/s2": {"kg": 1, "m": 2, "s": -4},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "kg/s": {"kg": 1, "s": -1},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
}


def _bundle(packages: tuple[Path, ...]) -> dict[str, bytes]:
    """resources/ entries of the packages an adapter imports, and of ``ModelSlave``'s runtime."""
    files = {}
    for pkg in packages:
        for f in sorted(pkg.rglob("*.py")):
            if "__pycache__" not in f.parts:
                files[f"resources/{pkg.name}/{f.relative_to(pkg).as_posix()}"] = f.read_bytes()
    files["resources/orchestration/__init__.py"] = (
        ROOT / "orchestration" / "__init__.py"
    ).read_bytes()
    for name in ("__init__.py", "slave.py"):
        files[f"resources/orchestration/fmu_runtime/{name}"] = (RUNTIME / name).read_bytes()
    return files


# ------------------------------------------------------------------ the binary
def python_config() -> dict[str, str]:
    """What the FMU binary records of the building Python: its version, shared library (path and
    soname) and installation prefix (the home of an interpreter the binary starts)."""
    soname = (
        sysconfig.get_config_var("INSTSONAME")
        or f"libpython{sys.version_info.major}.{sys.version_info.minor}.so.1.0"
    )
    libdir = sysconfig.get_config_var("LIBDIR") or os.path.join(sys.base_prefix, "lib")
    return {
        "version": f"{sys.version_info.major}.{sys.version_info.minor}",
        "libpython": os.path.join(libdir, soname),
        "soname": soname,
        "home": sys.base_prefix,
    }


def _c_string(text: str | bytes) -> str:
    data = text.encode() if isinstance(text, str) else text
    return (
        '"'
        + "".join(chr(b) if 32 <= b < 127 and chr(b) not in '"\\?' else f"\\{b:03o}" for b in data)
        + '"'
    )


#: compiler flags and libraries of the FMU binary
_CFLAGS = ("-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-std=gnu11", "-Wall")
_LIBS = ("-ldl", "-lm", "-lpthread")


def compile_binary(
    dest: Path,
    guid: str,
    model_identifier: str,
    python: dict[str, str] | None = None,
    source: str = "fmi2.c",
) -> Path:
    """Compile ``fmu_runtime/<source>`` (``fmi2.c``, or ``fmi3.c`` for FMI 3.0 with ``guid`` the
    instantiation token) with the core (``cosim_core.c``) for one FMU into ``dest`` (a shared
    library); ``python`` overrides entries of :func:`python_config` (the Python the binary looks
    for)."""
    cc = os.environ.get("CC") or "gcc"
    if shutil.which(cc) is None:
        raise BuildError(
            f"no C compiler '{cc}' found (set CC): the FMU binary is compiled at build time"
        )
    import fmpy

    include = Path(fmpy.__file__).parent / "c-code"
    loader = (RUNTIME / "loader.py").read_bytes()
    cfg = {**python_config(), **(python or {})}
    header = "\n".join(
        [
            f"#define ROBOCOSIM_GUID {_c_string(guid)}",
            f"#define ROBOCOSIM_MODEL_IDENTIFIER {_c_string(model_identifier)}",
            f"#define ROBOCOSIM_PY_VERSION {_c_string(cfg['version'])}",
            f"#define ROBOCOSIM_LIBPYTHON {_c_string(cfg['libpython'])}",
            f"#define ROBOCOSIM_LIBPYTHON_SONAME {_c_string(cfg['soname'])}",
            f"#define ROBOCOSIM_PYTHON_HOME {_c_string(cfg['home'])}",
            f"#define ROBOCOSIM_LOADER_MODULE "
            f"{_c_string('_robocosim_fmu_loader_' + hashlib.sha256(loader).hexdigest()[:16])}",
            f"static const char ROBOCOSIM_LOADER[] = {_c_string(loader)};",
            "",
        ]
    )
    with tempfile.TemporaryDirectory(prefix="robocosim_cc_") as tmp:
        config = Path(tmp) / "robocosim_config.h"
        config.write_text(header)
        cmd = [
            cc,
            *_CFLAGS,
            "-I",
            str(include),
            f'-DROBOCOSIM_CONFIG="{config}"',
            "-o",
            str(dest),
            str(RUNTIME / source),
            str(RUNTIME / "cosim_core.c"),  # the core under the adapter
            *_LIBS,
        ]
        r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise BuildError(
            f"compiling the FMU binary failed: {(r.stderr.strip() or 'no output').splitlines()[-1]}"
        )
    return dest


def package_fingerprint(package_dir: str | Path) -> str:
    """SHA-256 over the ``*.py`` files of a package (relative names and contents)."""
    root = Path(package_dir)
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        if "__pycache__" not in f.parts:
            h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def runtime_fingerprint(source: str = "fmi2.c") -> str:
    """SHA-256 of what the binary is made of: its adapter (``fmi2.c`` or ``fmi3.c``), the core
    with the Python embedding it includes, the loader and the recorded Python."""
    h = hashlib.sha256()
    for f in (source, "core.h", "cosim_core.c", "python_embed.h", "loader.py"):
        h.update((RUNTIME / f).read_bytes())
    h.update(json.dumps(python_config(), sort_keys=True).encode())
    return h.hexdigest()


def child(el: ET.Element, path: str) -> ET.Element:
    """The element at ``path`` under ``el``; a BuildError names it if the description lacks it."""
    found = el.find(path)
    if found is None:
        raise BuildError(f"the model description has no {path} in <{el.tag}>")
    return found


def attr(el: ET.Element, key: str) -> str:
    """The attribute ``key`` of ``el``; a BuildError names it if the description lacks it."""
    value = el.get(key)
    if value is None:
        raise BuildError(f"<{el.tag}> of the model description has no attribute '{key}'")
    return value


def complete_description(
    xml: bytes,
    name: str,
    units: dict[str, str],
    feedthrough: bool,
    defaults: dict[str, float] | None = None,
    derivatives: dict[str, str] | None = None,
    unit_base: dict[str, dict[str, int]] = UNIT_BASE,
) -> ET.Element:
    """What pythonfmu's model description lacks, added: SI units with their UnitDefinitions,
    full-precision parameter starts, input-rate ports (``derivative``), output dependencies (all
    inputs with ``feedthrough``, else none) and InitialUnknowns.

    ``units`` maps every variable to its unit ("1" for none; a missing one is a BuildError),
    ``defaults`` parameters to their start values, ``derivatives`` a rate port to the input it is
    the derivative of; ``unit_base`` gives each unit's SI base exponents.
    """
    root = ET.fromstring(xml)
    root.attrib.pop("generationDateAndTime", None)
    svs = child(root, "ModelVariables").findall("ScalarVariable")
    index_of = {attr(sv, "name"): k for k, sv in enumerate(svs, start=1)}
    used = set()
    for sv in svs:
        used |= _complete_variable(
            sv, name, units, defaults or {}, derivatives or {}, index_of, unit_base
        )
    # UnitDefinitions go right after CoSimulation (FMI 2.0 schema order)
    defs = ET.Element("UnitDefinitions")
    for unit in sorted(used):
        u = ET.SubElement(defs, "Unit", name=unit)
        ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in unit_base[unit].items()})
    root.insert(list(root).index(child(root, "CoSimulation")) + 1, defs)
    _model_structure(root, svs, feedthrough)
    return root


def _model_structure(root: ET.Element, svs: list[ET.Element], feedthrough: bool) -> None:
    """ModelStructure anew: every output depends on every input (``feedthrough``) or on none, and
    is an initial unknown."""
    causality = [sv.get("causality") for sv in svs]
    inputs = [k for k, c in enumerate(causality, start=1) if c == "input"]
    outputs = [k for k, c in enumerate(causality, start=1) if c == "output"]
    structure = child(root, "ModelStructure")
    for old in list(structure):
        structure.remove(old)
    deps = " ".join(map(str, inputs)) if feedthrough else ""
    out_node = ET.SubElement(structure, "Outputs")
    init_node = ET.SubElement(structure, "InitialUnknowns")
    for index in outputs:
        ET.SubElement(out_node, "Unknown", index=str(index), dependencies=deps)
        ET.SubElement(init_node, "Unknown", index=str(index))


def _complete_variable(
    sv: ET.Element,
    name: str,
    units: dict[str, str],
    defaults: dict[str, float],
    derivatives: dict[str, str],
    index_of: dict[str, int],
    unit_base: dict[str, dict[str, int]],
) -> set[str]:
    """One ScalarVariable of FMU ``name`` given its unit, full-precision start and ``derivative``
    (see :func:`complete_description`); returns the units it uses (none or one)."""
    vname = attr(sv, "name")
    unit = units.get(vname)
    if unit is None:
        raise BuildError(f"{name}: variable '{vname}' has no declared unit")
    real = sv.find("Real")
    if real is None:
        return set()
    if vname in defaults:
        # pythonfmu writes %.16g, which does not round-trip every double: write repr()
        real.set("start", repr(float(defaults[vname])))
    used = set()
    if unit != "1":
        if unit not in unit_base:
            raise BuildError(f"{name}: unit '{unit}' of '{vname}' has no SI definition")
        real.set("unit", unit)
        used.add(unit)
    if vname in derivatives:
        real.set("derivative", str(index_of[derivatives[vname]]))
    return used


#: the part of pythonfmu's package that the FMUs carry: what a slave class needs at run time (its
#: builder, CSV builder, deploy and CLI modules are left out)
PYTHONFMU_RUNTIME = (
    "_version.py",
    "default_experiment.py",
    "enums.py",
    "fmi2slave.py",
    "logmsg.py",
    "osutil.py",
    "variables.py",
)


_PYTHONFMU_INIT = b"""\"\"\"pythonfmu's run-time modules, as carried by a robocosim FMU (no builder).\"\"\"
from ._version import __version__
from .default_experiment import DefaultExperiment
from .enums import Fmi2Causality, Fmi2Initial, Fmi2Variability
from .fmi2slave import Fmi2Slave
from .variables import Boolean, Integer, Real, String
"""


def read_raw_fmu(raw_fmu: Path) -> dict[str, bytes]:
    """The files of a pythonfmu build, without folders, byte-code caches and binaries (write_fmu
    compiles the binary), with pythonfmu's run-time modules only."""
    entries = {}
    with zipfile.ZipFile(raw_fmu) as z:
        for n in z.namelist():
            if (
                n.endswith("/")
                or "__pycache__" in n
                or n.endswith(".pyc")
                or n.startswith("binaries/")
            ):
                continue
            if n.startswith("resources/pythonfmu/") and n.count("/") == 2:
                base = n.rsplit("/", 1)[1]
                if base == "__init__.py":
                    entries[n] = _PYTHONFMU_INIT
                    continue
                if base not in PYTHONFMU_RUNTIME:
                    continue
            entries[n] = z.read(n)
    return entries


def write_fmu(dest: Path, entries: dict[str, bytes], md: ET.Element) -> Path:
    """Write ``entries`` plus the model description ``md`` and the compiled binary as ``dest``: the
    GUID derived from the content and the binary's sources, the archive in a fixed order with fixed
    dates (identical content, identical bytes), replaced atomically."""
    md.set("guid", "")
    entries = {n: b for n, b in entries.items() if not n.startswith("binaries/")}
    h = hashlib.sha256()
    for arcname in sorted(entries):
        h.update(arcname.encode() + b"\0" + guid_content(arcname, entries[arcname]))
    ET.indent(md)
    h.update(ET.tostring(md, encoding="UTF-8"))
    h.update(runtime_fingerprint().encode())
    guid = "{" + str(uuid.UUID(bytes=h.digest()[:16])) + "}"
    md.set("guid", guid)
    identifier = attr(child(md, "CoSimulation"), "modelIdentifier")
    with tempfile.TemporaryDirectory(prefix="robocosim_bin_") as tmp:
        lib = compile_binary(Path(tmp) / f"{identifier}.so", guid, identifier)
        entries[f"binaries/linux64/{identifier}.so"] = lib.read_bytes()
    entries["modelDescription.xml"] = ET.tostring(md, encoding="UTF-8", xml_declaration=True)
    return write_bytes(dest, _deterministic_zip(entries))  # whole, or the old file kept


def _deterministic_zip(entries: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for arcname in sorted(entries):
            info = zipfile.ZipInfo(arcname, date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, entries[arcname])
    return buf.getvalue()


def pythonfmu_build(script: Path, packages=(), dest_dir: Path = Path(".")) -> Path:
    """Run pythonfmu's builder on ``script`` in a child process; return the raw FMU's path (its
    model description and resources, for :func:`read_raw_fmu` and :func:`write_fmu`)."""
    code = (
        "import sys; from pythonfmu import FmuBuilder; "
        "print(FmuBuilder.build_FMU(sys.argv[1], dest=sys.argv[2], project_files=sys.argv[3:], "
        "canGetAndSetFMUstate=True, canSerializeFMUstate=True))"
    )
    r = subprocess.run(
        [sys.executable, "-c", code, str(script), str(dest_dir), *map(str, packages)],
        capture_output=True,
        text=True,
        cwd=str(ROOT),
    )
    if r.returncode != 0:
        tail = (r.stderr.strip().splitlines() or ["no output"])[-1]
        raise BuildError(f"pythonfmu could not build {script.name}: {tail}")
    return Path(r.stdout.strip().splitlines()[-1])


def build_script_fmu(script: Path, packages=(), dest_dir: Path = Path(".")) -> Path:
    """Build the pythonfmu slave ``script`` (with ``packages`` in its resources) into
    ``dest_dir/<class name>.fmu``, with this project's binary; return its path."""
    dest_dir = Path(dest_dir)
    with tempfile.TemporaryDirectory(prefix="robocosim_build_") as tmp:
        raw = pythonfmu_build(Path(script), packages, Path(tmp))
        entries = read_raw_fmu(raw)
        md = ET.fromstring(entries.pop("modelDescription.xml"))
        md.attrib.pop("generationDateAndTime", None)
        return write_fmu(dest_dir / raw.name, entries, md)
