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

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

__all__ = ["SystemError_", "Instance", "Connection", "System", "ResolvedSystem", "load_system",
           "paper_system", "algebraic_loops", "algebraic_loop_warnings"]


class SystemError_(ValueError):
    """An invalid system description (the message names the instance, variable or file)."""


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
class VariableInfo:
    name: str
    value_reference: int
    type: str
    causality: str
    variability: str
    start: Any
    derivative_of: str | None = None   # an input-rate port: the input it is the derivative of
    declared_type: str | None = None   # an Enumeration's type name
    items: dict[int, str] | None = None   # an Enumeration's items: value -> name


@dataclass
class InstanceInfo:
    instance: Instance
    model_name: str
    guid: str
    variables: dict[str, VariableInfo]
    feedthrough: bool               # some output depends directly on some input
    default_stop_time: float | None
    can_get_set_state: bool
    can_variable_step: bool
    #: output -> the inputs it depends on directly (None: every input, as an FMU that declares
    #: no dependencies)
    dependencies: dict[str, list[str] | None] = field(default_factory=dict)
    model_identifier: str | None = None   # the co-simulation binary's name (None: read it again)

    def outputs(self) -> list[str]:
        return [n for n, v in self.variables.items() if v.causality == "output"]

    def inputs(self) -> list[str]:
        return [n for n, v in self.variables.items() if v.causality == "input"]


@dataclass
class ResolvedSystem:
    """A validated system with the model descriptions read."""

    system: "System"
    infos: dict[str, InstanceInfo]
    connections: list[tuple[str, str, str, str]]   # (src inst, src var, dst inst, dst var)
    extrapolation: dict[tuple[str, str], int | None] = field(default_factory=dict)  # per target
    start_inputs: list[str] = field(default_factory=list)   # unconnected, at their start values

    def rate_ports(self, instance: str, variable: str) -> list[str]:
        """The input-rate ports of ``instance.variable``: [first derivative, second, ...]."""
        variables = self.infos[instance].variables
        chain, cur = [], variable
        while True:
            nxt = [n for n, v in variables.items()
                   if v.causality == "input" and v.derivative_of == cur]
            if not nxt:
                return chain
            chain.append(nxt[0])
            cur = nxt[0]

    def stop_time(self) -> float:
        if self.system.stop_time is not None:
            return float(self.system.stop_time)
        stops = {i.default_stop_time for i in self.infos.values() if i.default_stop_time is not None}
        if len(stops) == 1:
            return stops.pop()
        if not stops:
            raise SystemError_("no stop time given and no FMU declares a default experiment stop "
                               "time: give --stop-time")
        raise SystemError_(f"the FMUs' default stop times differ ({sorted(stops)}): give "
                           f"--stop-time")


