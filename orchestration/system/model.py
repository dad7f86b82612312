"""System description for the master: FMU instances, connections, parameters, rate factors.

A system is independent of robots: any FMI 2.0 co-simulation FMUs. It comes from Python
(:class:`System`), from a TOML or JSON file (:func:`load_system`), or is the paper's default
(:func:`paper_system`). It is validated when built (:meth:`System.resolve`): instance names are
non-empty, without '.' and distinct, instance and variable names exist, connections go from an output to an input of the same type (Real, Integer, Boolean,
String or Enumeration), every input is connected, given a value or has a start value in its model
description (it then keeps that value), values fit their variable's type, and errors name the
offending ``instance.variable``.

File format (TOML; JSON is the same structure)::

    stop_time = 80.0                 # optional, s (default: the FMUs' default experiment)
    start_time = 0.0                 # optional, s (default 0)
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
from orchestration.fmi.inspect import InstanceInfo
from orchestration.fmi.types import check_value


@dataclass
class Instance:
    """One FMU instance: name, FMU path (or a model given in Python, with the methods
    ``instance_info`` and ``instantiate`` of :class:`orchestration.cosim.slave.FakeModel`), start
    values (parameters or inputs), rate factor."""

    name: str
    fmu: str | Path | Any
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
        chain: list[str] = []
        cur = variable
        while True:
            nxt = [
                n for n, v in variables.items() if v.causality == "input" and v.derivative_of == cur
            ]
            if not nxt:
                return chain
            chain.append(nxt[0])
            cur = nxt[0]

    def start_time(self) -> float:
        """The system's start time t0, s (default 0)."""
        return 0.0 if self.system.start_time is None else float(self.system.start_time)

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
    """Instances, connections, an optional stop time, the outputs whose error controls an
    adaptive communication step (``instance.variable`` patterns; empty: every connected output)
    and an optional start time (s, default 0)."""

    instances: list[Instance]
    connections: list[Connection] = field(default_factory=list)
    stop_time: float | None = None
    error_signals: list[str] = field(default_factory=list)
    start_time: float | None = None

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

    def resolve(self, known: "ResolvedSystem | None" = None) -> ResolvedSystem:
        """Read every FMU's model description and check the whole description. ``known``: a
        resolved system whose model descriptions are taken for instances of the same name, FMU
        file and rate instead of being read again (a study checks its parameter sets so)."""
        if self.stop_time is not None:
            _check_stop_time(self.stop_time, "the system's stop time")
        if self.start_time is not None:
            _check_stop_time(self.start_time, "the system's start time")
        if not self.instances:
            raise InputError("the system has no instances")
        check_instance_names([i.name for i in self.instances])
        infos: dict[str, InstanceInfo] = {}
        for inst in self.instances:
            infos[inst.name] = _read_instance(inst, known)
            _check_parameters(infos[inst.name])
        conns = []
        orders: dict[tuple[str, str], int | None] = {}
        targets: dict[str, str] = {}
        for c in self.connections:
            si, sv, ti, tv = _check_connection(c, infos)
            if c.target in targets:
                raise InputError(
                    f"input '{c.target}' is connected twice (from {targets[c.target]} "
                    f"and {c.source})"
                )
            targets[c.target] = c.source
            conns.append((si, sv, ti, tv))
            orders[(ti, tv)] = c.extrapolation
        at_start = [ref for info in infos.values() for ref in _start_inputs(info, targets)]
        return ResolvedSystem(self, infos, conns, orders, at_start)

    # ------------------------------------------------------------------ files
    def to_dict(self, base: Path | None = None) -> dict:
        def rel(p):
            if not isinstance(p, (str, Path)):
                return repr(p)  # a model given in Python
            p = Path(p)
            if base is not None:
                try:
                    return str(p.resolve().relative_to(base.resolve()))
                except ValueError:
                    pass
            return str(p)

        d: dict[str, Any] = {}
        if self.start_time is not None:
            d["start_time"] = self.start_time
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


