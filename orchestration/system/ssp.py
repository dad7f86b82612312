"""SSP 1.0 exchange: write a system as an ``.ssp`` archive and read one back.

The archive holds ``SystemStructure.ssd`` (one ``ssd:System`` with a ``ssd:Component`` per
instance, its connectors, its parameter values inline as an ``ssv:ParameterSet`` binding, and the
connections) and the FMUs under ``resources/``. Reading uses FMPy's SSD reader (which validates the
file against the SSP schema) and builds a :class:`~orchestration.system.model.System`.

Every FMI 2.0 type maps to its SSP type: connectors ``ssc:Real``, ``ssc:Integer``,
``ssc:Boolean``, ``ssc:String`` and ``ssc:Enumeration`` (its items defined once in the SSD's
``ssd:Enumerations``), parameter values likewise (an Enumeration's value is its item name, mapped
back to the FMU's number on reading).

SSP 1.0 has no rate factors: a multirate system cannot be exported (a clear error).
"""

from __future__ import annotations

import atexit
import math
import re
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path, PurePosixPath

from orchestration.durable import check_free_space, replaced
from orchestration.errors import InputError
from orchestration.fmi.types import python_value, ssp_text
from orchestration.system.model import Connection, Instance, System, check_instance_names

__all__ = ["export_ssp", "load_ssp"]

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def export_ssp(system: System, path: str | Path, name: str = "system") -> Path:
    """Write ``system`` (validated first) as an SSP 1.0 archive at ``path``."""
    resolved = system.resolve()
    for inst in system.instances:
        if inst.rate != 1:
            raise InputError(
                f"instance '{inst.name}' has rate factor {inst.rate}: SSP 1.0 has no "
                f"rate factors, export a single-rate system"
            )
    root = ET.Element(_q("ssd", "SystemStructureDescription"), {"version": "1.0", "name": name})
    sysel = ET.SubElement(root, _q("ssd", "System"), {"name": name})
    elements = ET.SubElement(sysel, _q("ssd", "Elements"))
    sources = {}
    enums: dict[str, dict[int, str]] = {}  # enumeration type -> items, for ssd:Enumerations
    for inst in system.instances:
        src = f"resources/{inst.name}_{Path(inst.fmu).name}"
        sources[src] = Path(inst.fmu)
        _component(elements, src, resolved, inst, enums)
    connections = ET.SubElement(sysel, _q("ssd", "Connections"))
    for si, sv, ti, tv in resolved.connections:
        ET.SubElement(
            connections,
            _q("ssd", "Connection"),
            {"startElement": si, "startConnector": sv, "endElement": ti, "endConnector": tv},
        )
    _enumerations(root, enums)
    _default_experiment(root, system, resolved)
    ET.indent(root)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    need = sum(Path(src).stat().st_size for src in sources.values())
    check_free_space(out, need, f"the archive ({len(sources)} FMUs)")
    with replaced(out) as f:  # whole, or the old file kept (a full disk, a signal)
        with zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as z:
            xml = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
            z.writestr("SystemStructure.ssd", xml)
            for arc, fmu in sorted(sources.items()):
                z.write(fmu, arcname=arc)
    return out


def _component(elements, src: str, resolved, inst: Instance, enums) -> None:
    """``inst`` as an ``ssd:Component``: its connectors and its parameter values."""
    info = resolved.infos[inst.name]
    comp = ET.SubElement(
        elements,
        _q("ssd", "Component"),
        {"name": inst.name, "source": src, "type": "application/x-fmu-sharedlibrary"},
    )
    conns = ET.SubElement(comp, _q("ssd", "Connectors"))
    connected = {tv for _, _, ti, tv in resolved.connections if ti == inst.name}
    for vname, v in info.variables.items():
        if v.causality not in ("input", "output"):
            continue
        if v.causality == "input" and vname not in connected and vname not in inst.parameters:
            continue  # e.g. input-rate ports left at their start values (FMPy's SSP
            # simulator wires unconnected input connectors to the last connection it read)
        c = ET.SubElement(conns, _q("ssd", "Connector"), {"name": vname, "kind": v.causality})
        if v.type == "Enumeration":
            ET.SubElement(c, _q("ssc", "Enumeration"), {"name": _enum_name(v, enums)})
        else:
            ET.SubElement(c, _q("ssc", v.type))
    if inst.parameters:
        _parameter_set(comp, inst, info, enums)


