"""System files: TOML or JSON descriptions of instances and connections (format in
:mod:`orchestration.system.model`)."""

from __future__ import annotations

import json
import tomllib
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, ClassVar, Mapping

from orchestration.system.model import (
    Connection,
    InputError,
    Instance,
    System,
    _check_stop_time,
    check_instance_names,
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


# ------------------------------------------------------------------ the schema
# Each entry of a system file is a dataclass: its fields are the keys (``key`` in a field's
# metadata when the key is no Python name), fields without a default are required, and a field's
# ``check(value, prefix)`` returns the value or raises the one-line error. :func:`_entry` is the one
# validator of all of them.


def _check(test: Callable[[Any], Any], message: str) -> Callable[[Any, str], Any]:
    """A field check: ``value`` if ``test(value)``, else an InputError ``prefix + message``."""

    def check(value: Any, prefix: str) -> Any:
        if not test(value):
            raise InputError(prefix + message.format(value=value))
        return value

    return check


def _rule(check: Callable[[Any, str], Any] | None, key: str | None = None) -> dict:
    return {"check": check, "key": key}


_ARRAY = _check(
    lambda v: isinstance(v, list), "'instances' and 'connections' must be arrays of tables"
)


@dataclass(frozen=True)
class _InstanceEntry:
    """``[[instances]]``: an FMU instance."""

    SHAPE: ClassVar[str] = "instance #{k} needs 'name' and 'fmu'"

    name: Any
    fmu: str = field(
        metadata=_rule(
            _check(
                lambda v: isinstance(v, str) and bool(v.strip()),
                "fmu = {value!r} must be the path of an FMU file (a string)",
            )
        )
    )
    rate: Any = 1
    parameters: Mapping = field(
        default_factory=dict,
        metadata=_rule(_check(lambda v: isinstance(v, Mapping), "'parameters' must be a table")),
    )

    @staticmethod
    def label(data: Mapping, k: int) -> str:
        return f"instance '{data['name']}': "


@dataclass(frozen=True)
class _ConnectionEntry:
    """``[[connections]]``: an output feeding an input."""

    SHAPE: ClassVar[str] = "connection #{k} needs 'from' and 'to'"

    source: Any = field(metadata=_rule(None, "from"))
    target: Any = field(metadata=_rule(None, "to"))
    extrapolation: Any = None

    @staticmethod
    def label(data: Mapping, k: int) -> str:
        return f"connection #{k}: "


@dataclass(frozen=True)
class _SystemEntry:
    """The top level of a system file."""

    SHAPE: ClassVar[str] = "the top level must be a table/object"

    instances: list = field(default_factory=list, metadata=_rule(_ARRAY))
    connections: list = field(default_factory=list, metadata=_rule(_ARRAY))
    stop_time: Any = field(
        default=None,
        metadata=_rule(
            lambda v, prefix: None if v is None else _check_stop_time(v, prefix + "stop_time")
        ),
    )
    start_time: Any = field(
        default=None,
        metadata=_rule(
            lambda v, prefix: None if v is None else _check_stop_time(v, prefix + "start_time")
        ),
    )
    error_signals: list = field(
        default_factory=list,
        metadata=_rule(
            _check(
                lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v),
                "'error_signals' must be a list of 'instance.variable' patterns",
            )
        ),
    )

    @staticmethod
    def label(data: Mapping, k: int) -> str:
        return ""


def _entry(schema: Any, data: Any, origin: str, k: int = 0):
    """``data`` checked against ``schema`` (a dataclass above) and made one of it: a table with
    every required key, no unknown one, and every value passing its field's check."""
    keys = {(f.metadata.get("key") or f.name): f for f in fields(schema)}
    required = [
        key for key, f in keys.items() if f.default is MISSING and f.default_factory is MISSING
    ]
    if not isinstance(data, Mapping) or any(key not in data for key in required):
        raise InputError(f"{origin}: {schema.SHAPE.format(k=k)}")
    prefix = f"{origin}: {schema.label(data, k)}"
    unknown = set(data) - set(keys)
    if unknown:
        raise InputError(f"{prefix}unknown key '{sorted(unknown)[0]}'")
    values = {}
    for key, f in keys.items():
        if key in data:
            check = f.metadata.get("check")
            values[f.name] = data[key] if check is None else check(data[key], prefix)
    return schema(**values)


def system_from_dict(data: Mapping, base: Path, origin: str = "system") -> System:
    """A system from the content of a system file (paths relative to ``base``); errors are one
    line naming ``origin`` and the offending entry."""
    top = _entry(_SystemEntry, data, origin)
    instances = []
    for k, d in enumerate(top.instances, start=1):
        e = _entry(_InstanceEntry, d, origin, k)
        fmu = Path(e.fmu)
        instances.append(
            Instance(e.name, fmu if fmu.is_absolute() else base / fmu, dict(e.parameters), e.rate)
        )
    check_instance_names([i.name for i in instances], f"{origin}: ")
    conns = []
    for k, c in enumerate(top.connections, start=1):
        e = _entry(_ConnectionEntry, c, origin, k)
        conns.append(Connection(str(e.source), str(e.target), e.extrapolation))
    return System(instances, conns, top.stop_time, list(top.error_signals), top.start_time)
