"""Read an FMU: its model description, whether its archive is usable on this machine, and its
variables as a table (``robocosim inspect``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Protocol

from orchestration.errors import FmuFileError

#: FMU file name -> how to build a missing one (a function of its path): registered by the layers
#: that build FMUs (the paper's: :mod:`orchestration.paper.fmus`)
_BUILD_HINTS: dict[str, Callable[[Path], str]] = {}


def register_build_hint(file_name: str, hint: Callable[[Path], str]) -> None:
    """Have a missing FMU file of name ``file_name`` say how to build it: ``hint(path)`` is added
    to the one-line error."""
    _BUILD_HINTS[file_name] = hint


def _build_hint(p: Path) -> str:
    hint = _BUILD_HINTS.get(p.name)
    return "" if hint is None else hint(p)


def _model_description(path: str | Path):
    from fmpy import read_model_description

    p = Path(path)
    if not p.is_file():
        raise FmuFileError(f"FMU file '{p}' does not exist{_build_hint(p)}")
    check_members(p)  # before FMPy reads the model description whole
    try:
        return read_model_description(str(p))
    except Exception as exc:  # noqa: BLE001 - FMPy raises many kinds for a corrupt archive
        # one line: FMPy's validation lists one problem per line
        lines = [x.strip(" -") for x in str(exc).splitlines() if x.strip(" -")] or [repr(exc)]
        text = " ".join(lines[:1] + ["; ".join(lines[1:])] if len(lines) > 1 else lines)
        raise FmuFileError(f"'{p}' is not a readable FMU: {text}") from None


_ELF_MACHINES = {"x86_64": 62, "amd64": 62, "aarch64": 183, "arm64": 183, "i686": 3, "i386": 3}


_CHECKED: dict[tuple, None] = {}


_DRIVE_LETTERS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz")


def _unsafe_entry(name: str) -> bool:
    """An archive entry that would be written outside the folder it is extracted into: an
    absolute path, a drive (``C:``) or a ``..`` part."""
    n = name.replace("\\", "/")
    drive = len(n) > 1 and n[1] == ":" and n[0] in _DRIVE_LETTERS
    return n.startswith("/") or drive or ".." in n.split("/")


#: the largest uncompressed size an FMU archive member may declare, and all of them together:
#: an archive beyond either is refused before a member is read (a few MB of zip can declare GBs)
MEMBER_LIMIT = 1024**3
ARCHIVE_LIMIT = 2 * 1024**3


def check_members(path: str | Path, label: str | None = None) -> None:
    """Refuse (one-line :class:`FmuFileError` naming ``label``, default the path) an FMU archive
    that is not a readable zip, or whose member list is unsafe: see :func:`_check_members`."""
    import zipfile

    name = label or str(path)
    try:
        with zipfile.ZipFile(path) as z:
            _check_members(z, name)
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise FmuFileError(f"'{name}' is not a readable FMU: {exc}") from None


#: the archives whose member lists passed :func:`_check_members`, by the identity of the open file
#: (device, inode, size, modification and change time) and the limits: each is checked once
_MEMBERS_CHECKED: set[tuple[int, ...]] = set()


def _identity(z) -> tuple[int, ...] | None:
    """The identity of the file the open archive ``z`` reads and of the limits it is checked
    against (None: not a file of its own)."""
    import os

    try:
        st = os.fstat(z.fp.fileno())
    except (AttributeError, OSError, ValueError):
        return None
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns) + (
        MEMBER_LIMIT,
        ARCHIVE_LIMIT,
    )


def _check_members(z, name: str) -> None:
    """The member list of the open archive ``z`` of FMU ``name``, from its directory only:
    names (no absolute path, ``..``, ``:`` or ``\\``: FMI archives use ``/``) and declared sizes
    (:data:`MEMBER_LIMIT` each, :data:`ARCHIVE_LIMIT` in all). An archive that passed is not
    checked again while its file stays the same (:data:`_MEMBERS_CHECKED`)."""
    key = _identity(z)
    if key is not None and key in _MEMBERS_CHECKED:
        return
    _check_member_list(z, name)
    if key is not None:
        _MEMBERS_CHECKED.add(key)


def _check_member_list(z, name: str) -> None:
    """The checks of :func:`_check_members`."""
    total = 0
    for info in z.infolist():
        n = info.filename
        if _unsafe_entry(n):
            raise FmuFileError(
                f"'{name}' is not a usable FMU: archive entry '{n}' lies "
                f"outside the FMU (an absolute path or '..')"
            )
        if ":" in n or "\\" in n:
            raise FmuFileError(
                f"'{name}' is not a usable FMU: archive entry '{n}' has a "
                f"'{':' if ':' in n else chr(92)}' in its name (FMU archives separate with '/')"
            )
        if info.file_size > MEMBER_LIMIT:
            raise FmuFileError(
                f"'{name}' is not a usable FMU: archive entry '{n}' unpacks to "
                f"{_size(info.file_size)}, more than the {_size(MEMBER_LIMIT)} a member may"
            )
        total += info.file_size
    if total > ARCHIVE_LIMIT:
        raise FmuFileError(
            f"'{name}' is not a usable FMU: its {len(z.infolist())} entries unpack to "
            f"{_size(total)}, more than the {_size(ARCHIVE_LIMIT)} an FMU may"
        )


def _size(n: float) -> str:
    """Bytes in binary units: "3 GiB", "512 MiB"."""
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{n} B"
        n /= 1024
    return f"{n:.3g} GiB"


def _elf_problem(f, size: int) -> str | None:
    """Why the file ``f`` (open, binary, seekable; ``size`` bytes) is not a loadable ELF shared
    library for this machine (None if it looks whole): its header, word size, type, machine, and
    program and section tables within the file. Reads the header and the program table only."""
    import platform
    import struct

    data = f.read(64)
    if size < 64 or len(data) < 64 or data[:4] != b"\x7fELF":
        return "not an ELF shared library"
    if data[4] != 2 or data[5] != 1:
        return "not a 64-bit little-endian ELF library"
    kind, machine = struct.unpack_from("<HH", data, 16)
    if kind != 3:  # ET_DYN
        what = {1: "a relocatable object", 2: "an executable", 4: "a core file"}.get(kind)
        return f"not a shared library (ELF type {kind}{f': {what}' if what else ''})"
    want = _ELF_MACHINES.get(platform.machine().lower())
    if want is not None and machine != want:
        return f"built for another processor (ELF machine {machine})"
    return _elf_tables_problem(f, data, size)


def _elf_tables_problem(f, header: bytes, size: int) -> str | None:
    """Why the program and section tables of the 64-bit ELF file ``f`` of ``size`` bytes
    (``header``: its first 64), and the segments they describe, do not lie within the file (None
    if they do)."""
    import struct

    phoff, shoff = struct.unpack_from("<QQ", header, 0x20)
    phentsize, phnum, shentsize, shnum = struct.unpack_from("<HHHH", header, 0x36)
    if phoff + phnum * phentsize > size or shoff + shnum * shentsize > size:
        return "truncated (its headers point past the end of the file)"
    if phnum and phentsize < 40:
        return "damaged (its program header entries are too short)"
    f.seek(phoff)
    table = f.read(phnum * phentsize)
    if len(table) < phnum * phentsize:
        return "truncated (its headers point past the end of the file)"
    for k in range(phnum):
        base = k * phentsize
        off = struct.unpack_from("<Q", table, base + 8)[0]
        filesz = struct.unpack_from("<Q", table, base + 32)[0]
        if off + filesz > size:
            return "truncated (a segment extends past the end of the file)"
    return None


def _platform_folder(fmi_version: str) -> str:
    """The folder under binaries/ of this platform's binary: FMI 3.0 names it otherwise."""
    from fmpy import platform, platform_tuple

    return platform_tuple if fmi_version.startswith("3") else platform


