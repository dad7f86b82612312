"""The paper's two FMUs: where their adapters and models are, their units and dependencies, and
building them (``robocosim build``) when missing or stale."""

from __future__ import annotations

import hashlib
import json
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

from orchestration.errors import BuildError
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

FMU_NAMES = ("RobotPlant", "CooperativeController")
#: the FMUs' slave scripts: FMI adapters of the models, no physics
ADAPTERS = Path(__file__).resolve().parent / "adapters"


@dataclass(frozen=True)
class _FmuSource:
    script: Path
    packages: tuple[Path, ...]
    feedthrough: bool


def _sources() -> dict[str, _FmuSource]:
    return {
        "RobotPlant": _FmuSource(ADAPTERS / "RobotPlant.py", (ROOT / "plant_src",), False),
        "CooperativeController": _FmuSource(
            ADAPTERS / "CooperativeController.py",
            (ROOT / "controller_src", ROOT / "plant_src"),
            True,
        ),
    }


def _units(name: str) -> tuple[dict[str, str], dict[str, float], dict[str, str]]:
    """(variable -> unit, parameter -> default, rate port -> the input it is the derivative of)
    of the model behind FMU ``name``."""
    if name == "RobotPlant":
        from plant_src.model import INPUT_PORTS, OUTPUT_PORTS
        from plant_src.model import PlantParameters as P
    else:
        from controller_src.law import INPUT_PORTS, OUTPUT_PORTS
        from controller_src.parameters import ControllerParameters as P
    units = {s.name: s.unit for s in P.SPECS}
    units.update({p.name: p.unit for p in INPUT_PORTS + OUTPUT_PORTS})
    derivatives = {p.name: p.derivative_of for p in INPUT_PORTS if p.derivative_of}
    return units, {s.name: s.default for s in P.SPECS}, derivatives


def _complete_description(xml: bytes, name: str, feedthrough: bool) -> ET.Element:
    units, defaults, derivatives = _units(name)
    return complete_description(xml, name, units, feedthrough, defaults, derivatives)


def _source_fingerprint(src: _FmuSource) -> str:
    h = hashlib.sha256(runtime_fingerprint().encode())
    for arcname, data in sorted(_bundle(src.packages).items()):
        h.update(arcname.encode() + b"\0" + data)
    h.update(src.script.read_bytes())
    return h.hexdigest()


def _finish(raw_fmu: Path, dest: Path, name: str, src: _FmuSource) -> Path:
    entries = read_raw_fmu(raw_fmu)
    entries.update(_bundle(src.packages))
    info = {"sources": _source_fingerprint(src), "python": python_config()}
    entries[f"resources/{BUILD_INFO_FILE}"] = (
        json.dumps(info, indent=1, sort_keys=True) + "\n"
    ).encode()
    md = _complete_description(entries.pop("modelDescription.xml"), name, src.feedthrough)
    return write_fmu(dest, entries, md)


def stale_fmus(out_dir: str | Path = ROOT / "fmus", names=FMU_NAMES) -> list[str]:
    """Names of the FMUs in ``out_dir`` that are missing or were built from other sources (or for
    another Python)."""
    stale = []
    for name in names:
        path = Path(out_dir) / f"{name}.fmu"
        try:
            with zipfile.ZipFile(path) as z:
                info = json.loads(z.read(f"resources/{BUILD_INFO_FILE}"))["sources"]
        except (OSError, KeyError, ValueError, zipfile.BadZipFile):
            stale.append(name)
            continue
        if info != _source_fingerprint(_sources()[name]):
            stale.append(name)
    return stale


def ensure_fmus(out_dir: str | Path = ROOT / "fmus", note=None) -> list[str]:
    """Build the FMUs in ``out_dir`` that are missing or stale (:func:`stale_fmus`); ``note``
    (optional) receives one line before anything is built. Returns the names built."""
    stale = stale_fmus(out_dir)
    if stale:
        if note is not None:
            note(
                f"building {', '.join(stale)} into {out_dir}/ (missing or built from other "
                f"sources) ..."
            )
        build_fmus(out_dir, stale)
    return stale


def build_fmus(out_dir: str | Path = ROOT / "fmus", names=FMU_NAMES) -> dict[str, Path]:
    """Build the FMUs ``names`` into ``out_dir``; return {name: path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sources = _sources()
    built = {}
    for name in names:
        if name not in sources:
            raise BuildError(f"unknown FMU '{name}' (known: {', '.join(FMU_NAMES)})")
        src = sources[name]
        with tempfile.TemporaryDirectory(prefix="robocosim_build_") as tmp:
            raw = pythonfmu_build(src.script, src.packages, Path(tmp))
            built[name] = _finish(raw, out / f"{name}.fmu", name, src)
    return built
