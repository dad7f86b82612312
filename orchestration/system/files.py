"""System files: TOML or JSON descriptions of instances and connections (format in
:mod:`orchestration.system.model`)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any, Callable, Mapping

from orchestration.system.model import (
    Connection,
    InputError,
    Instance,
    System,
    _check_stop_time,
)


def read_toml_or_json(
    path: str | Path, what: str = "system file", error: "Callable[[str], Exception]" = InputError
) -> Any:
    """The content of a TOML (``.toml``) or JSON (``.json``) file; a missing, unknown or malformed
    file raises ``error`` with a one-line message that names ``what`` and the file."""
    p = Path(path)
    if not p.is_file():
        raise error(f"{what} '{p}' does not exist")
    suffix = p.suffix.lower()
    if suffix not in (".json", ".toml"):
        raise error(f"{what} '{p}': unknown format (use .toml or .json)")
    try:
        return json.loads(p.read_text()) if suffix == ".json" else tomllib.loads(p.read_text())
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise error(f"{what} '{p}' is malformed: {str(exc).splitlines()[0]}") from None


def load_system(path: str | Path) -> System:
    """Read a system from a TOML (``.toml``) or JSON (``.json``) file."""
    p = Path(path)
    return system_from_dict(read_toml_or_json(p), p.parent, str(p))


def load_system_file(path: str | Path) -> System:
    """Read a system from any system file: SSP (``.ssp``), else TOML or JSON (:func:`load_system`)."""
    if Path(path).suffix.lower() == ".ssp":
        from orchestration.system.ssp import load_ssp

        return load_ssp(path)
    return load_system(path)


def system_from_dict(data: Mapping, base: Path, origin: str = "system") -> System:
    if not isinstance(data, Mapping):
        raise InputError(f"{origin}: the top level must be a table/object")
    unknown = set(data) - {"instances", "connections", "stop_time", "error_signals"}
    if unknown:
        raise InputError(f"{origin}: unknown key '{sorted(unknown)[0]}'")
    if not isinstance(data.get("instances", []), list) or not isinstance(
        data.get("connections", []), list
    ):
        raise InputError(f"{origin}: 'instances' and 'connections' must be arrays of tables")
    instances = []
    for k, d in enumerate(data.get("instances", [])):
        if not isinstance(d, Mapping) or "name" not in d or "fmu" not in d:
            raise InputError(f"{origin}: instance #{k + 1} needs 'name' and 'fmu'")
        bad = set(d) - {"name", "fmu", "rate", "parameters"}
        if bad:
            raise InputError(f"{origin}: instance '{d['name']}': unknown key '{sorted(bad)[0]}'")
        if not isinstance(d["fmu"], str) or not d["fmu"].strip():
            raise InputError(
                f"{origin}: instance '{d['name']}': fmu = {d['fmu']!r} must be the "
                f"path of an FMU file (a string)"
            )
        if not isinstance(d.get("parameters", {}), Mapping):
            raise InputError(f"{origin}: instance '{d['name']}': 'parameters' must be a table")
        fmu = Path(d["fmu"])
        if not fmu.is_absolute():
            fmu = base / fmu
        instances.append(
            Instance(str(d["name"]), fmu, dict(d.get("parameters", {})), d.get("rate", 1))
        )
    conns = []
    for k, c in enumerate(data.get("connections", [])):
        if not isinstance(c, Mapping) or "from" not in c or "to" not in c:
            raise InputError(f"{origin}: connection #{k + 1} needs 'from' and 'to'")
        bad = set(c) - {"from", "to", "extrapolation"}
        if bad:
            raise InputError(f"{origin}: connection #{k + 1}: unknown key '{sorted(bad)[0]}'")
        conns.append(Connection(str(c["from"]), str(c["to"]), c.get("extrapolation")))
    stop = data.get("stop_time")
    signals = data.get("error_signals", [])
    if not isinstance(signals, list) or not all(isinstance(x, str) for x in signals):
        raise InputError(
            f"{origin}: 'error_signals' must be a list of 'instance.variable' patterns"
        )
    if stop is not None:
        stop = _check_stop_time(stop, f"{origin}: stop_time")
    return System(instances, conns, stop, list(signals))
