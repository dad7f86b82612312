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


def _extrapolation_plan(resolved: ResolvedSystem, default) -> tuple[dict, dict, list[str]]:
    """Per connection target: its order, its rate ports, and warnings for feedthrough loops."""
    try:
        default = int(Extrapolation(int(default)))
    except (ValueError, TypeError):
        raise InputError(f"extrapolation order {default!r} must be 0, 1 or 2") from None
    orders, rate_names, warnings_ = {}, {}, []
    for (ti, tv), own in resolved.extrapolation.items():
        typ = resolved.infos[ti].variables[tv].type
        if own and typ != "Real":
            raise InputError(
                f"connection to '{ti}.{tv}' asks for extrapolation order {own}: "
                f"extrapolation applies to Real variables only ('{ti}.{tv}' is "
                f"{typ})"
            )
    edges: dict[str, set[str]] = {}
    for si, _, ti, _ in resolved.connections:
        edges.setdefault(si, set()).add(ti)

    def reach(a: str) -> set[str]:
        seen, todo = set(), [a]
        while todo:
            x = todo.pop()
            for y in edges.get(x, ()):
                if y not in seen:
                    seen.add(y)
                    todo.append(y)
        return seen

    held = []
    for si, sv, ti, tv in resolved.connections:
        own = resolved.extrapolation.get((ti, tv))
        if resolved.infos[ti].variables[tv].type != "Real":
            orders[(ti, tv)] = 0  # the run's default extrapolates Real connections only
            continue
        ports = resolved.rate_ports(ti, tv)
        k = default if own is None else own
        if own is None and len(ports) < k:
            k = len(ports)  # the run's default applies as far as the input's rate ports allow
            held.append(f"{ti}.{tv}")
        orders[(ti, tv)] = k
        if k == 0:
            continue
        if len(ports) < k:
            raise InputError(
                f"input '{ti}.{tv}' has {len(ports)} input-rate port(s): "
                f"extrapolation order {k} needs {k} (variables declared as its "
                f"derivatives, e.g. du1 for u1 on RobotPlant)"
            )
        rate_names[(ti, tv)] = ports[:k]
        loop = {x for x in reach(ti) if si in reach(x) or x == si}
        if si in reach(ti) and any(resolved.infos[x].feedthrough for x in loop | {ti}):
            warnings_.append(
                f"connection {si}.{sv} -> {ti}.{tv} is extrapolated (order {k}) in a "
                f"loop with direct feedthrough: extrapolation can destabilise a loop "
                f"that is stable with hold"
            )
    if held and default:
        warnings_.append(
            f"extrapolation order {default} lowered to what the inputs' rate ports "
            f"allow for {', '.join(held)}"
        )
    return orders, rate_names, warnings_


def _extrapolating(writer, ext: list[tuple[int, int]], h: float):
    """Wrap ``writer`` so that, after the transferred values, it sends the slopes of the polynomial
    through the last transferred values (backward differences over the receiver's step h)."""
    hist: list = [None, None]  # the two previous transfers

    def write(values, t):
        y1, y2 = hist
        out = list(values)
        for j, k in ext:  # per connection, in the writer's order: slope, then curvature
            y0 = values[j]
            if y1 is None:
                d = 0.0
            elif k == 1 or y2 is None:
                d = (y0 - y1[j]) / h
            else:
                d = (3.0 * y0 - 4.0 * y1[j] + y2[j]) / (2.0 * h)
            out.append(d)
            if k == 2:
                out.append(0.0 if y2 is None else (y0 - 2.0 * y1[j] + y2[j]) / (h * h))
        hist[0], hist[1] = tuple(values), y1
        writer(out, t)

    def reset():
        """Forget the history (after the exchanges of initialization mode)."""
        hist[0] = hist[1] = None

    write.reset = reset
    return write


def _selection(resolved: ResolvedSystem, record: Sequence[str] | None):
    """Recorded outputs per instance, what to read per instance (recorded, then connection sources
    not recorded) and the result columns."""
    infos = resolved.infos
    patterns = list(record) if record else ["*"]
    recorded = {
        n: [o for o in info.outputs() if any(fnmatch.fnmatchcase(f"{n}.{o}", p) for p in patterns)]
        for n, info in infos.items()
    }
    if record and not any(recorded.values()):
        raise InputError(f"--record {', '.join(record)} matches no output")
    sources = {n: [] for n in infos}
    for si, sv, _, _ in resolved.connections:
        if sv not in sources[si]:
            sources[si].append(sv)
    read_names = {n: recorded[n] + [s for s in sources[n] if s not in recorded[n]] for n in infos}
    columns = ["time"] + [f"{n}.{o}" for n in infos for o in recorded[n]]
    return recorded, read_names, columns


def coupling_order(resolved: ResolvedSystem, explicit: Sequence[str] | None = None) -> list[str]:
    """The Gauss-Seidel order (see the module docstring)."""
    names = list(resolved.infos)
    if explicit:
        order = list(explicit)
        unknown = [n for n in order if n not in resolved.infos]
        if unknown:
            raise InputError(f"unknown instance '{unknown[0]}' in the coupling order")
        return order + [n for n in names if n not in order]
    edges: dict[str, set[str]] = {n: set() for n in names}
    indeg = {n: 0 for n in names}
    for si, _, ti, _ in resolved.connections:
        if si != ti and resolved.infos[ti].feedthrough and ti not in edges[si]:
            edges[si].add(ti)
            indeg[ti] += 1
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