def _parameter_set(comp, inst: Instance, info, enums) -> None:
    """The parameter values of ``inst``, inline as an ``ssv:ParameterSet`` binding."""
    pb = ET.SubElement(
        ET.SubElement(comp, _q("ssd", "ParameterBindings")), _q("ssd", "ParameterBinding")
    )
    ps = ET.SubElement(
        ET.SubElement(pb, _q("ssd", "ParameterValues")),
        _q("ssv", "ParameterSet"),
        {"version": "1.0", "name": inst.name},
    )
    params = ET.SubElement(ps, _q("ssv", "Parameters"))
    for pname, value in inst.parameters.items():
        var = info.variables[pname]
        p = ET.SubElement(params, _q("ssv", "Parameter"), {"name": pname})
        if var.type == "Enumeration" and var.items:
            item = var.items[python_value(var.type, value)]
            attrs = {"value": item, "name": _enum_name(var, enums)}
            ET.SubElement(p, _q("ssv", "Enumeration"), attrs)
        else:
            typ = "Integer" if var.type == "Enumeration" else var.type
            ET.SubElement(p, _q("ssv", typ), {"value": ssp_text(typ, value)})


def _enumerations(root, enums: dict[str, dict[int, str]]) -> None:
    """``ssd:Enumerations``: the items of every enumeration type a connector or value uses."""
    if not enums:
        return
    defs = ET.SubElement(root, _q("ssd", "Enumerations"))
    for ename, items in enums.items():
        e = ET.SubElement(defs, _q("ssc", "Enumeration"), {"name": ename})
        for value, iname in sorted(items.items()):
            ET.SubElement(e, _q("ssc", "Item"), {"name": iname, "value": str(value)})


def _default_experiment(root, system: System, resolved) -> None:
    """``ssd:DefaultExperiment``: from the system's start time (default 0) to its stop time (or
    the FMUs' common one)."""
    stop = system.stop_time
    if stop is None:
        try:
            stop = resolved.stop_time()
        except InputError:
            stop = None
    exp = {"startTime": repr(resolved.start_time())}
    if stop is not None:
        exp["stopTime"] = repr(float(stop))
    ET.SubElement(root, _q("ssd", "DefaultExperiment"), exp)


def _enum_name(var, enums: dict[str, dict[int, str]]) -> str:
    """The SSD name of ``var``'s enumeration type (registered in ``enums``); types of the same name
    and other items get distinct names."""
    items = var.items or {}
    base = var.declared_type or var.name
    name, k = base, 1
    while name in enums and enums[name] != items:
        k += 1
        name = f"{base}_{k}"
    enums[name] = items
    return name


def _enum_value(fmu: Path, component: str, pname: str, item: str) -> int:
    """The number of enumeration item ``item`` of variable ``pname`` in ``fmu``."""
    from fmpy import read_model_description

    for v in read_model_description(str(fmu)).modelVariables:
        if v.name == pname and v.type == "Enumeration" and v.declaredType is not None:
            for it in v.declaredType.items:
                if it.name == item:
                    return int(it.value)
            names = ", ".join(it.name for it in v.declaredType.items)
            raise InputError(
                f"SSP parameter '{component}.{pname}': '{item}' is not an item of "
                f"{v.declaredType.name} ({names})"
            )
    raise InputError(
        f"SSP parameter '{component}.{pname}' is an Enumeration but the FMU has no "
        f"enumeration variable of that name"
    )


def _outside_archive(src: str, parts: tuple[str, ...]) -> bool:
    """A component source that is no relative path inside the archive: empty, a URI, absolute
    (POSIX, Windows or ``file:``) or climbing out with ``..``."""
    absolute = src.startswith(("/", "\\", "file:")) or re.match(r"^[A-Za-z]:", src)
    return not src or "://" in src or bool(absolute) or ".." in parts