def _split(ref: str, what: str) -> tuple[str, str]:
    if not isinstance(ref, str) or "." not in ref:
        raise SystemError_(f"{what} '{ref}' is not of the form instance.variable")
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
        raise SystemError_(f"unknown instance '{name}' (known: "
                           f"{', '.join(i.name for i in self.instances)})")

    def set(self, ref: str, value: Any) -> None:
        """Give ``instance.variable`` a start value (a parameter or an unconnected input)."""
        inst, var = _split(ref, "--set")
        self.instance(inst).parameters[var] = value

    def resolve(self) -> ResolvedSystem:
        """Read every FMU's model description and check the whole description."""
        from .fmu_info import FmuFileError, _model_description, check_fmu_archive

        names = [i.name for i in self.instances]
        if self.stop_time is not None:
            _check_stop_time(self.stop_time, "the system's stop time")
        if not names:
            raise SystemError_("the system has no instances")
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise SystemError_(f"duplicate instance name '{sorted(dup)[0]}'")
        infos: dict[str, InstanceInfo] = {}
        for inst in self.instances:
            if not isinstance(inst.rate, int) or isinstance(inst.rate, bool) or inst.rate < 1:
                raise SystemError_(f"rate factor of instance '{inst.name}' = {inst.rate!r} must be "
                                   f"an integer >= 1")
            try:
                md = _model_description(inst.fmu)
            except FmuFileError as exc:
                raise SystemError_(f"instance '{inst.name}': {exc}") from None
            if md.coSimulation is None:
                raise SystemError_(f"instance '{inst.name}': '{inst.fmu}' is not a co-simulation FMU")
            try:
                check_fmu_archive(inst.fmu, md.coSimulation.modelIdentifier)
            except FmuFileError as exc:
                raise SystemError_(f"instance '{inst.name}': {exc}") from None
            variables = {v.name: _variable_info(v) for v in md.modelVariables}
            feed = any(o.dependencies is None or len(o.dependencies) > 0 for o in md.outputs) \
                if md.outputs else False
            deps = {o.variable.name: None if o.dependencies is None else
                    [d.name for d in o.dependencies if d.causality == "input"]
                    for o in md.outputs}
            de = md.defaultExperiment
            stop = float(de.stopTime) if de is not None and de.stopTime is not None else None
            infos[inst.name] = InstanceInfo(
                inst, md.modelName, md.guid, variables, feed, stop,
                bool(md.coSimulation.canGetAndSetFMUstate),
                bool(md.coSimulation.canHandleVariableCommunicationStepSize), deps,
                md.coSimulation.modelIdentifier)
            for pname, value in inst.parameters.items():
                v = variables.get(pname)
                if v is None:
                    raise SystemError_(f"unknown variable '{inst.name}.{pname}' in the parameters "
                                       f"of instance '{inst.name}'")
                if v.causality not in ("parameter", "input"):
                    raise SystemError_(f"'{inst.name}.{pname}' is {_a(v.causality)}, not a parameter "
                                       f"or input: its value cannot be set")
                _check_value(f"{inst.name}.{pname}", v, value)
        conns = []
        orders: dict[tuple[str, str], int | None] = {}
        targets: dict[str, str] = {}
        for c in self.connections:
            if c.extrapolation is not None and c.extrapolation not in (0, 1, 2):
                raise SystemError_(f"connection {c.source} -> {c.target}: extrapolation order "
                                   f"{c.extrapolation!r} must be 0, 1 or 2")
            si, sv = _split(c.source, "connection source")
            ti, tv = _split(c.target, "connection target")
            for i_, v_, role, causality in ((si, sv, "source", "output"), (ti, tv, "target", "input")):
                if i_ not in infos:
                    raise SystemError_(f"connection {c.source} -> {c.target}: unknown instance "
                                       f"'{i_}'")
                var = infos[i_].variables.get(v_)
                if var is None:
                    raise SystemError_(f"connection {c.source} -> {c.target}: unknown variable "
                                       f"'{i_}.{v_}'")
                if var.causality != causality:
                    raise SystemError_(f"connection {c.source} -> {c.target}: {role} '{i_}.{v_}' "
                                       f"is {_a(var.causality)}, not {_a(causality)}")
            st, tt = infos[si].variables[sv].type, infos[ti].variables[tv].type
            if st != tt:
                raise SystemError_(f"connection {c.source} -> {c.target}: types differ ({st} -> "
                                   f"{tt})")
            if c.target in targets:
                raise SystemError_(f"input '{c.target}' is connected twice (from {targets[c.target]} "
                                   f"and {c.source})")
            targets[c.target] = c.source
            conns.append((si, sv, ti, tv))
            orders[(ti, tv)] = c.extrapolation
        at_start = []
        for name, info in infos.items():
            for inp in info.inputs():
                ref = f"{name}.{inp}"
                if info.variables[inp].derivative_of is not None and ref not in targets:
                    continue   # an input-rate port: set by extrapolation, else its start value
                if ref not in targets and inp not in info.instance.parameters:
                    if info.variables[inp].start is None:
                        raise SystemError_(f"input '{ref}' is neither connected nor given a "
                                           f"value, and has no start value")
                    at_start.append(ref)   # the FMU holds its start value (FMI 2.0 3.2.2)
                if ref in targets and inp in info.instance.parameters:
                    raise SystemError_(f"input '{ref}' is connected and also given a value")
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
        d["instances"] = [{"name": i.name, "fmu": rel(i.fmu), "rate": i.rate,
                           "parameters": dict(i.parameters)} for i in self.instances]
        d["connections"] = [dict({"from": c.source, "to": c.target},
                                 **({"extrapolation": c.extrapolation}
                                    if c.extrapolation is not None else {}))
                            for c in self.connections]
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
        raise SystemError_(f"{what} {value!r} is not a number of seconds")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SystemError_(f"{what} {value!r} is not a number of seconds") from None
    if not math.isfinite(v):
        raise SystemError_(f"{what} {value!r} must be finite")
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
            for inp in (info.inputs() if deps is None else deps):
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
        loops.append({"instances": sorted({v.split(".", 1)[0] for v in comp}),
                      "connections": inside, "variables": sorted(comp)})
    return loops


