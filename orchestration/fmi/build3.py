"""FMI 3.0 co-simulation variants of this project's Python FMUs, beside the FMI 2.0 ones.

The FMI 3.0 FMU is made from the same slave script and the same declarations as the FMI 2.0 one
(:mod:`orchestration.fmi.build`): its model description is the completed FMI 2.0 description
translated element by element (:func:`fmi3_description`), its resources are the same files, and
its binary is ``fmu_runtime/fmi3.c``, which maps the FMI 3.0 calls onto the same Python slave
object. So both versions of an FMU compute the same numbers bit for bit; only the interface
differs:

* ``Real`` -> ``Float64``, ``Integer`` -> ``Int32``, ``Boolean``, ``String`` (its start as a
  ``<Start value=...>`` element); units, descriptions, causality, variability, initial and start
  values are kept; an input-rate port's ``derivative`` names the value reference of its input;
* the independent variable ``time`` (FMI 3.0 requires one), after the slave's value references;
* ``UnitDefinitions``, ``LogCategories`` and ``DefaultExperiment`` are kept as they are (the same
  schema in both versions); ``CoSimulation`` keeps the capabilities, spelled the FMI 3.0 way
  (``canGetAndSetFMUState``, ``canSerializeFMUState``), with ``hasEventMode="false"``;
* ``ModelStructure``: one ``Output`` per output with its ``dependencies`` as value references, one
  ``InitialUnknown`` per output;
* the ``instantiationToken`` is derived from the FMU's content and the binary's sources (as the
  FMI 2.0 GUID is), and the binary refuses any other token.

pythonfmu3 is not used: its builder writes a model description from an ``Fmi3Slave`` class, which
would be a second adapter per model with its own numbers; translating the one description keeps a
single source of declarations. Its native binary is not used either (see fmus/README.md on what it
shares of pythonfmu 0.7's native defects).
"""

from __future__ import annotations

import hashlib
import tempfile
import uuid
import xml.etree.ElementTree as ET
from pathlib import Path

from orchestration.durable import write_bytes
from orchestration.errors import BuildError
from orchestration.fmi.build import (
    _deterministic_zip,
    attr,
    child,
    compile_binary,
    pythonfmu_build,
    read_raw_fmu,
    runtime_fingerprint,
)
from orchestration.fmi.compiled import guid_content

#: FMI 2.0 type element -> FMI 3.0 variable element
TYPE3 = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}

#: FMI 3.0 platform folder of this machine's binaries
PLATFORM3 = "x86_64-linux"

_CS_FLAGS = (
    "needsExecutionTool",
    "canHandleVariableCommunicationStepSize",
    "canBeInstantiatedOnlyOncePerProcess",
)


def _cosimulation(cs2: ET.Element) -> ET.Element:
    attrs = {"modelIdentifier": attr(cs2, "modelIdentifier")}
    for flag in _CS_FLAGS:
        value = cs2.get(flag)
        if value is not None:
            attrs[flag] = value
    attrs["canGetAndSetFMUState"] = cs2.get("canGetAndSetFMUstate", "false")
    attrs["canSerializeFMUState"] = cs2.get("canSerializeFMUstate", "false")
    attrs["hasEventMode"] = "false"
    return ET.Element("CoSimulation", attrs)


def _type_element(sv: ET.Element) -> ET.Element:
    kinds = [c for c in sv if c.tag in TYPE3 or c.tag == "Enumeration"]
    if len(kinds) != 1 or kinds[0].tag not in TYPE3:
        tag = kinds[0].tag if kinds else "(none)"
        raise BuildError(f"variable '{sv.get('name')}': type {tag} has no FMI 3.0 translation here")
    return kinds[0]


def _present(el: ET.Element, keys) -> dict[str, str]:
    return {k: v for k in keys if (v := el.get(k)) is not None}


def _variable(sv: ET.Element, vr_of_index: dict[int, str]) -> ET.Element:
    """One FMI 2.0 ScalarVariable as an FMI 3.0 variable element."""
    t2 = _type_element(sv)
    attrs = {"name": attr(sv, "name"), "valueReference": attr(sv, "valueReference")}
    attrs.update(_present(sv, ("description", "causality", "variability", "initial")))
    attrs.update(_present(t2, ("unit", "displayUnit", "min", "max", "nominal")))
    derivative = t2.get("derivative")
    if derivative is not None:
        attrs["derivative"] = vr_of_index[int(derivative)]
    start = t2.get("start")
    string = t2.tag == "String"
    if start is not None and not string:
        attrs["start"] = start
    var = ET.Element(TYPE3[t2.tag], attrs)
    if start is not None and string:
        ET.SubElement(var, "Start", value=start)
    return var


def _has_unit(root: ET.Element, unit: str) -> bool:
    defs = root.find("UnitDefinitions")
    return defs is not None and any(u.get("name") == unit for u in defs.findall("Unit"))


