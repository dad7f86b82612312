"""The paper's two FMUs: where their adapters and models are, their units and dependencies, and
building them (``robocosim build``) when missing or stale.

A folder of built FMUs carries robocosim's marker (kind ``fmus``,
:mod:`orchestration.output.ownership`) listing each FMU it built there, with its FMI version and
the fingerprint of its sources. Only those are rebuilt: an FMU of another FMI version, or one
robocosim did not build there, is refused in one line and never overwritten."""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

from orchestration.errors import BuildError, FmuFileError
from orchestration.fmi import compiled
from orchestration.fmi.build import (
    BUILD_INFO_FILE,
    ROOT,
    _bundle,
    complete_description,
    python_config,
    pythonfmu_build,
    read_raw_fmu,
    runtime_fingerprint,
    write_fmu,
)
from orchestration.fmi.inspect import register_build_hint

#: the FMUs' slave scripts: FMI adapters of the models, no physics
ADAPTERS = Path(__file__).resolve().parent / "adapters"


@dataclass(frozen=True)
class PaperFmu:
    """One of the paper's FMUs: its model name (also its adapter's and its file's), its instance in
    the paper's system, the packages it carries, whether its outputs depend directly on its
    inputs, and the modules that declare its ports and its parameters."""

    name: str
    instance: str
    packages: tuple[str, ...]
    feedthrough: bool
    ports: str  # module with INPUT_PORTS and OUTPUT_PORTS
    parameters: tuple[str, str]  # (module, ParameterSet class)

    @property
    def file_name(self) -> str:
        return f"{self.name}.fmu"

    @property
    def script(self) -> Path:
        return ADAPTERS / f"{self.name}.py"

    @property
    def package_dirs(self) -> tuple[Path, ...]:
        return tuple(ROOT / p for p in self.packages)

    def parameter_set(self):
        """The model's ParameterSet class."""
        module, cls = self.parameters
        return getattr(importlib.import_module(module), cls)


#: the registry of the paper's FMUs, in build order (the one place that lists them)
PAPER_FMUS: dict[str, PaperFmu] = {
    f.name: f
    for f in (
        PaperFmu(
            "RobotPlant",
            "plant",
            ("plant_src",),
            False,
            "plant_src.model",
            ("plant_src.model", "PlantParameters"),
        ),
        PaperFmu(
            "CooperativeController",
            "controller",
            ("controller_src", "plant_src"),
            True,
            "controller_src.law",
            ("controller_src.parameters", "ControllerParameters"),
        ),
    )
}
FMU_NAMES = tuple(PAPER_FMUS)


@dataclass(frozen=True)
class _FmuSource:
    """What one FMU is built from: its adapter script, the packages it carries, feedthrough."""

    script: Path
    packages: tuple[Path, ...]
    feedthrough: bool


def _sources() -> dict[str, _FmuSource]:
    return {n: _FmuSource(f.script, f.package_dirs, f.feedthrough) for n, f in PAPER_FMUS.items()}


def _units(name: str) -> tuple[dict[str, str], dict[str, float], dict[str, str]]:
    """(variable -> unit, parameter -> default, rate port -> the input it is the derivative of)
    of the model behind FMU ``name``."""
    fmu = PAPER_FMUS[name]
    ports = importlib.import_module(fmu.ports)
    specs = fmu.parameter_set().SPECS
    units = {s.name: s.unit for s in specs}
    units.update({p.name: p.unit for p in ports.INPUT_PORTS + ports.OUTPUT_PORTS})
    derivatives = {p.name: p.derivative_of for p in ports.INPUT_PORTS if p.derivative_of}
    return units, {s.name: s.default for s in specs}, derivatives


def _build_hint(p: Path) -> str:
    """For a missing paper FMU: how to build it (relative paths count from the current folder)."""
    d = str(p.parent)
    return (
        f" (seen from {Path.cwd()}): build the paper FMUs with paper_system({d!r}, "
        f"build=True) or `robocosim build --fmu-dir {d}`"
    )


for _fmu in PAPER_FMUS.values():
    register_build_hint(_fmu.file_name, _build_hint)


def _complete_description(xml: bytes, name: str, feedthrough: bool) -> ET.Element:
    units, defaults, derivatives = _units(name)
    return complete_description(xml, name, units, feedthrough, defaults, derivatives)


def _source_fingerprint(src: _FmuSource, fmi_version: int = 2, runtime: str | None = None) -> str:
    """SHA-256 of what the FMU of ``src`` is built from; ``runtime``: the binary's
    :func:`runtime_fingerprint` for ``fmi_version``, if known already."""
    h = hashlib.sha256((runtime or runtime_fingerprint(f"fmi{fmi_version}.c")).encode())
    for arcname, data in sorted(_bundle(src.packages).items()):
        h.update(arcname.encode() + b"\0" + data)
    h.update(src.script.read_bytes())
    return h.hexdigest()


