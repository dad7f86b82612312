"""Named, unit-carrying, validated model parameters (plain Python, no NumPy).

Every model value of the plant and of the controller is declared once as a :class:`Parameter`
(name, default, unit, description, admissible range). A :class:`ParameterSet` holds one value per
declared parameter, validates it at construction and exposes it as an attribute, so the hot code paths
read plain floats. The FMU adapters expose the same declarations as FMI parameters, and the CLI's
``--set model.name=value`` resolves names against them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Self

__all__ = ["Parameter", "ParameterSet", "ParameterError", "Port"]


class ParameterError(ValueError):
    """An invalid or unknown parameter; the message names the parameter and the value."""

    def __init__(self, message: str, name: str = "", value: Any = None) -> None:
        super().__init__(message)
        self.name = name
        self.value = value


_CHECKS = {
    "finite": (lambda v: math.isfinite(v), "must be finite"),
    "positive": (lambda v: math.isfinite(v) and v > 0.0, "must be finite and > 0"),
    "nonnegative": (lambda v: math.isfinite(v) and v >= 0.0, "must be finite and >= 0"),
    "unit_interval": (lambda v: math.isfinite(v) and 0.0 <= v <= 1.0, "must lie in [0, 1]"),
}


@dataclass(frozen=True)
class Port:
    """An input or output signal of a model: name (a physics symbol), SI unit, description.

    ``derivative_of`` names the input this one is the time derivative of (an input-rate port: the
    FMUs' stand-in for fmi2SetRealInputDerivatives, which pythonfmu does not implement).
    """

    name: str
    unit: str
    description: str
    derivative_of: str | None = None


@dataclass(frozen=True)
class Parameter:
    """Declaration of one model parameter.

    Parameters
    ----------
    name : str
        Identifier (also the FMI variable name).
    default : float or int
        Documented default value, in ``unit``.
    unit : str
        SI unit ("1" for dimensionless).
    description : str
        One line, with the paper's symbol or equation where there is one.
    check : str
        One of "finite", "positive", "nonnegative", "unit_interval".
    kind : type
        ``float`` or ``int``; integers are also range-checked with ``minimum``/``maximum``.
    assumed : bool
        True where the value is an assumption (docs/model.md), not the paper's.
    """

    name: str
    default: float | int
    unit: str
    description: str
    check: str = "finite"
    kind: type = float
    minimum: float | None = None
    maximum: float | None = None
    assumed: bool = True

    def validate(self, value: Any, owner: str = "") -> float | int:
        """Return ``value`` converted to ``kind``; raise :class:`ParameterError` if inadmissible."""
        where = f"{owner} parameter '{self.name}'" if owner else f"parameter '{self.name}'"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ParameterError(
                    f"{where} = {value!r} is not a number (unit {self.unit})", self.name, value
                ) from None
        if self.kind is int:
            if not math.isfinite(value) or value != int(value):
                raise ParameterError(f"{where} = {value!r} must be an integer", self.name, value)
            value = int(value)
        else:
            value = float(value)
        ok, text = _CHECKS[self.check]
        if not ok(value):
            raise ParameterError(
                f"{where} = {value!r} is invalid: {text} (unit {self.unit})", self.name, value
            )
        if self.minimum is not None and value < self.minimum:
            raise ParameterError(
                f"{where} = {value!r} is invalid: must be >= {self.minimum} (unit {self.unit})",
                self.name,
                value,
            )
        if self.maximum is not None and value > self.maximum:
            raise ParameterError(
                f"{where} = {value!r} is invalid: must be <= {self.maximum} (unit {self.unit})",
                self.name,
                value,
            )
        return value


class ParameterSet:
    """Validated values for a fixed tuple of :class:`Parameter` declarations.

    Subclasses set ``SPECS`` (the declarations) and ``OWNER`` (a name used in error messages).
    Values are attributes: ``p.Ke``. Instances are immutable; use :meth:`replace`.
    """

    SPECS: tuple[Parameter, ...] = ()
    OWNER: str = ""

    def __init__(self, values: Mapping[str, Any] | None = None, **kwargs: Any) -> None:
        given = dict(values or {})
        given.update(kwargs)
        names = self.names()
        unknown = [k for k in given if k not in names]
        if unknown:
            raise ParameterError(
                f"unknown {self.OWNER} parameter '{unknown[0]}' (known: {', '.join(sorted(names))})",
                unknown[0],
                given[unknown[0]],
            )
        for spec in self.SPECS:
            value = given.get(spec.name, spec.default)
            object.__setattr__(self, spec.name, spec.validate(value, self.OWNER))
        self._check_consistency()

    def _check_consistency(self) -> None:
        """Hook for checks involving several parameters (raise ParameterError)."""

    def __setattr__(self, key: str, value: Any) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable; use replace()")

    @classmethod
    def names(cls) -> dict[str, Parameter]:
        return {p.name: p for p in cls.SPECS}

    @classmethod
    def spec(cls, name: str) -> Parameter:
        try:
            return cls.names()[name]
        except KeyError:
            raise ParameterError(f"unknown {cls.OWNER} parameter '{name}'", name) from None

    def as_dict(self) -> dict[str, float | int]:
        return {p.name: getattr(self, p.name) for p in self.SPECS}

    def replace(self, **changes: Any) -> Self:
        values = self.as_dict()
        values.update(changes)
        return type(self)(values)

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and other.as_dict() == self.as_dict()

    def __hash__(self) -> int:
        return hash(tuple(self.as_dict().items()))

    def __repr__(self) -> str:
        changed = {k: v for k, v in self.as_dict().items() if v != self.names()[k].default}
        return f"{type(self).__name__}({changed})"