def check_instance_names(names: list, where: str = "") -> None:
    """Every instance name a non-empty string without surrounding blanks and without '.' (it
    names the instance in ``instance.variable``), and none twice; ``where``: the message's start
    (e.g. the file's name and ": ")."""
    for k, name in enumerate(names, start=1):
        if not isinstance(name, str):
            raise InputError(f"{where}instance #{k}: name {name!r} must be a string")
        if not name.strip():
            raise InputError(f"{where}instance #{k} has an empty name {name!r}")
        if name != name.strip() or "." in name:
            raise InputError(
                f"{where}instance name {name!r} must not contain '.' or begin or end with a "
                f"blank (it is the first part of 'instance.variable')"
            )
        if name in names[: k - 1]:
            raise InputError(f"{where}duplicate instance name '{name}'")


def _read_instance(inst: Instance, known: "ResolvedSystem | None" = None) -> InstanceInfo:
    """``inst``'s rate factor checked and its FMU read (or taken from ``known``); errors name the
    instance."""
    from dataclasses import replace

    from orchestration.errors import FmuFileError
    from orchestration.fmi.inspect import _model_description, check_fmu_archive, instance_info

    if not isinstance(inst.rate, int) or isinstance(inst.rate, bool) or inst.rate < 1:
        raise InputError(
            f"rate factor of instance '{inst.name}' = {inst.rate!r} must be an integer >= 1"
        )
    describe = getattr(inst.fmu, "instance_info", None)
    if describe is not None:  # a model given in Python (cosim.slave.FakeModel): no file
        return describe(inst)
    same = known.infos.get(inst.name) if known is not None else None
    if same is not None and (
        same.instance.fmu == inst.fmu or Path(same.instance.fmu) == Path(inst.fmu)
    ):
        return replace(same, instance=inst)
    try:
        md = _model_description(inst.fmu)
        if md.coSimulation is None:
            kind = " (model exchange only)" if md.modelExchange is not None else ""
            raise InputError(
                f"instance '{inst.name}': '{inst.fmu}' (FMI {md.fmiVersion}) is not a "
                f"co-simulation FMU{kind}"
            )
        check_fmu_archive(inst.fmu, md.coSimulation.modelIdentifier, None, md.fmiVersion)
    except FmuFileError as exc:
        raise InputError(f"instance '{inst.name}': {exc}") from None
    return instance_info(inst, md)


def _check_parameters(info: InstanceInfo) -> None:
    """Every start value of an instance names a parameter or input and fits its type."""
    inst = info.instance
    for pname, value in inst.parameters.items():
        v = info.variables.get(pname)
        if v is None:
            raise InputError(
                f"unknown variable '{inst.name}.{pname}' in the parameters of instance '{inst.name}'"
            )
        if v.causality not in ("parameter", "input"):
            raise InputError(
                f"'{inst.name}.{pname}' is {_a(v.causality)}, not a parameter "
                f"or input: its value cannot be set"
            )
        check_value(f"{inst.name}.{pname}", v, value)


def _check_connection(c: Connection, infos: dict[str, InstanceInfo]) -> tuple[str, str, str, str]:
    """``c`` as (source instance, variable, target instance, variable): from an output to an input
    of the same type, with a known extrapolation order."""
    if c.extrapolation is not None and c.extrapolation not in (0, 1, 2):
        raise InputError(
            f"connection {c.source} -> {c.target}: extrapolation order "
            f"{c.extrapolation!r} must be 0, 1 or 2"
        )
    si, sv = _split(c.source, "connection source")
    ti, tv = _split(c.target, "connection target")
    for i_, v_, role, causality in ((si, sv, "source", "output"), (ti, tv, "target", "input")):
        if i_ not in infos:
            raise InputError(f"connection {c.source} -> {c.target}: unknown instance '{i_}'")
        var = infos[i_].variables.get(v_)
        if var is None:
            raise InputError(f"connection {c.source} -> {c.target}: unknown variable '{i_}.{v_}'")
        if var.causality != causality:
            raise InputError(
                f"connection {c.source} -> {c.target}: {role} '{i_}.{v_}' "
                f"is {_a(var.causality)}, not {_a(causality)}"
            )
    st, tt = infos[si].variables[sv].type, infos[ti].variables[tv].type
    if st != tt:
        raise InputError(f"connection {c.source} -> {c.target}: types differ ({st} -> {tt})")
    return si, sv, ti, tv