def _finish(
    raw_fmu: Path, dest: Path, name: str, src: _FmuSource, fmi_version: int = 2, objects=None
) -> Path:
    entries = read_raw_fmu(raw_fmu)
    entries.update(_bundle(src.packages))
    info = {"sources": _source_fingerprint(src, fmi_version), "python": python_config()}
    if objects:  # the compiled modules of the packages it carries, beside their .py
        packages = {p.name for p in src.packages}
        names = [n for n in objects if n.split(".")[0] in packages | {"orchestration", name}]
        entries.update(compiled.fmu_entries(names, objects))
        info["compiled"] = compiled.sources_key()
        info["compiled_options"] = compiled.build_options()  # in the GUID, as the sources
    entries[f"resources/{BUILD_INFO_FILE}"] = (
        json.dumps(info, indent=1, sort_keys=True) + "\n"
    ).encode()
    entries.update(compiled.code_entry(entries))
    md = _complete_description(entries.pop("modelDescription.xml"), name, src.feedthrough)
    if fmi_version == 3:
        from orchestration.fmi.build3 import fmi3_description, write_fmu3

        return write_fmu3(dest, entries, fmi3_description(md))
    return write_fmu(dest, entries, md)


#: FMI versions the paper FMUs are built for; the FMI 3.0 ones go to ``<dir>/fmi3/``
FMI_VERSIONS = (2, 3)


def fmu_folder(out_dir: str | Path, fmi_version: int) -> Path:
    """Where the FMUs of ``fmi_version`` are when ``out_dir`` holds the FMI 2.0 ones."""
    return Path(out_dir) / "fmi3" if fmi_version == 3 else Path(out_dir)


def stale_fmus(
    out_dir: str | Path = ROOT / "fmus", names=FMU_NAMES, fmi_version: int = 2
) -> list[str]:
    """Names of the FMUs (of ``fmi_version``) in ``out_dir`` that are missing or were built from
    other sources (or for another Python)."""
    stale = []
    # what both FMUs are built with, read once
    sources, runtime = _sources(), runtime_fingerprint(f"fmi{fmi_version}.c")
    compiled_key = None
    for name in names:
        path = Path(out_dir) / f"{name}.fmu"
        try:
            with zipfile.ZipFile(path) as z:
                info = json.loads(z.read(f"resources/{BUILD_INFO_FILE}"))
            sources_of, key = info["sources"], info.get("compiled")
        except (OSError, KeyError, ValueError, TypeError, AttributeError, zipfile.BadZipFile):
            stale.append(name)
            continue
        if sources_of != _source_fingerprint(sources[name], fmi_version, runtime):
            stale.append(name)
        elif key:
            compiled_key = compiled_key or compiled.sources_key()
            if key != compiled_key:
                stale.append(name)  # compiled from other sources (a .pxd changed)
    return stale


def compiled_objects(pure_python: bool = False, note=None) -> dict | None:
    """The compiled modules for the FMUs (compiled now or from the cache), or None for plain
    Python FMUs: with ``pure_python``, or without Cython or a C compiler (``note`` then receives
    one line saying so)."""
    if pure_python:
        return None
    problem = compiled.toolchain_problem()
    if problem:
        if note is not None:
            note(f"{problem}: building plain-Python FMUs (the models run uncompiled)")
        return None
    return compiled.compile_models()


def fmu_manifest(folder: str | Path) -> dict:
    """The marker of a folder of built FMUs (an empty one if it has none):
    ``{"kind": "fmus", "files": [...], "fmus": {file name: {"fmi_version", "sources"}}}``."""
    from orchestration.output.ownership import read_marker

    marker = read_marker(Path(folder))
    if marker is None or marker["kind"] != "fmus":
        return {"kind": "fmus", "files": [], "fmus": {}}
    return dict(marker, fmus=dict(marker.get("fmus") or {}), files=list(marker.get("files") or ()))


def record_files(folder: str | Path, names, fmus: dict | None = None) -> None:
    """List the files ``names`` (and the FMU entries ``fmus``) in ``folder``'s marker."""
    from orchestration.durable import write_bytes
    from orchestration.output.ownership import MARKER

    m = fmu_manifest(folder)
    m["files"] = sorted(set(m["files"]) | set(names))
    m["fmus"].update(fmus or {})
    write_bytes(Path(folder) / MARKER, (json.dumps(m, indent=1, sort_keys=True) + "\n").encode())