def check_fmu_archive(
    path: str | Path, model_identifier: str, label: str | None = None, fmi_version: str = "2.0"
) -> None:
    """Check what FMPy would trip over only when the FMU is opened, with a one-line
    :class:`FmuFileError` naming ``label`` (default: the path): an archive entry with an absolute
    path or ``..`` (it would be written outside the extraction folder), no co-simulation binary for
    this platform, or a binary that is damaged (on Linux: not a whole ELF library for this
    processor)."""
    import zipfile

    p = Path(path)
    name = label or str(p)
    try:
        st = p.stat()
        key = (str(p.resolve()), st.st_mtime_ns, st.st_size, model_identifier)
    except OSError:
        raise FmuFileError(f"FMU file '{name}' does not exist{_build_hint(p)}") from None
    if key in _CHECKED:
        return
    try:
        with zipfile.ZipFile(p) as z:
            _check_archive(z, name, model_identifier, fmi_version)
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise FmuFileError(f"'{name}' is not a readable FMU: {exc}") from None
    _CHECKED[key] = None


def _check_archive(z, name: str, model_identifier: str, fmi_version: str = "2.0") -> None:
    """The checks of :func:`check_fmu_archive` on the open archive ``z`` of FMU ``name``."""
    import sys

    from fmpy import sharedLibraryExtension

    _check_members(z, name)
    names = z.namelist()
    binary = f"binaries/{_platform_folder(fmi_version)}/{model_identifier}{sharedLibraryExtension}"
    if binary not in names:
        have = sorted(
            {n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2}
        )
        raise FmuFileError(
            f"'{name}' has no binary for this platform: '{binary}' is "
            f"missing (binaries for: {', '.join(have) or 'none'})"
        )
    if sys.platform.startswith("linux"):
        with z.open(binary) as f:  # read in part: the header and the program table
            why = _elf_problem(f, z.getinfo(binary).file_size)
        if why:
            raise FmuFileError(f"'{name}': its binary '{binary}' is damaged: {why}")