def _start_inputs(info: InstanceInfo, targets: dict[str, str]) -> list[str]:
    """The inputs of an instance left at their start values (FMI 2.0 3.2.2); an input neither
    connected nor given a value nor with a start value, or both connected and given one, is an
    error. Input-rate ports are set by extrapolation or keep their start value."""
    name, given = info.instance.name, info.instance.parameters
    at_start = []
    for inp in info.inputs():
        ref = f"{name}.{inp}"
        if info.variables[inp].derivative_of is not None and ref not in targets:
            continue
        if ref not in targets and inp not in given:
            if info.variables[inp].start is None:
                raise InputError(
                    f"input '{ref}' is neither connected nor given a value, and has no start value"
                )
            at_start.append(ref)
        if ref in targets and inp in given:
            raise InputError(f"input '{ref}' is connected and also given a value")
    return at_start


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

    Returns one dict per loop (a strongly connected set of variables, ordered by its first
    variable): ``instances`` (sorted), ``connections`` (``(source, target)`` as
    "instance.variable", in system order) and ``variables`` (every input and output in the loop,
    sorted).
    """
    conns = [(f"{si}.{sv}", f"{ti}.{tv}") for si, sv, ti, tv in resolved.connections]
    edges = conns + _feedthrough_edges(resolved)
    loops = []
    for comp in sorted(_cycles(edges), key=min):
        loops.append(
            {
                "instances": sorted({v.split(".", 1)[0] for v in comp}),
                "connections": [(a, b) for a, b in conns if a in comp and b in comp],
                "variables": sorted(comp),
            }
        )
    return loops


def _feedthrough_edges(resolved: "ResolvedSystem") -> list[tuple[str, str]]:
    """(input, output) of every instance's direct dependencies, as "instance.variable"."""
    edges = []
    for name, info in resolved.infos.items():
        inputs = info.inputs()
        for out in info.outputs():
            deps = info.dependencies.get(out, None if info.feedthrough else [])
            edges += [(f"{name}.{i}", f"{name}.{out}") for i in (inputs if deps is None else deps)]
    return edges


def _cycles(edges: list[tuple[str, str]]) -> list[set[str]]:
    """The strongly connected sets of more than one node of the directed graph ``edges``.

    A graph without cycles (the usual system) is told by graphlib at once. In one with a cycle, two
    nodes belong to one set when each reaches the other (breadth-first searches: a system's
    variables number tens to hundreds; SciPy's strong components would cost its import, 0.3 s and
    more, in every worker that runs such a system).
    """
    from graphlib import CycleError, TopologicalSorter

    successors: dict[str, set[str]] = {}
    for a, b in edges:
        successors.setdefault(a, set()).add(b)
    try:
        TopologicalSorter(successors).prepare()
        return []
    except CycleError:
        pass
    reach = {v: _reachable(successors, v) for v in successors}
    sets = {frozenset(u for u in reach[v] if v in reach.get(u, ())) for v in reach if v in reach[v]}
    return [set(s) for s in sets if len(s) > 1]


def _reachable(successors: dict[str, set[str]], start: str) -> set[str]:
    """The nodes reachable from ``start`` over one edge or more."""
    seen: set[str] = set()
    todo = list(successors.get(start, ()))
    while todo:
        v = todo.pop()
        if v not in seen:
            seen.add(v)
            todo.extend(successors.get(v, ()))
    return seen