def _declared_version(path: Path) -> str | None:
    """The ``fmiVersion`` an FMU file declares, None if it cannot be read."""
    try:
        with zipfile.ZipFile(path) as z:
            with z.open("modelDescription.xml") as f:
                for _, el in ET.iterparse(f, events=("start",)):
                    return el.get("fmiVersion")
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, ET.ParseError):
        return None
    return None


def check_rebuildable(out_dir: str | Path, names, fmi_version: int) -> None:
    """Refuse (:class:`FmuFileError`, one line) to build over an FMU of ``names`` in ``out_dir``
    that robocosim did not build there for ``fmi_version`` (by the folder's marker)."""
    folder = Path(out_dir)
    built = fmu_manifest(folder)["fmus"]
    for name in names:
        path = folder / f"{name}.fmu"
        if not os.path.lexists(path):
            continue
        entry = built.get(path.name)
        if entry is not None and entry.get("fmi_version") == fmi_version:
            # its own bytes, or damaged (no model description): robocosim's to rebuild
            if entry.get("sha256") in (None, _sha256(path)) or _declared_version(path) is None:
                continue
            raise FmuFileError(
                f"{path} was changed since robocosim built it there and is not rebuilt; "
                f"remove it or choose another folder"
            )
        raise FmuFileError(_not_rebuilt(path, fmi_version, entry))


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _not_rebuilt(path: Path, fmi_version: int, entry: dict | None) -> str:
    """Why the FMU ``path`` is not rebuilt for ``fmi_version`` (``entry``: its marker's)."""
    declared = _declared_version(path)
    version = f"{entry['fmi_version']}.0" if entry and entry.get("fmi_version") else declared
    if version is None or version.startswith(f"{fmi_version}."):
        return (
            f"{path} was not built there by robocosim (the folder's marker does not list it) "
            f"and is not rebuilt; remove it or choose another folder"
        )
    way = (
        f"; for the FMI 3.0 pair give --fmi-version 3 --fmu-dir {path.parent.parent}"
        if version.startswith("3") and path.parent.name == "fmi3"
        else "; remove it or choose another folder"
    )
    return f"{path} is an FMI {version} FMU, not rebuilt as FMI {fmi_version}.0{way}"


def ensure_fmus(out_dir: str | Path = ROOT / "fmus", note=None, fmi_version: int = 2) -> list[str]:
    """Build the FMUs (of ``fmi_version``) in ``out_dir`` that are missing or stale
    (:func:`stale_fmus`) and that robocosim built there (:func:`check_rebuildable`); ``note``
    (optional) receives one line before anything is built. Returns the names built."""
    stale = stale_fmus(out_dir, fmi_version=fmi_version)
    if stale:
        check_rebuildable(out_dir, stale, fmi_version)
        if note is not None:
            note(
                f"building {', '.join(stale)} into {out_dir}/ (missing or built from other "
                f"sources) ..."
            )
        build_fmus(out_dir, stale, fmi_version, compiled.pure_python_forced(), note)
    return stale


def build_fmus(
    out_dir: str | Path = ROOT / "fmus",
    names=FMU_NAMES,
    fmi_version: int = 2,
    pure_python: bool = False,
    note=None,
) -> dict[str, Path]:
    """Build the FMUs ``names`` for FMI ``fmi_version`` (2 or 3) into ``out_dir``, their models
    compiled unless ``pure_python`` or no compiler (see :func:`compiled_objects`); return
    {name: path}."""
    if fmi_version not in FMI_VERSIONS:
        raise BuildError(f"FMI version {fmi_version!r} is not one of 2, 3")
    out = Path(out_dir)
    sources = _sources()
    for name in names:
        if name not in sources:
            raise BuildError(f"unknown FMU '{name}' (known: {', '.join(FMU_NAMES)})")
    check_rebuildable(out, names, fmi_version)
    out.mkdir(parents=True, exist_ok=True)
    objects = compiled_objects(pure_python, note)
    built = {}
    for name in names:
        src = sources[name]
        with tempfile.TemporaryDirectory(prefix="robocosim_build_") as tmp:
            raw = pythonfmu_build(src.script, src.packages, Path(tmp))
            built[name] = _finish(raw, out / f"{name}.fmu", name, src, fmi_version, objects)
        entry = {
            "fmi_version": fmi_version,
            "sources": _source_fingerprint(src, fmi_version),
            "sha256": _sha256(built[name]),
        }
        record_files(out, [f"{name}.fmu"], {f"{name}.fmu": entry})
    return built
