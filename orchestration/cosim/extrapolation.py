"""Input extrapolation: which connections are extrapolated to what order (the plan), and the
manipulator that applies it to a receiver's inputs.

A receiving input with extrapolation order k >= 1 gets, besides the held value, the slopes of the
polynomial through its last transferred values on its input-rate ports (variables declared as its
derivatives), so the FMU sees the input vary inside the step at no extra doStep call."""

from __future__ import annotations

from dataclasses import dataclass, field

from orchestration.cosim.plan import Extrapolation
from orchestration.errors import InputError
from orchestration.fmi.bare import Bare
from orchestration.system.model import ResolvedSystem


@dataclass
class ExtrapolationPlan:
    """Per connection target (instance, input): its order and its rate ports; warnings."""

    orders: dict[tuple[str, str], int] = field(default_factory=dict)
    rate_names: dict[tuple[str, str], list[str]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def order(self, instance: str, variable: str) -> int:
        return self.orders.get((instance, variable), 0)

    def ports(self, instance: str, variable: str) -> list[str]:
        return self.rate_names.get((instance, variable), [])


def _default_order(default) -> int:
    try:
        return int(Extrapolation(int(default)))
    except (ValueError, TypeError):
        raise InputError(f"extrapolation order {default!r} must be 0, 1 or 2") from None


def _check_real_only(resolved: ResolvedSystem) -> None:
    for (ti, tv), own in resolved.extrapolation.items():
        typ = resolved.infos[ti].variables[tv].type
        if own and typ != "Real":
            raise InputError(
                f"connection to '{ti}.{tv}' asks for extrapolation order {own}: "
                f"extrapolation applies to Real variables only ('{ti}.{tv}' is "
                f"{typ})"
            )


def _reach(edges: dict[str, set[str]], a: str) -> set[str]:
    """The instances reachable from ``a`` along connections (``a`` itself only through a cycle)."""
    seen: set[str] = set()
    todo = [a]
    while todo:
        x = todo.pop()
        for y in edges.get(x, ()):
            if y not in seen:
                seen.add(y)
                todo.append(y)
    return seen


def _order(resolved: ResolvedSystem, ti: str, tv: str, default: int, held: list) -> int:
    """The order of the connection into ``ti.tv``: its own, else the run's default as far as the
    input's rate ports allow (then noted in ``held``); refused without enough rate ports."""
    own = resolved.extrapolation.get((ti, tv))
    ports = resolved.rate_ports(ti, tv)
    k = default if own is None else own
    if own is None and len(ports) < k:
        k = len(ports)  # the run's default applies as far as the input's rate ports allow
        held.append(f"{ti}.{tv}")
    if k and len(ports) < k:
        raise InputError(
            f"input '{ti}.{tv}' has {len(ports)} input-rate port(s): "
            f"extrapolation order {k} needs {k} (variables declared as its "
            f"derivatives, e.g. du1 for u1 on RobotPlant)"
        )
    return k


def extrapolation_plan(resolved: ResolvedSystem, default) -> ExtrapolationPlan:
    """The plan of every connection, with the run's ``default`` order (0, 1 or 2) where a
    connection sets none; warnings for extrapolation in a loop with direct feedthrough."""
    default = _default_order(default)
    _check_real_only(resolved)
    edges: dict[str, set[str]] = {}
    for si, _, ti, _ in resolved.connections:
        edges.setdefault(si, set()).add(ti)
    plan, held = ExtrapolationPlan(), list[str]()
    for si, sv, ti, tv in resolved.connections:
        if resolved.infos[ti].variables[tv].type != "Real":
            plan.orders[(ti, tv)] = 0  # the run's default extrapolates Real connections only
            continue
        k = plan.orders[(ti, tv)] = _order(resolved, ti, tv, default, held)
        if k == 0:
            continue
        plan.rate_names[(ti, tv)] = resolved.rate_ports(ti, tv)[:k]
        loop = {x for x in _reach(edges, ti) if si in _reach(edges, x) or x == si}
        if si in _reach(edges, ti) and any(resolved.infos[x].feedthrough for x in loop | {ti}):
            plan.warnings.append(
                f"connection {si}.{sv} -> {ti}.{tv} is extrapolated (order {k}) in a "
                f"loop with direct feedthrough: extrapolation can destabilise a loop "
                f"that is stable with hold"
            )
    if held and default:
        plan.warnings.append(
            f"extrapolation order {default} lowered to what the inputs' rate ports "
            f"allow for {', '.join(held)}"
        )
    return plan


class InputExtrapolation:
    """A manipulator of one receiver's inputs: wraps its writer so that, after the transferred
    values, it sends the slopes of the polynomial through the last transferred values (backward
    differences over the receiver's step ``h``).

    ``ext`` lists (position in the writer's values, order) of the extrapolated connections; per
    connection, in that order, the slope and (order 2) the curvature are appended."""

    def __init__(self, writer, ext: list[tuple[int, int]], h: float) -> None:
        self.writer, self.ext, self.h = writer, ext, h
        self.hist: list = [None, None]  # the two previous transfers

    def __call__(self, values, t) -> None:
        self.writer(self._extended(values), t)

    def bare(self, inner: Bare) -> Bare:
        """This manipulator on the bare form ``inner`` of its writer: ``values`` takes the
        transferred values, ``call()`` sends them and their slopes through ``inner``."""
        import ctypes

        n = len(inner.values) - sum(k for _, k in self.ext)  # the slopes come after them
        values, send, call = (ctypes.c_double * n)(), inner.values, inner.call

        def extended_call() -> int:
            send[:] = self._extended(values[:])
            return call()

        return Bare(extended_call, inner.check, values)

    def _extended(self, values) -> list:
        """The transferred ``values`` and their slopes (the history moves on)."""
        y1, y2 = self.hist
        h = self.h
        out = list(values)
        for j, k in self.ext:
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
        self.hist[0], self.hist[1] = tuple(values), y1
        return out

    def reset(self) -> None:
        """Forget the history (after the exchanges of initialization mode)."""
        self.hist[0] = self.hist[1] = None