def _unit_of(v) -> str | None:
    """The unit a model variable declares, itself or through its declared type (None: none)."""
    return v.unit or (getattr(v.declaredType, "unit", None) if v.declaredType else None)


def declared_units(path: str | Path) -> dict[str, str]:
    """variable name -> the unit it declares, for each variable of the FMU that declares one."""
    return {v.name: u for v in _model_description(path).modelVariables if (u := _unit_of(v))}


def variable_rows(path: str | Path) -> list[tuple[str, str, str, str, str]]:
    """(name, causality, unit, start, description) of every variable, in model-description order."""
    md = _model_description(path)
    return [
        (
            v.name,
            v.causality or "local",
            _unit_of(v) or "1",
            "" if v.start is None else str(v.start),
            (v.description or "").rsplit(" [", 1)[0],
        )
        for v in md.modelVariables
    ]


def format_variables(path: str | Path) -> str:
    """Plain-text table for ``robocosim inspect``."""
    md = _model_description(path)
    types = [
        v.type + (f" {v.declaredType.name}" if v.type == "Enumeration" and v.declaredType else "")
        for v in md.modelVariables
    ]
    rows = [r[:3] + (t,) + r[3:] for r, t in zip(variable_rows(path), types)]
    head = (
        f"{md.modelName}  (FMI {md.fmiVersion} co-simulation, GUID {md.guid}, "
        f"{len(rows)} variables; {_default_experiment(md.defaultExperiment)})"
    )
    cols = ("name", "causality", "unit", "type", "start")
    widths = [max(len(r[i]) for r in rows + [cols]) for i in range(len(cols))]
    lines = [head, "  ".join(h.ljust(w) for h, w in zip(cols, widths)) + "  description"]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r[:5], widths)) + "  " + r[5] for r in rows]
    return "\n".join(lines)


def _default_experiment(de) -> str:
    """ "default experiment 0 .. 10 s, step 0.1 s", leaving out what the FMU does not declare."""
    if de is None or (de.startTime, de.stopTime, de.stepSize) == (None, None, None):
        return "no default experiment"
    text = (
        f"default experiment {de.startTime or 0} .. {de.stopTime} s"
        if de.stopTime is not None
        else f"default experiment from {de.startTime or 0} s (no stop time)"
    )
    return text + (f", step {de.stepSize} s" if de.stepSize is not None else ", no step size")