def _copy_sections(md2: ET.Element, root: ET.Element) -> None:
    """UnitDefinitions, LogCategories and DefaultExperiment: the same schema in FMI 3.0."""
    for tag in ("UnitDefinitions", "LogCategories", "DefaultExperiment"):
        el = md2.find(tag)
        if el is not None and (tag == "DefaultExperiment" or len(el)):
            root.append(el)
    types = md2.find("TypeDefinitions")
    if types is not None and len(types):
        raise BuildError("type definitions have no FMI 3.0 translation here")


def _time_variable(root: ET.Element, svs) -> ET.Element:
    """FMI 3.0 requires the independent variable; its value reference follows the slave's own."""
    time_vr = str(1 + max((int(attr(sv, "valueReference")) for sv in svs), default=-1))
    attrs = {
        "name": "time",
        "valueReference": time_vr,
        "causality": "independent",
        "variability": "continuous",
        "description": "simulation time",
    }
    if _has_unit(root, "s"):
        attrs["unit"] = "s"
    return ET.Element("Float64", attrs)


def _structure(md2: ET.Element, vr_of_index: dict[int, str]) -> ET.Element:
    """ModelStructure: Output with dependencies as value references, InitialUnknown per output."""
    structure = ET.Element("ModelStructure")
    outputs = md2.find("ModelStructure/Outputs")
    unknowns = [] if outputs is None else outputs.findall("Unknown")
    for u in unknowns:
        a = {"valueReference": vr_of_index[int(attr(u, "index"))]}
        deps = u.get("dependencies")
        if deps is not None:
            a["dependencies"] = " ".join(vr_of_index[int(i)] for i in deps.split())
        ET.SubElement(structure, "Output", a)
    for u in unknowns:
        ET.SubElement(
            structure, "InitialUnknown", valueReference=vr_of_index[int(attr(u, "index"))]
        )
    return structure


def fmi3_description(md2: ET.Element) -> ET.Element:
    """The FMI 3.0 model description of the FMI 2.0 description ``md2`` (see the module's text);
    its instantiationToken is left empty for :func:`write_fmu3`."""
    dropped = ("fmiVersion", "guid", "generationDateAndTime", "numberOfEventIndicators")
    attrs = {k: v for k, v in md2.attrib.items() if k not in dropped}
    root = ET.Element("fmiModelDescription", {"fmiVersion": "3.0", **attrs})
    root.set("instantiationToken", "")
    root.append(_cosimulation(child(md2, "CoSimulation")))
    _copy_sections(md2, root)
    svs = child(md2, "ModelVariables").findall("ScalarVariable")
    vr_of_index = {k: attr(sv, "valueReference") for k, sv in enumerate(svs, start=1)}
    variables = ET.SubElement(root, "ModelVariables")
    variables.append(_time_variable(root, svs))
    for sv in svs:
        variables.append(_variable(sv, vr_of_index))
    root.append(_structure(md2, vr_of_index))
    return root


def write_fmu3(dest: Path, entries: dict[str, bytes], md3: ET.Element) -> Path:
    """Write ``entries`` plus the FMI 3.0 model description ``md3`` and the compiled ``fmi3.c`` as
    ``dest``: the instantiation token derived from the content and the binary's sources, the
    archive in a fixed order with fixed dates, replaced atomically."""
    md3.set("instantiationToken", "")
    entries = {n: b for n, b in entries.items() if not n.startswith("binaries/")}
    h = hashlib.sha256(b"FMI 3.0\0")
    for arcname in sorted(entries):
        h.update(arcname.encode() + b"\0" + guid_content(arcname, entries[arcname]))
    ET.indent(md3)
    h.update(ET.tostring(md3, encoding="UTF-8"))
    h.update(runtime_fingerprint("fmi3.c").encode())
    token = "{" + str(uuid.UUID(bytes=h.digest()[:16])) + "}"
    md3.set("instantiationToken", token)
    identifier = attr(child(md3, "CoSimulation"), "modelIdentifier")
    with tempfile.TemporaryDirectory(prefix="robocosim_bin_") as tmp:
        lib = compile_binary(Path(tmp) / f"{identifier}.so", token, identifier, source="fmi3.c")
        entries[f"binaries/{PLATFORM3}/{identifier}.so"] = lib.read_bytes()
    entries["modelDescription.xml"] = ET.tostring(md3, encoding="UTF-8", xml_declaration=True)
    dest.parent.mkdir(parents=True, exist_ok=True)
    return write_bytes(dest, _deterministic_zip(entries))  # whole, or the old file kept


def build_script_fmu3(script: Path, packages=(), dest_dir: Path = Path(".")) -> Path:
    """Build the pythonfmu slave ``script`` as an FMI 3.0 co-simulation FMU
    ``dest_dir/<class name>.fmu`` (the FMI 2.0 build's declarations, translated); its path."""
    dest_dir = Path(dest_dir)
    with tempfile.TemporaryDirectory(prefix="robocosim_build_") as tmp:
        raw = pythonfmu_build(Path(script), packages, Path(tmp))
        entries = read_raw_fmu(raw)
        md = ET.fromstring(entries.pop("modelDescription.xml"))
        return write_fmu3(dest_dir / raw.name, entries, fmi3_description(md))
