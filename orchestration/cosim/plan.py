"""The coupling plan: scheme, the order instances step in, extrapolation per connection, what
is recorded, and what the scheme makes of an algebraic loop."""

from __future__ import annotations

import enum
import fnmatch
from typing import Any, Sequence

from orchestration.errors import InputError
from orchestration.system.model import ResolvedSystem, algebraic_loops


def algebraic_loop_warnings(
    resolved: "ResolvedSystem", scheme: Any = "gauss-seidel", order: list[str] | None = None
) -> list[str]:
    """One warning per algebraic loop (:func:`algebraic_loops`), naming its instances and
    connections and what the scheme makes of it: the master does not iterate a loop, so one
    connection in it (Gauss-Seidel: the one into the instance that steps first) or every one of
    them (Jacobi) carries its source's value of the previous step, a one-step delay in the loop."""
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
            late = [
                b
                for a, b in loop["connections"]
                if pos[a.split(".", 1)[0]] >= pos[b.split(".", 1)[0]]
            ]
            how = (
                f"under gauss-seidel {', '.join(late)} receive{'s' if len(late) == 1 else ''} "
                f"the value of the previous step"
            )
        else:
            how = "under jacobi every connection in it carries the value of the previous step"
        out.append(
            f"algebraic loop through instances {', '.join(loop['instances'])} ({text}): "
            f"each passes its input directly to its output (direct feedthrough) and the "
            f"master does not iterate the loop; {how}, a one-step delay in the loop"
        )
    return out


class Scheme(enum.Enum):
    """Coupling scheme."""

    JACOBI = "jacobi"
    GAUSS_SEIDEL = "gauss-seidel"

    @classmethod
    def parse(cls, text: "str | Scheme") -> "Scheme":
        if isinstance(text, Scheme):
            return text
        for s in cls:
            if s.value == str(text).lower().replace("_", "-"):
                return s
        raise InputError(f"unknown coupling scheme '{text}' (known: jacobi, gauss-seidel)")


class Extrapolation(enum.IntEnum):
    """Order of the polynomial a receiving input follows over a communication step."""

    HOLD = 0
    LINEAR = 1
    QUADRATIC = 2


def _recorded(resolved: ResolvedSystem, record: Sequence[str] | None) -> dict[str, list[str]]:
    """The outputs per instance that ``record``'s ``fnmatch`` patterns select (default all)."""
    patterns = list(record) if record else ["*"]
    recorded = {
        n: [o for o in info.outputs() if any(fnmatch.fnmatchcase(f"{n}.{o}", p) for p in patterns)]
        for n, info in resolved.infos.items()
    }
    if record and not any(recorded.values()):
        raise InputError(f"--record {', '.join(record)} matches no output")
    return recorded


def selection(resolved: ResolvedSystem, record: Sequence[str] | None):
    """Recorded outputs per instance, what to read per instance (recorded, then connection sources
    not recorded) and the result columns."""
    infos = resolved.infos
    recorded = _recorded(resolved, record)
    sources: dict[str, list[str]] = {n: [] for n in infos}
    for si, sv, _, _ in resolved.connections:
        if sv not in sources[si]:
            sources[si].append(sv)
    read_names = {n: recorded[n] + [s for s in sources[n] if s not in recorded[n]] for n in infos}
    columns = ["time"] + [f"{n}.{o}" for n in infos for o in recorded[n]]
    return recorded, read_names, columns


def coupling_order(resolved: ResolvedSystem, explicit: Sequence[str] | None = None) -> list[str]:
    """The Gauss-Seidel order (see :mod:`orchestration.cosim.master`): an explicit order (completed
    with the instances it leaves out, in declaration order), else the connection graph cut at the
    inputs of instances without direct feedthrough, sorted topologically, cycles broken in
    declaration order."""
    names = list(resolved.infos)
    if explicit:
        order = check_order(resolved, explicit)
        return order + [n for n in names if n not in order]
    return _topological(names, _feedthrough_edges(resolved))


def check_order(resolved: ResolvedSystem, explicit: Sequence[str]) -> list[str]:
    """An explicit coupling order as a list: every name an instance of the system, none twice
    (an instance named twice would be stepped twice per communication step)."""
    order = list(explicit)
    for k, n in enumerate(order):
        if n not in resolved.infos:
            raise InputError(
                f"unknown instance '{n}' in the coupling order (known: {', '.join(resolved.infos)})"
            )
        if n in order[:k]:
            raise InputError(
                f"instance '{n}' is twice in the coupling order {','.join(order)}: "
                f"each instance steps once per communication step"
            )
    return order


def _feedthrough_edges(resolved: ResolvedSystem) -> dict[str, set[str]]:
    """Source -> receivers whose outputs depend on their inputs (direct feedthrough)."""
    edges: dict[str, set[str]] = {n: set() for n in resolved.infos}
    for si, _, ti, _ in resolved.connections:
        if si != ti and resolved.infos[ti].feedthrough:
            edges[si].add(ti)
    return edges


def _topological(names: list[str], edges: dict[str, set[str]]) -> list[str]:
    """Kahn's order of ``names``; the first remaining name breaks a cycle."""
    indeg = {n: 0 for n in names}
    for targets in edges.values():
        for m in targets:
            indeg[m] += 1
    order: list[str] = []
    remaining = list(names)
    while remaining:
        ready = [n for n in remaining if indeg[n] == 0] or remaining[:1]  # break cycles
        n = ready[0]
        order.append(n)
        remaining.remove(n)
        for m in edges[n]:
            indeg[m] -= 1
    return order