@dataclass
class VariableInfo:
    """One variable of an FMU, as the master uses it."""

    name: str
    value_reference: int
    type: str
    causality: str
    variability: str
    start: Any
    derivative_of: str | None = None  # an input-rate port: the input it is the derivative of
    declared_type: str | None = None  # an Enumeration's type name
    items: dict[int, str] | None = None  # an Enumeration's items: value -> name
    fmi_type: str | None = None  # the FMI 3.0 type (Float64, Int32, ...); None in FMI 2.0
    unit: str | None = None  # the unit it declares, itself or through its type (None: none)


class Instance(Protocol):
    """What this layer needs of an instance of a system (``orchestration.system.model.Instance``,
    from the layer above, is one): its name, its FMU, its parameter values and its rate factor."""

    name: str
    fmu: Any
    parameters: dict[str, Any]
    rate: int


@dataclass
class InstanceInfo:
    """What the master needs of an instance and its FMU's model description."""

    instance: Instance
    model_name: str
    guid: str
    variables: dict[str, VariableInfo]
    feedthrough: bool  # some output depends directly on some input
    default_stop_time: float | None
    can_get_set_state: bool
    can_variable_step: bool
    #: output -> the inputs it depends on directly (None: every input, as an FMU that declares
    #: no dependencies)
    dependencies: dict[str, list[str] | None] = field(default_factory=dict)
    model_identifier: str | None = None  # the co-simulation binary's name (None: read it again)
    fmi_version: str = "2.0"

    def outputs(self) -> list[str]:
        return [n for n, v in self.variables.items() if v.causality == "output"]

    def inputs(self) -> list[str]:
        return [n for n, v in self.variables.items() if v.causality == "input"]


#: the FMI 2.0 type family of each FMI 3.0 type: the master, recorder and system files work with
#: these (the FMI 3.0 instance calls by ``fmi_type``)
TYPE_FAMILY = {
    "Float64": "Real",
    "Float32": "Real",
    **{t: "Integer" for t in ("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64")},
    "UInt64": "Integer",
    "Boolean": "Boolean",
    "String": "String",
    "Enumeration": "Enumeration",
}


def _variable_info(v, fmi3: bool = False) -> VariableInfo:
    """One of FMPy's model variables as a VariableInfo (``fmi3``: of an FMI 3.0 FMU, whose
    ``type`` is the FMI 2.0 family of its type and ``fmi_type`` the type itself)."""
    declared, items = None, None
    if v.type == "Enumeration" and v.declaredType is not None:
        declared = v.declaredType.name
        items = {int(i.value): i.name for i in v.declaredType.items}
    family = TYPE_FAMILY.get(v.type) if fmi3 else v.type
    if family is None:
        raise FmuFileError(f"variable '{v.name}' has the FMI 3.0 type {v.type}, not supported")
    return VariableInfo(
        v.name,
        v.valueReference,
        family,
        v.causality,
        v.variability,
        v.start,
        v.derivative.name if v.derivative is not None else None,
        declared,
        items,
        v.type if fmi3 else None,
        _unit_of(v),
    )


def instance_info(instance: Instance, md) -> InstanceInfo:
    """What the master needs of ``instance``, from its FMU's model description ``md`` (FMPy's)."""
    deps = {
        o.variable.name: None
        if o.dependencies is None
        else [d.name for d in o.dependencies if d.causality == "input"]
        for o in md.outputs
    }
    feed = any(o.dependencies is None or len(o.dependencies) > 0 for o in md.outputs)
    fmi3 = md.fmiVersion.startswith("3")
    de = md.defaultExperiment
    stop = float(de.stopTime) if de is not None and de.stopTime is not None else None
    cs = md.coSimulation
    return InstanceInfo(
        instance,
        md.modelName,
        md.guid,
        {v.name: _variable_info(v, fmi3) for v in md.modelVariables},
        feed,
        stop,
        bool(cs.canGetAndSetFMUstate),
        bool(cs.canHandleVariableCommunicationStepSize),
        deps,
        cs.modelIdentifier,
        md.fmiVersion,
    )