def algebraic_loop_warnings(resolved: "ResolvedSystem", scheme: Any = "gauss-seidel",
                            order: list[str] | None = None) -> list[str]:
    """One warning per algebraic loop (:func:`algebraic_loops`), naming its instances and
    connections and what the scheme makes of it: the master does not iterate a loop, so one
    connection in it (Gauss-Seidel: the one into the instance that steps first) or every one of
    them (Jacobi) carries its source's value of the previous step, a one-step delay in the loop."""
    from .master import Scheme, coupling_order

    loops = algebraic_loops(resolved)
    if not loops:
        return []
    sch = Scheme.parse(scheme)
    seq = coupling_order(resolved, order) if sch is Scheme.GAUSS_SEIDEL else list(resolved.infos)
    pos = {n: k for k, n in enumerate(seq)}
    out = []
    for loop in loops:
        text = ", ".join(f"{a} -> {b}" for a, b in loop["connections"])
        if sch is Scheme.GAUSS_SEIDEL:
            late = [b for a, b in loop["connections"]
                    if pos[a.split(".", 1)[0]] >= pos[b.split(".", 1)[0]]]
            how = (f"under gauss-seidel {', '.join(late)} receive{'s' if len(late) == 1 else ''} "
                   f"the value of the previous step")
        else:
            how = "under jacobi every connection in it carries the value of the previous step"
        out.append(f"algebraic loop through instances {', '.join(loop['instances'])} ({text}): "
                   f"each passes its input directly to its output (direct feedthrough) and the "
                   f"master does not iterate the loop; {how}, a one-step delay in the loop")
    return out


def _variable_info(v) -> VariableInfo:
    """One of FMPy's model variables as a VariableInfo."""
    declared, items = None, None
    if v.type == "Enumeration" and v.declaredType is not None:
        declared = v.declaredType.name
        items = {int(i.value): i.name for i in v.declaredType.items}
    return VariableInfo(v.name, v.valueReference, v.type, v.causality, v.variability, v.start,
                        v.derivative.name if v.derivative is not None else None, declared, items)


def _check_value(ref: str, var: VariableInfo, value: Any) -> None:
    if var.type == "Real":
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise SystemError_(f"value {value!r} of '{ref}' is not a number") from None
        if not math.isfinite(v):
            raise SystemError_(f"value {value!r} of '{ref}' is not finite")
    elif var.type in ("Integer", "Enumeration"):
        try:
            f = float(value)
        except (TypeError, ValueError):
            raise SystemError_(f"value {value!r} of '{ref}' is not an integer") from None
        if isinstance(value, bool) or not math.isfinite(f) or f != int(f):
            raise SystemError_(f"value {value!r} of '{ref}' is not an integer")
        if not -2 ** 31 <= f < 2 ** 31:
            raise SystemError_(f"value {value!r} of '{ref}' does not fit a 32-bit fmi2Integer")
        if var.type == "Enumeration" and var.items and int(f) not in var.items:
            known = ", ".join(f"{k} {n}" for k, n in sorted(var.items.items()))
            raise SystemError_(f"value {value!r} of '{ref}' is not an item of the enumeration "
                               f"{var.declared_type} ({known})")
    elif var.type == "Boolean":
        if str(value).lower() not in ("true", "false", "1", "0"):
            raise SystemError_(f"value {value!r} of '{ref}' is not a Boolean")


def read_toml_or_json(path: str | Path, what: str = "system file",
                      error: "Callable[[str], Exception]" = SystemError_) -> Any:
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


