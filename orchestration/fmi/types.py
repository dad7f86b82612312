"""Values by FMI 2.0 type, in one place: which values a variable accepts, the Python value a start
value becomes, its text in an SSP file, and the C types and conversions of the raw FMI calls (of
FMI 2.0, and of FMI 3.0, whose calls are Float64, Int32, ... by the variable's ``fmi_type``).

Every type is one of Real, Integer, Enumeration (read and set as an Integer: its item's number),
Boolean and String. A start value may come as text (the command line's ``--set``, an SSP file), a
number or a bool; :func:`check_value` says whether it fits, :func:`python_value` makes it what the
FMU is given.
"""

from __future__ import annotations

import ctypes
import math
from typing import Any, Callable

from orchestration.errors import InputError

#: the FMI 2.0 call family of each variable type (an Enumeration is read and set as an Integer)
CALL = {
    "Real": "Real",
    "Integer": "Integer",
    "Enumeration": "Integer",
    "Boolean": "Boolean",
    "String": "String",
}

#: the call families, in the order the raw calls are made
CALLS = ("Real", "Integer", "Boolean", "String")

#: the C type of each call family's values
CTYPE: dict[str, type[ctypes._SimpleCData[Any]]] = {
    "Real": ctypes.c_double,
    "Integer": ctypes.c_int,
    "Boolean": ctypes.c_int,
    "String": ctypes.c_char_p,
}

#: C values (a ctypes array) to Python values, per call family
FROM_C: dict[str, Callable[[Any], list]] = {
    "Real": lambda a: a[:],
    "Integer": lambda a: a[:],
    "Boolean": lambda a: [v != 0 for v in a],
    "String": lambda a: ["" if v is None else v.decode("utf-8", "replace") for v in a],
}

#: a Python value to its C value, per call family (fmi2True is 1, fmi2False 0)
TO_C: dict[str, Callable[[Any], Any]] = {
    "Real": float,
    "Integer": int,
    "Boolean": lambda v: 1 if v else 0,
    "String": lambda v: str(v).encode("utf-8"),
}


def call3(fmi_type: str) -> str:
    """The FMI 3.0 get/set family of a variable type (an Enumeration is an Int64)."""
    return "Int64" if fmi_type == "Enumeration" else fmi_type


#: the C type of each FMI 3.0 call family's values
CTYPE3: dict[str, type[ctypes._SimpleCData[Any]]] = {
    "Float64": ctypes.c_double,
    "Float32": ctypes.c_float,
    "Int8": ctypes.c_int8,
    "UInt8": ctypes.c_uint8,
    "Int16": ctypes.c_int16,
    "UInt16": ctypes.c_uint16,
    "Int32": ctypes.c_int32,
    "UInt32": ctypes.c_uint32,
    "Int64": ctypes.c_int64,
    "UInt64": ctypes.c_uint64,
    "Boolean": ctypes.c_bool,
    "String": ctypes.c_char_p,
}


def _from_c3(call: str) -> Callable[[Any], list]:
    if call == "Boolean":
        return lambda a: [bool(v) for v in a]
    return FROM_C["String"] if call == "String" else FROM_C["Real"]


def _to_c3(call: str) -> Callable[[Any], Any]:
    if call in ("Float64", "Float32"):
        return float
    if call in ("Boolean", "String"):
        return bool if call == "Boolean" else TO_C["String"]
    return int


#: C values to Python values and back, per FMI 3.0 call family
FROM_C3: dict[str, Callable[[Any], list]] = {c: _from_c3(c) for c in CTYPE3}
TO_C3: dict[str, Callable[[Any], Any]] = {c: _to_c3(c) for c in CTYPE3}


_TRUE, _BOOLEAN = ("true", "1"), ("true", "false", "1", "0")


def _integer(value: Any) -> int:
    return int(float(value))


#: a value (a start value, a value read back from text: ``3``, ``"3"``, ``"true"``) as the Python
#: value of its type: float for Real, int for Integer and Enumeration, bool for Boolean
#: (``true``/``1``, any case), str for String
PYTHON: dict[str, Callable[[Any], Any]] = {
    "Real": float,
    "Integer": _integer,
    "Enumeration": _integer,
    "Boolean": lambda v: str(v).lower() in _TRUE,
    "String": str,
}


def python_value(typ: str | None, value: Any) -> Any:
    """A value (already checked, see :func:`check_value`) as the FMU is given it (see
    :data:`PYTHON`); a value of an unknown type (None) stays as it is."""
    convert = None if typ is None else PYTHON.get(typ)
    return value if convert is None else convert(value)


def ssp_text(typ: str, value: Any) -> str:
    """A start value's text in an SSP parameter set (``ssv:Real`` and the others)."""
    v = python_value(typ, value)
    if typ == "Real":
        return repr(v)
    if typ == "Boolean":
        return "true" if v else "false"
    return str(v)


def check_value(ref: str, var, value: Any) -> None:
    """Raise an :class:`InputError` naming ``ref`` if ``value`` does not fit ``var`` (a
    :class:`~orchestration.fmi.inspect.VariableInfo`): a finite number for a Real, a 32-bit integer
    for an Integer, an item's number for an Enumeration, true/false/1/0 for a Boolean."""
    if var.type == "Real":
        _check_real(ref, value)
    elif var.type in ("Integer", "Enumeration"):
        _check_integer(ref, var, value)
    elif var.type == "Boolean" and str(value).lower() not in _BOOLEAN:
        raise InputError(f"value {value!r} of '{ref}' is not a Boolean")


def _check_real(ref: str, value: Any) -> None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"value {value!r} of '{ref}' is not a number") from None
    if not math.isfinite(v):
        raise InputError(f"value {value!r} of '{ref}' is not finite")


def _check_integer(ref: str, var, value: Any) -> None:
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise InputError(f"value {value!r} of '{ref}' is not an integer") from None
    if isinstance(value, bool) or not math.isfinite(f) or f != int(f):
        raise InputError(f"value {value!r} of '{ref}' is not an integer")
    if not -(2**31) <= f < 2**31:
        raise InputError(f"value {value!r} of '{ref}' does not fit a 32-bit fmi2Integer")
    if var.type == "Enumeration" and var.items and int(f) not in var.items:
        known = ", ".join(f"{k} {n}" for k, n in sorted(var.items.items()))
        raise InputError(
            f"value {value!r} of '{ref}' is not an item of the enumeration "
            f"{var.declared_type} ({known})"
        )