def _check_source(ssp: Path, el, names: set[str], tmp: Path) -> None:
    """A component's ``source`` must be a file inside the archive (a relative path that stays
    inside it) holding a usable FMU; errors name the entry in the archive, not the temporary copy."""
    from orchestration.errors import FmuFileError
    from orchestration.fmi.inspect import _model_description, check_fmu_archive

    src = str(el.source or "")
    where = f"SSP file '{ssp}': component '{el.name}'"
    parts = PurePosixPath(src.replace("\\", "/")).parts
    if _outside_archive(src, parts):
        raise InputError(
            f"{where}: source '{src}' lies outside the archive (it must be a "
            f"relative path to a file inside it, e.g. resources/x.fmu)"
        )
    entry = "/".join(p for p in parts if p != ".")
    if entry not in names:
        raise InputError(f"{where}: source '{src}' is not in the archive")
    label = f"{ssp}:{entry}"
    try:
        md = _model_description(tmp / entry)
        if md.coSimulation is not None:
            check_fmu_archive(tmp / entry, md.coSimulation.modelIdentifier, label, md.fmiVersion)
    except FmuFileError as exc:
        raise InputError(f"{where}: {str(exc).replace(str(tmp / entry), label)}") from None


def load_ssp(path: str | Path) -> System:
    """Read an SSP archive into a :class:`System` (its FMUs unpacked to a temporary folder that is
    removed at exit)."""
    from fmpy.ssp.ssd import Component

    p = Path(path)
    ssd = _read_ssd(p)
    tmp = Path(tempfile.mkdtemp(prefix="robocosim_ssp_"))
    atexit.register(shutil.rmtree, tmp, True)
    with zipfile.ZipFile(p) as z:
        names = set(z.namelist())
        z.extractall(tmp)
        # FMPy's reader leaves out the default experiment: its stop time is the system's
        de = ET.fromstring(z.read("SystemStructure.ssd")).find("ssd:DefaultExperiment", NS)
    check_instance_names([el.name for el in ssd.system.elements], f"SSP file '{p}': ")
    instances = []
    for el in ssd.system.elements:
        if not isinstance(el, Component):
            raise InputError(
                f"SSP file '{p}': element '{el.name}' is not a component (nested "
                f"systems are not supported)"
            )
        _check_source(p, el, names, tmp)
        instances.append(Instance(el.name, tmp / el.source, _parameters(el, tmp / el.source)))
    conns = [
        Connection(f"{c.startElement}.{c.startConnector}", f"{c.endElement}.{c.endConnector}")
        for c in ssd.system.connections
    ]
    start_time, stop_time = (_experiment_time(p, de, key) for key in ("startTime", "stopTime"))
    return System(instances, conns, stop_time, start_time=start_time)


def _experiment_time(p: Path, de, key: str) -> float | None:
    """The default experiment's ``key`` (startTime or stopTime), s; None if not given."""
    text = de.get(key) if de is not None else None
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise InputError(f"SSP file '{p}': {key} {text!r} is not a finite number of seconds")
    return value


def _read_ssd(p: Path):
    """FMPy's reading of the archive's SSD, validated against the SSP schema."""
    from fmpy.ssp.ssd import read_ssd

    if not p.is_file():
        raise InputError(f"SSP file '{p}' does not exist")
    try:
        return read_ssd(str(p), validate=True)
    except Exception as exc:  # noqa: BLE001 - FMPy raises several kinds for a malformed archive
        text = str(exc).strip().splitlines()
        raise InputError(
            f"SSP file '{p}' is malformed: {text[0] if text else type(exc).__name__}"
        ) from None


def _parameters(el, fmu: Path) -> dict:
    """The start values of component ``el`` from its parameter bindings (an Enumeration's item
    name as the FMU's number)."""
    params = {}
    for binding in el.parameterBindings:
        for pset in binding.parameterValues:
            for par in pset.parameters:
                params[par.name] = (
                    _enum_value(fmu, el.name, par.name, par.value)
                    if par.type == "Enumeration"
                    else python_value(par.type, par.value)
                )
    return params