def system_from_dict(data: Mapping, base: Path, origin: str = "system") -> System:
    if not isinstance(data, Mapping):
        raise SystemError_(f"{origin}: the top level must be a table/object")
    unknown = set(data) - {"instances", "connections", "stop_time", "error_signals"}
    if unknown:
        raise SystemError_(f"{origin}: unknown key '{sorted(unknown)[0]}'")
    if not isinstance(data.get("instances", []), list) or \
            not isinstance(data.get("connections", []), list):
        raise SystemError_(f"{origin}: 'instances' and 'connections' must be arrays of tables")
    instances = []
    for k, d in enumerate(data.get("instances", [])):
        if not isinstance(d, Mapping) or "name" not in d or "fmu" not in d:
            raise SystemError_(f"{origin}: instance #{k + 1} needs 'name' and 'fmu'")
        bad = set(d) - {"name", "fmu", "rate", "parameters"}
        if bad:
            raise SystemError_(f"{origin}: instance '{d['name']}': unknown key '{sorted(bad)[0]}'")
        if not isinstance(d["fmu"], str) or not d["fmu"].strip():
            raise SystemError_(f"{origin}: instance '{d['name']}': fmu = {d['fmu']!r} must be the "
                               f"path of an FMU file (a string)")
        if not isinstance(d.get("parameters", {}), Mapping):
            raise SystemError_(f"{origin}: instance '{d['name']}': 'parameters' must be a table")
        fmu = Path(d["fmu"])
        if not fmu.is_absolute():
            fmu = base / fmu
        instances.append(Instance(str(d["name"]), fmu, dict(d.get("parameters", {})),
                                  d.get("rate", 1)))
    conns = []
    for k, c in enumerate(data.get("connections", [])):
        if not isinstance(c, Mapping) or "from" not in c or "to" not in c:
            raise SystemError_(f"{origin}: connection #{k + 1} needs 'from' and 'to'")
        bad = set(c) - {"from", "to", "extrapolation"}
        if bad:
            raise SystemError_(f"{origin}: connection #{k + 1}: unknown key '{sorted(bad)[0]}'")
        conns.append(Connection(str(c["from"]), str(c["to"]), c.get("extrapolation")))
    stop = data.get("stop_time")
    signals = data.get("error_signals", [])
    if not isinstance(signals, list) or not all(isinstance(x, str) for x in signals):
        raise SystemError_(f"{origin}: 'error_signals' must be a list of 'instance.variable' "
                           f"patterns")
    if stop is not None:
        stop = _check_stop_time(stop, f"{origin}: stop_time")
    return System(instances, conns, stop, list(signals))


def paper_system(fmu_dir: str | Path = "fmus", preset: str = "default",
                 overrides: Mapping[str, Any] | None = None, build: bool = False) -> System:
    """The paper's system: instances ``plant`` and ``controller`` of the two FMUs, connected by name.

    ``fmu_dir`` is where ``RobotPlant.fmu`` and ``CooperativeController.fmu`` are (relative to the
    current folder). With ``build=True`` missing or stale ones are built there first (as
    ``robocosim run`` does); otherwise the system is only a description (a study fills in its own
    copies), and a missing FMU raises :class:`FmuFileError`, naming both ways to build it, where
    it is first read (``resolve()``, ``cosimulate``).

    Parameters come from :class:`orchestration.scenario.Scenario` (preset, overrides, and the plant's
    initial pose derived from the path start), so the names and values match the monolithic run.
    Overrides of variables that are not model parameters (e.g. ``plant.max_internal_step`` is one,
    an unconnected input is not) are passed to the FMUs as they are.
    """
    from controller_src import INPUT_NAMES
    from controller_src.parameters import ControllerParameters
    from plant_src import PlantParameters

    from .scenario import Scenario

    d = Path(fmu_dir)
    if build:
        from .fmu_build import build_fmus, stale_fmus

        stale = stale_fmus(d)
        if stale:
            build_fmus(d, stale)
    overrides = dict(overrides or {})
    known = {"plant": PlantParameters.names(), "controller": ControllerParameters.names()}
    model_sets = {k: v for k, v in overrides.items()
                  if k.partition(".")[2] in known.get(k.partition(".")[0], {})}
    sc = Scenario.paper(preset, model_sets)
    plant_defaults = PlantParameters().as_dict()
    ctrl_defaults = ControllerParameters().as_dict()
    plant = Instance("plant", d / "RobotPlant.fmu",
                     {k: v for k, v in sc.plant.as_dict().items() if v != plant_defaults[k]})
    ctrl = Instance("controller", d / "CooperativeController.fmu",
                    {k: v for k, v in sc.controller.as_dict().items() if v != ctrl_defaults[k]})
    conns = [Connection(f"plant.{n}", f"controller.{n}") for n in INPUT_NAMES]
    conns += [Connection(f"controller.u{i}", f"plant.u{i}") for i in (1, 2, 3)]
    # the adaptive step's default error control: the contact force and the tool position
    system = System([plant, ctrl], conns,
                    error_signals=["plant.F_n", "plant.x_D", "plant.y_D", "plant.z_D"])
    for k, v in overrides.items():
        if k not in model_sets:
            system.set(k, v)
    return system
