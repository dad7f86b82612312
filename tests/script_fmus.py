"""Small analytical FMUs written as pythonfmu slave scripts (``fmus_src/``), built by the tests."""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from orchestration.fmi.build import build_script_fmu

HERE = Path(__file__).resolve().parent


def rewrite_archive(src: Path, dest: Path, change) -> Path:
    """A copy of the archive ``src`` (an FMU or SSP) at ``dest`` (may be ``src``), its entries
    {name: bytes} passed through ``change`` (which edits the dict in place)."""
    with zipfile.ZipFile(src) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    change(entries)
    with zipfile.ZipFile(dest, "w") as z:
        for n, data in entries.items():
            z.writestr(n, data)
    return dest


def declare_no_feedthrough(path: Path) -> None:
    """Rewrite an FMU's model description: its outputs depend on no input, and inputs named d<x>
    / dd<x> are declared as the derivatives of <x> / d<x> (input-rate ports)."""
    rewrite_archive(path, path, _no_feedthrough)


def _no_feedthrough(entries: dict[str, bytes]) -> None:
    root = ET.fromstring(entries["modelDescription.xml"])
    for u in root.find("ModelStructure").find("Outputs"):
        u.set("dependencies", "")
    svs = root.find("ModelVariables").findall("ScalarVariable")
    index = {sv.get("name"): k for k, sv in enumerate(svs, start=1)}
    for sv in svs:
        name = sv.get("name")
        if sv.get("causality") == "input" and name.startswith("d") and name[1:] in index:
            sv.find("Real").set("derivative", str(index[name[1:]]))
    entries["modelDescription.xml"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def build_test_fmus(d: Path) -> dict[str, Path]:
    """The analytical test FMUs in ``d``: an integrator (no feedthrough) and a gain."""
    integ = build_script_fmu(HERE / "fmus_src" / "TestIntegrator.py", dest_dir=d)
    gain = build_script_fmu(HERE / "fmus_src" / "TestGain.py", dest_dir=d)
    declare_no_feedthrough(integ)
    return {"integrator": integ, "gain": gain}
