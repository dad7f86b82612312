"""System description for the master: FMU instances, connections, parameters, rate factors.

A system is independent of robots: any FMI 2.0 co-simulation FMUs. It comes from Python
(:class:`System`), from a TOML or JSON file (:func:`load_system`), or is the paper's default
(:func:`paper_system`). It is validated when built (:meth:`System.resolve`): instance and variable
names exist, connections go from an output to an input of the same type (Real, Integer, Boolean,
String or Enumeration), every input is connected, given a value or has a start value in its model
description (it then keeps that value), values fit their variable's type, and errors name the
offending ``instance.variable``.

File format (TOML; JSON is the same structure)::

    stop_time = 80.0                 # optional, s (default: the FMUs' default experiment)
    error_signals = ["plant.F_n"]    # optional: outputs whose error controls the adaptive step
                                     # (default: every connected output)

    [[instances]]
    name = "plant"
    fmu = "fmus/RobotPlant.fmu"      # relative to the file
    rate = 1                         # optional rate factor: steps of rate * H
    [instances.parameters]           # optional start values of parameters or unconnected inputs
    Ke = 2.0e4                       # (of any type: 3, true, "text"; an Enumeration's integer)

    [[connections]]
    from = "plant.F_n"
    to = "controller.F_n"
    extrapolation = 0                # optional: 0 hold, 1 linear, 2 quadratic (needs rate ports)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from orchestration.errors import InputError
from orchestration.fmi.inspect import InstanceInfo, VariableInfo, _variable_info


@dataclass
class Instance:
    """One FMU instance: name, FMU path, start values (parameters or inputs), rate factor."""

    name: str
    fmu: str | Path
    parameters: dict[str, Any] = field(default_factory=dict)
    rate: int = 1


@dataclass(frozen=True)
class Connection:
    """Output ``source`` ("instance.variable") feeds input ``target``; ``extrapolation`` (0, 1, 2 or
    None for the run's default) is the order of the polynomial the receiver sees over its step."""

    source: str
    target: str
    extrapolation: int | None = None


@dataclass
class ResolvedSystem:
    """A validated system with the model descriptions read."""

    system: "System"
    infos: dict[str, InstanceInfo]
    connections: list[tuple[str, str, str, str]]  # (src inst, src var, dst inst, dst var)
    extrapolation: dict[tuple[str, str], int | None] = field(default_factory=dict)  # per target
    start_inputs: list[str] = field(default_factory=list)  # unconnected, at their start values

    def rate_ports(self, instance: str, variable: str) -> list[str]:
        """The input-rate ports of ``instance.variable``: [first derivative, second, ...]."""
        variables = self.infos[instance].variables
        chain, cur = [], variable
        while True:
            nxt = [
                n for n, v in variables.items() if v.causality == "input" and v.derivative_of == cur
            ]
            if not nxt:
                return chain
            chain.append(nxt[0])
            cur = nxt[0]

    def stop_time(self) -> float:
        if self.system.stop_time is not None:
            return float(self.system.stop_time)
        stops = {
            i.default_stop_time for i in self.infos.values() if i.default_stop_time is not None
        }
        if len(stops) == 1:
            return stops.pop()
        if not stops:
            raise InputError(
                "no stop time given and no FMU declares a default experiment stop "
                "time: give --stop-time"
            )
        raise InputError(f"the FMUs' default stop times differ ({sorted(stops)}): give --stop-time")


def _split(ref: str, what: str) -> tuple[str, str]:
    if not isinstance(ref, str) or "." not in ref:
        raise InputError(f"{what} '{ref}' is not of the form instance.variable")
    inst, var = ref.split(".", 1)
    return inst, var


@dataclass
class System:
    """Instances, connections, an optional stop time and the outputs whose error controls an
    adaptive communication step (``instance.variable`` patterns; empty: every connected output)."""

    instances: list[Instance]
    connections: list[Connection] = field(default_factory=list)
    stop_time: float | None = None
    error_signals: list[str] = field(default_factory=list)

    def instance(self, name: str) -> Instance:
        for inst in self.instances:
            if inst.name == name:
                return inst
        raise InputError(
            f"unknown instance '{name}' (known: {', '.join(i.name for i in self.instances)})"
        )

    def set(self, ref: str, value: Any) -> None:
        """Give ``instance.variable`` a start value (a parameter or an unconnected input)."""
        inst, var = _split(ref, "--set")
        self.instance(inst).parameters[var] = value

    def resolve(self) -> ResolvedSystem:
        """Read every FMU's model description and check the whole description."""
        from orchestration.errors import FmuFileError
        from orchestration.fmi.inspect import _model_description, check_fmu_archive

        names = [i.name for i in self.instances]
        if self.stop_time is not None:
            _check_stop_time(self.stop_time, "the system's stop time")
        if not names:
            raise InputError("the system has no instances")
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise InputError(f"duplicate instance name '{sorted(dup)[0]}'")
        infos: dict[str, InstanceInfo] = {}
        for inst in self.instances:
            if not isinstance(inst.rate, int) or isinstance(inst.rate, bool) or inst.rate < 1:
                raise InputError(
                    f"rate factor of instance '{inst.name}' = {inst.rate!r} must be an integer >= 1"
                )
            try:
                md = _model_description(inst.fmu)
            except FmuFileError as exc:
                raise InputError(f"instance '{inst.name}': {exc}") from None
            if md.coSimulation is None:
                kind = " (model exchange only)" if md.modelExchange is not None else ""
                raise InputError(
                    f"instance '{inst.name}': '{inst.fmu}' (FMI {md.fmiVersion}) is not a "
                    f"co-simulation FMU{kind}"
                )
            fmi3 = md.fmiVersion.startswith("3")
            try:
                check_fmu_archive(inst.fmu, md.coSimulation.modelIdentifier, None, md.fmiVersion)
                variables = {v.name: _variable_info(v, fmi3) for v in md.modelVariables}
            except FmuFileError as exc:
                raise InputError(f"instance '{inst.name}': {exc}") from None
            feed = (
                any(o.dependencies is None or len(o.dependencies) > 0 for o in md.outputs)
                if md.outputs
                else False
            )
            deps = {
                o.variable.name: None
                if o.dependencies is None
                else [d.name for d in o.dependencies if d.causality == "input"]
                for o in md.outputs
            }
            de = md.defaultExperiment
            stop = float(de.stopTime) if de is not None and de.stopTime is not None else None
            infos[inst.name] = InstanceInfo(
                inst,
                md.modelName,
                md.guid,
                variables,
                feed,
                stop,
                bool(md.coSimulation.canGetAndSetFMUstate),
                bool(md.coSimulation.canHandleVariableCommunicationStepSize),
                deps,
                md.coSimulation.modelIdentifier,
                md.fmiVersion,
            )
            for pname, value in inst.parameters.items():
                v = variables.get(pname)
                if v is None:
                    raise InputError(
                        f"unknown variable '{inst.name}.{pname}' in the parameters "
                        f"of instance '{inst.name}'"
                    )
                if v.causality not in ("parameter", "input"):
                    raise InputError(
                        f"'{inst.name}.{pname}' is {_a(v.causality)}, not a parameter "
                        f"or input: its value cannot be set"
                    )
                _check_value(f"{inst.name}.{pname}", v, value)
        conns = []
        orders: dict[tuple[str, str], int | None] = {}
        targets: dict[str, str] = {}
        for c in self.connections:
            if c.extrapolation is not None and c.extrapolation not in (0, 1, 2):
                raise InputError(
                    f"connection {c.source} -> {c.target}: extrapolation order "
                    f"{c.extrapolation!r} must be 0, 1 or 2"
                )
            si, sv = _split(c.source, "connection source")
            ti, tv = _split(c.target, "connection target")
            for i_, v_, role, causality in (
                (si, sv, "source", "output"),
                (ti, tv, "target", "input"),
            ):
                if i_ not in infos:
                    raise InputError(
                        f"connection {c.source} -> {c.target}: unknown instance '{i_}'"
                    )
                var = infos[i_].variables.get(v_)
                if var is None:
                    raise InputError(
                        f"connection {c.source} -> {c.target}: unknown variable '{i_}.{v_}'"
                    )
                if var.causality != causality:
                    raise InputError(
                        f"connection {c.source} -> {c.target}: {role} '{i_}.{v_}' "
                        f"is {_a(var.causality)}, not {_a(causality)}"
                    )
            st, tt = infos[si].variables[sv].type, infos[ti].variables[tv].type
            if st != tt:
                raise InputError(
                    f"connection {c.source} -> {c.target}: types differ ({st} -> {tt})"
                )
            if c.target in targets:
                raise InputError(
                    f"input '{c.target}' is connected twice (from {targets[c.target]} "
                    f"and {c.source})"
                )
            targets[c.target] = c.source
            conns.append((si, sv, ti, tv))
            orders[(ti, tv)] = c.extrapolation
        at_start = []
        for name, info in infos.items():
            for inp in info.inputs():
                ref = f"{name}.{inp}"
                if info.variables[inp].derivative_of is not None and ref not in targets:
                    continue  # an input-rate port: set by extrapolation, else its start value
                if ref not in targets and inp not in info.instance.parameters:
                    if info.variables[inp].start is None:
                        raise InputError(
                            f"input '{ref}' is neither connected nor given a "
                            f"value, and has no start value"
                        )
                    at_start.append(ref)  # the FMU holds its start value (FMI 2.0 3.2.2)
                if ref in targets and inp in info.instance.parameters:
                    raise InputError(f"input '{ref}' is connected and also given a value")
        return ResolvedSystem(self, infos, conns, orders, at_start)

    # ------------------------------------------------------------------ files
    def to_dict(self, base: Path | None = None) -> dict:
        def rel(p):
            p = Path(p)
            if base is not None:
                try:
                    return str(p.resolve().relative_to(base.resolve()))
                except ValueError:
                    pass
            return str(p)

        d: dict[str, Any] = {}
        if self.stop_time is not None:
            d["stop_time"] = self.stop_time
        d["instances"] = [
            {"name": i.name, "fmu": rel(i.fmu), "rate": i.rate, "parameters": dict(i.parameters)}
            for i in self.instances
        ]
        d["connections"] = [
            dict(
                {"from": c.source, "to": c.target},
                **({"extrapolation": c.extrapolation} if c.extrapolation is not None else {}),
            )
            for c in self.connections
        ]
        if self.error_signals:
            d["error_signals"] = list(self.error_signals)
        return d


def _a(word: str | None) -> str:
    """``word`` with its indefinite article: "an output", "a parameter"."""
    word = word or "local"
    return f"{'an' if word[:1] in 'aeiou' else 'a'} {word}"


def _check_stop_time(value: Any, what: str) -> float:
    """``value`` as a finite number of seconds, else a one-line error naming ``what``."""
    if isinstance(value, bool):
        raise InputError(f"{what} {value!r} is not a number of seconds")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{what} {value!r} is not a number of seconds") from None
    if not math.isfinite(v):
        raise InputError(f"{what} {value!r} must be finite")
    return v


def algebraic_loops(resolved: "ResolvedSystem") -> list[dict]:
    """The algebraic loops of a system: cycles of connections whose every receiver passes the
    value straight on to an output (direct feedthrough, from the declared output dependencies).

    Returns one dict per loop (a strongly connected set of variables): ``instances`` (sorted),
    ``connections`` (``(source, target)`` as "instance.variable", in system order) and
    ``variables`` (every input and output in the loop, sorted).
    """
    edges: dict[str, set[str]] = {}
    conns = [(f"{si}.{sv}", f"{ti}.{tv}") for si, sv, ti, tv in resolved.connections]
    for a, b in conns:
        edges.setdefault(a, set()).add(b)
    for name, info in resolved.infos.items():
        for out in info.outputs():
            deps = info.dependencies.get(out, None if info.feedthrough else [])
            for inp in info.inputs() if deps is None else deps:
                edges.setdefault(f"{name}.{inp}", set()).add(f"{name}.{out}")
    # Tarjan's strongly connected components, iteratively
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    sccs: list[set[str]] = []
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges.get(root, ()))))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            nxt = next(it, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on.add(nxt)
                    work.append((nxt, iter(sorted(edges.get(nxt, ())))))
                elif nxt in on:
                    low[v] = min(low[v], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = set()
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.add(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    sccs.append(comp)
    loops = []
    for comp in sccs:
        inside = [(a, b) for a, b in conns if a in comp and b in comp]
        loops.append(
            {
                "instances": sorted({v.split(".", 1)[0] for v in comp}),
                "connections": inside,
                "variables": sorted(comp),
            }
        )
    return loops


def _check_value(ref: str, var: VariableInfo, value: Any) -> None:
    if var.type == "Real":
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise InputError(f"value {value!r} of '{ref}' is not a number") from None
        if not math.isfinite(v):
            raise InputError(f"value {value!r} of '{ref}' is not finite")
    elif var.type in ("Integer", "Enumeration"):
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
    elif var.type == "Boolean":
        if str(value).lower() not in ("true", "false", "1", "0"):
            raise InputError(f"value {value!r} of '{ref}' is not a Boolean")
