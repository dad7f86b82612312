"""Study configuration: what a step-size study sweeps, how its runs are judged, where it runs.

A study is the cross product of communication steps, coupling schemes, extrapolation orders and
parameter values, each combination one independent co-simulation. It is described by a TOML or
JSON file (:func:`load_config`) or by command-line flags, and is reproducible from the resolved
configuration the study writes into its folder (``config.json``, loadable again with
``--config``). Everything that can be wrong with it (a step that does not fit the stop time, an
empty or inverted range, an unknown parameter, a metric signal that is no output) is found by
:meth:`StudyConfig.validate` before any run starts, and reported as one line naming the item.

File format (TOML; JSON is the same structure; every key optional)::

    steps = ["1/1000", 0.002]          # explicit steps, s (must fit the stop time), or
    step_range = [1e-4, 5e-2, 10]      # geometric grid lo, hi (s), count, snapped to fitting steps
    schemes = ["jacobi", "gauss-seidel"]
    extrapolation = [0, 1]
    stop_time = 80.0                   # s
    reference = "monolithic"           # or "finest" (the finest step of the same scheme/order)
    workers = 2                        # local worker processes (default: the local cores)
    scheduler = "tcp://host:8786"      # run on a Dask cluster instead
    output = "study"
    system = "my_system.toml"          # another system (.toml, .json, .ssp; relative to this file)
    kind = "orchestration.paper.study:KIND"  # a system with code of its own (the command line's
                                       # default without a system file: the paper's)
    fmu_dir = "fmus"                   # the kind's FMUs (built if missing or stale)
    preset = "default"                 # the kind's parameter preset
    timeout = 3600                     # s per run (default: derived, see runner.AutoTimeout)
    [params]
    "controller.w_delta" = [0, 5000, 10000, 20000]
    [metrics]                          # signals of the tracking and reference metrics
    settle_time = 3.0                  # s
    window = [0.02, 80.0]              # s: ref_max_*_diff_window cover t0 <= t <= t1 ([t0]:
                                       # to the end; default [0.02], after the start-up)
    force = ["plant.F_n"]
    position = ["plant.x_D", "plant.y_D", "plant.z_D"]
    compare = []                       # more signals compared with the reference, one by one
    order_metric = "ref_max_force_diff"
    power_bonds = [{effort = "plant.u1", flow = "plant.dq1", displacement = "plant.q1"}]
    [verdict]                          # a run is stable if it finished within these bounds
    max_abs = 1e6                      # every output
    bounds = {"plant.F_n" = 1000.0}    # fnmatch pattern -> largest allowed |value|
    growth = []                        # outputs whose amplitude must not grow (last vs first window)
    growth_window = 0.25               # fraction of the run's time in each window
    growth_tol = 0.02                  # relative growth tolerated
    [stability]                        # bisection for the largest stable step (or the key
    enabled = true                     # stability = true alone, with the defaults below)
    lo = 1e-4                          # s (default: the smallest step of the grid)
    hi = 5e-2                          # s (default: the largest)
    rel_tol = 0.01
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass, field, fields, replace
from fractions import Fraction
from pathlib import Path
from typing import Any, Callable, Mapping

from orchestration.cosim.grid import parse_step
from orchestration.cosim.plan import Extrapolation, Scheme
from orchestration.errors import InputError, UsageError
from orchestration.study.kinds import StudyKind, kind_ref, load_kind

__all__ = [
    "StudyConfig",
    "MetricSpec",
    "VerdictSpec",
    "load_config",
    "geometric_steps",
    "parse_step_list",
    "parse_step_range",
    "parse_param",
    "GENERIC_METRICS",
    "DEFAULT_STEP_RANGE",
    "DEFAULT_WINDOW",
]

DEFAULT_STEP_RANGE = (1e-4, 5e-2, 10)  # s, s, count: about a factor 2 between neighbours
#: the most communication steps a study sweeps (explicit, or the count of a step range)
MAX_STEPS = 10_000
#: the most runs a study holds (steps x schemes x extrapolation orders x parameter sets), checked
#: before the sweep is expanded
MAX_RUNS = 1_000_000
#: the post-transient window of the reference differences, s: after the first contact's ~20 ms
DEFAULT_WINDOW = (0.02,)

#: a system without a kind: no tracking metrics; reference differences over the connection
#: sources
GENERIC_METRICS = {
    "kind": "generic",
    "settle_time": 0.0,
    "force": [],
    "position": [],
    "compare": None,
    "order_metric": "ref_max_output_diff",
    "power_bonds": [],
    "plot_signals": None,
}


def _usage(message: str) -> Exception:
    return UsageError(message)


@dataclass
class MetricSpec:
    """Which signals the metrics of a run use.

    Attributes
    ----------
    kind : str
        "generic": only FMI-generic metrics; the name of a study kind
        (:class:`orchestration.study.kinds.StudyKind`, e.g. "paper"): also that kind's own
        metrics (for the paper: the robot's tracking metrics).
    settle_time : float
        Start of the tracking metrics' window, s (default 3 s for the paper system).
    force, position : list of str
        Outputs whose difference from the reference gives ``ref_*_force_diff`` (N; several
        signals: the largest) and ``ref_*_position_diff`` (m; several signals: the Euclidean
        distance, e.g. of the end-effector coordinates).
    compare : list of str or None
        Outputs also compared one by one (``ref_max_diff.<signal>``); None: every connection
        source for a generic system.
    order_metric : str
        The row field whose ratio between neighbouring steps gives the observed order.
    power_bonds : list of dict
        ``{"effort": input, "flow": output, "displacement": output (optional)}``: the connected
        input carrying an effort (force, torque) and the receiver's output of the conjugate flow
        (velocity, rate); ``displacement`` is its integral, used instead of the trapezoidal
        integral of the flow when given.
    plot_signals : list of str or None
        Outputs kept (decimated) for the report's overlays; None: all.
    window : list of float
        ``[t0, t1]`` or ``[t0]`` (to the end), s: the interval of the post-transient reference
        differences ``ref_max_force_diff_window`` and ``ref_max_position_diff_window`` (default
        :data:`DEFAULT_WINDOW`: after the start-up transient of the first contact, ~20 ms).
    """

    kind: str = "generic"
    settle_time: float = 0.0
    force: list[str] = field(default_factory=list)
    position: list[str] = field(default_factory=list)
    compare: list[str] | None = None
    order_metric: str = "ref_max_output_diff"
    power_bonds: list[dict] = field(default_factory=list)
    plot_signals: list[str] | None = None
    window: list[float] = field(default_factory=lambda: list(DEFAULT_WINDOW))

    @classmethod
    def from_dict(
        cls, base: Mapping, overrides: Mapping | None, kinds: tuple[str, ...] = ("generic",)
    ) -> "MetricSpec":
        """``base`` with ``overrides`` (``metrics.*`` keys); ``kinds``: the allowed ``kind``."""
        d = {"window": list(DEFAULT_WINDOW), **dict(base)}
        for k, v in (overrides or {}).items():
            if k not in d:
                raise _usage(f"unknown key 'metrics.{k}' (known: {', '.join(sorted(d))})")
            d[k] = v
        if d["kind"] not in kinds:
            allowed = " or ".join(f"'{k}'" for k in kinds)
            raise _usage(f"metrics.kind '{d['kind']}' must be {allowed}")
        try:
            if isinstance(d["settle_time"], bool):
                raise TypeError
            d["settle_time"] = float(d["settle_time"])
        except (TypeError, ValueError):
            raise _usage(f"metrics.settle_time {d['settle_time']!r} is not a number") from None
        _check_metric_types(d)
        d["window"] = _window(d["window"])
        for bond in d["power_bonds"]:
            if (
                not isinstance(bond, Mapping)
                or not {"effort", "flow"} <= set(bond)
                or set(bond) - {"effort", "flow", "displacement"}
                or not all(isinstance(x, str) for x in bond.values())
            ):
                raise _usage(
                    f"power bond {bond!r} needs 'effort' and 'flow' (and optionally 'displacement'), "
                    f"each an 'instance.variable' name"
                )
        return cls(**d)


def _check_metric_types(d: dict) -> None:
    """The ``metrics.*`` values of the right types: lists of signal names (``compare`` and
    ``plot_signals`` also None), ``order_metric`` and ``kind`` names, ``power_bonds`` a list."""
    for key in ("force", "position", "compare", "plot_signals"):
        v = d[key]
        if v is None and key in ("compare", "plot_signals"):
            continue
        if not isinstance(v, (list, tuple)) or not all(isinstance(x, str) for x in v):
            raise _usage(f"metrics.{key} {v!r} must be a list of 'instance.variable' names")
    for key in ("kind", "order_metric"):
        if not isinstance(d[key], str):
            raise _usage(f"metrics.{key} {d[key]!r} must be a name (a string)")
    if not isinstance(d["power_bonds"], (list, tuple)):
        raise _usage(f"metrics.power_bonds {d['power_bonds']!r} must be a list of tables")


def _window(value) -> list[float]:
    """``metrics.window``: [t0] or [t0, t1], s, finite, 0 <= t0 < t1."""
    try:
        w = [float(v) for v in value]
    except (TypeError, ValueError):
        w = []
    ok = len(w) in (1, 2) and all(math.isfinite(v) for v in w) and w[0] >= 0
    if not ok or (len(w) == 2 and w[1] <= w[0]):
        raise _usage(f"metrics.window {value!r} must be [t0] or [t0, t1] in s, 0 <= t0 < t1")
    return w


def _bounds(v) -> dict[str, float]:
    if not isinstance(v, Mapping) or any(isinstance(b, bool) for b in v.values()):
        raise TypeError("not a table of numbers")
    return {str(p): float(b) for p, b in v.items()}


def _names(v) -> list[str]:
    if not isinstance(v, (list, tuple)) or not all(isinstance(s, str) for s in v):
        raise TypeError("not a list of names")
    return list(v)


@dataclass
class VerdictSpec:
    """When a run counts as stable (:func:`orchestration.study.stability.study_verdict`): it
    finished, every Real output stayed finite, below ``max_abs`` and below its ``bounds`` (fnmatch
    pattern -> largest |value|), and the outputs in ``growth`` did not grow: the amplitude
    (max - min)/2 in the last ``growth_window`` of the run's time (fraction, default 0.25) is at
    most (1 + ``growth_tol``) (default 0.02) times that in the first one. Each field's
    ``convert`` (metadata) reads a ``verdict.*`` key."""

    max_abs: float = field(default=1e6, metadata={"convert": float})
    bounds: dict[str, float] = field(default_factory=dict, metadata={"convert": _bounds})
    growth: list[str] = field(default_factory=list, metadata={"convert": _names})
    growth_window: float = field(default=0.25, metadata={"convert": float})
    growth_tol: float = field(default=0.02, metadata={"convert": float})

    @classmethod
    def from_dict(cls, d: Mapping | None, defaults: Mapping | None = None) -> "VerdictSpec":
        """The defaults (a kind's ``verdict_defaults``) with the ``verdict.*`` keys of ``d``."""
        known = {f.name: f.metadata["convert"] for f in fields(cls)}
        out = cls()
        for k, v in list((defaults or {}).items()) + list((d or {}).items()):
            if k not in known:
                raise _usage(f"unknown key 'verdict.{k}' (known: {', '.join(sorted(known))})")
            try:
                setattr(out, k, known[k](v))
            except (TypeError, ValueError):
                raise _usage(f"verdict.{k} {v!r} is not of the right type") from None
        if not 0 < out.growth_window <= 0.5 or not out.growth_tol >= 0:
            raise _usage(
                f"verdict.growth_window {out.growth_window!r} must be in (0, 0.5] and "
                f"growth_tol {out.growth_tol!r} >= 0"
            )
        return out


# ---------------------------------------------------------------------- the schema's keys
# Each key of a study file (and each command-line flag, by the same name) is read by one parser
# ``(value, config, base folder) -> {field: value}``, attached to its field of StudyConfig as
# metadata; StudyConfig.update is the one validator that applies them.
Parser = Callable[[Any, "StudyConfig", "Path | None"], dict]


def _key(name: str, parse: Parser) -> dict:
    return {"key": name, "parse": parse}


def _comma_list(value) -> list:
    if isinstance(value, str):
        return value.split(",")
    return list(value) if isinstance(value, (list, tuple)) else [value]


def _parse_steps(value, cfg, base) -> dict:
    return {"steps": parse_step_list(value)}


def _parse_step_range(value, cfg, base) -> dict:
    return {"step_range": parse_step_range(value), "steps": None}


def _distinct(values) -> list:
    """``values`` without repetitions (by value: 0 and 0.0 are one), in their first order."""
    seen: dict = {}
    for v in values:
        seen.setdefault((isinstance(v, bool), v), v)  # True is no 1
    return list(seen.values())


def _parse_schemes(value, cfg, base) -> dict:
    items = _comma_list(value)
    if not all(isinstance(s, str) for s in items):
        raise _usage(f"schemes {value!r} must be scheme names (jacobi, gauss-seidel)")
    try:
        schemes = [Scheme.parse(s.strip()).value for s in items if s.strip()]
    except InputError as exc:
        raise _usage(f"--schemes: {exc}") from None
    if not schemes:
        raise _usage("--schemes is empty")
    return {"schemes": _distinct(schemes)}


def _parse_extrapolation(value, cfg, base) -> dict:
    items = [str(k).strip() for k in _comma_list(value) if str(k).strip()]
    try:
        orders = [int(Extrapolation(int(k))) for k in items]
    except ValueError:
        raise _usage(f"--extrapolation {value!r}: orders must be 0, 1 or 2") from None
    if not orders:
        raise _usage("--extrapolation is empty")
    return {"extrapolations": _distinct(orders)}


def _parse_params(value, cfg, base) -> dict:
    items = _param_items(value)
    params = dict(cfg.params)
    for k, vals in items:
        vals = list(vals) if isinstance(vals, (list, tuple)) else [vals]
        if "." not in str(k) or not vals:
            raise _usage(f"parameter '{k}' must be instance.variable with at least one value")
        for v in vals:
            if not isinstance(v, (str, int, float)):
                raise _usage(f"parameter '{k}': value {v!r} must be a number, boolean or string")
        params[str(k)] = _distinct(vals)
    return {"params": params}


def _param_items(value) -> list[tuple]:
    """(name, values) of a ``params`` table or of ``--param`` items, none named twice."""
    if isinstance(value, Mapping):
        items = list(value.items())
    elif isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value):
        items = [parse_param(v) for v in value]
    else:
        raise _usage(
            f"params {value!r} must be a table of instance.variable = [values] (or "
            f"--param instance.variable=V1,V2,...)"
        )
    keys = [str(k) for k, _ in items]
    twice = [k for i, k in enumerate(keys) if k in keys[:i]]
    if twice:
        raise _usage(f"parameter '{twice[0]}' is swept twice: give all its values at once")
    return items


def _positive(name: str, label: str, finite: bool = True, unit: str = " s") -> Parser:
    """A parser of a number > 0 (and finite if ``finite``), in ``unit``."""

    def parse(value, cfg, base) -> dict:
        try:
            x = math.nan if isinstance(value, bool) else float(value)
        except (TypeError, ValueError):
            x = math.nan
        if not (x > 0 and (math.isfinite(x) or not finite)):
            raise _usage(f"{label} {value!r} must be {'finite and ' if finite else ''}> 0{unit}")
        return {name: x}

    return parse


def _number(name: str) -> Parser:
    def parse(value, cfg, base) -> dict:
        try:
            if isinstance(value, bool):
                raise TypeError
            return {name: float(value)}
        except (TypeError, ValueError):
            raise _usage(f"{name} {value!r} is not a number") from None

    return parse


def _choice(name: str, label: str, choices: tuple[str, ...]) -> Parser:
    def parse(value, cfg, base) -> dict:
        if value not in choices:
            raise _usage(f"{label} '{value}' must be {' or '.join(repr(c) for c in choices)}")
        return {name: value}

    return parse


def _parse_workers(value, cfg, base) -> dict:
    try:
        n = int(value) if isinstance(value, (int, str)) and not isinstance(value, bool) else 0
    except (TypeError, ValueError):
        n = 0
    if n < 1:
        raise _usage(f"--workers {value!r} must be an integer >= 1")
    return {"workers": n}


def _parse_scheduler(value, cfg, base) -> dict:
    if not str(value).startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        raise _usage(f"--scheduler '{value}' must be an address like tcp://host:port")
    return {"scheduler": str(value)}


def _path(name: str) -> Parser:
    """A path, relative to the study file's folder (``base``) unless absolute."""

    def parse(value, cfg, base) -> dict:
        if not isinstance(value, (str, Path)) or not str(value).strip():
            raise _usage(f"{name} {value!r} must be a path (a string)")
        p = Path(value)
        return {name: p if p.is_absolute() or base is None else base / p}

    return parse


def _parse_stability(value, cfg, base) -> dict:
    if not isinstance(value, Mapping):
        if not isinstance(value, bool):
            raise _usage(f"stability {value!r} must be true, false or a table")
        return {"stability": value}
    unknown = sorted(set(value) - {"lo", "hi", "rel_tol", "enabled"})
    if unknown:
        raise _usage(f"unknown key 'stability.{unknown[0]}' (known: enabled, hi, lo, rel_tol)")
    if not isinstance(value.get("enabled", True), bool):
        raise _usage(f"stability.enabled {value['enabled']!r} must be true or false")
    out = {"stability": value.get("enabled", True)}
    for key in ("lo", "hi", "rel_tol"):
        if value.get(key) is not None:
            unit = "" if key == "rel_tol" else " s"
            check = _positive(f"stability_{key}", f"stability.{key}", unit=unit)
            out.update(check(value[key], cfg, base))
    return out


def _overrides(name: str) -> Parser:
    """A table merged into the overrides ``name`` (checked by validate against its spec)."""

    def parse(value, cfg, base) -> dict:
        if not isinstance(value, Mapping):
            raise _usage(f"'{name.partition('_')[0]}' must be a table/object")
        return {name: {**getattr(cfg, name), **value}}

    return parse


def _parse_kind(value, cfg, base) -> dict:
    if not isinstance(value, (str, StudyKind)):
        raise _usage(f"kind {value!r} must be a dotted path module:ATTRIBUTE")
    return {"kind": value}


def _parse_str(name: str) -> Parser:
    return lambda value, cfg, base: {name: str(value)}


def parse_step_list(text: "str | list") -> list[Fraction]:
    """``"0.001,1/500"`` or a list -> exact steps (s), at most :data:`MAX_STEPS`."""
    items = [s for s in _comma_list(text) if str(s).strip()]
    if not items:
        raise _usage("--steps is empty: give at least one step, e.g. --steps 0.001,0.002")
    if len(items) > MAX_STEPS:
        raise _usage(f"--steps: {len(items)} steps, more than the {MAX_STEPS} a study sweeps")
    out = []
    for s in items:
        if isinstance(s, bool) or not isinstance(s, (str, int, float)):
            raise _usage(f"--steps: {s!r} is not a step (a number or a fraction p/q, s)")
        try:
            out.append(parse_step(s.strip() if isinstance(s, str) else s))
        except InputError as exc:
            raise _usage(f"--steps: {exc}") from None
    return out


def parse_step_range(text: "str | list") -> tuple[float, float, int]:
    """``"LO:HI:N"`` or ``[lo, hi, n]`` -> (lo s, hi s, n >= 1); an empty or inverted range is an
    error."""
    parts = text.split(":") if isinstance(text, str) else _comma_list(text)
    if len(parts) != 3:
        raise _usage(f"--step-range '{text}' must be LO:HI:N (s, s, count), e.g. 1e-4:5e-2:10")
    try:
        lo, hi = float(parts[0]), float(parts[1])
        n = int(str(parts[2]).strip())
    except (TypeError, ValueError):
        raise _usage(
            f"--step-range '{text}' must be LO:HI:N with numbers LO, HI and an integer N"
        ) from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo > 0):
        raise _usage(f"--step-range '{text}': LO and HI must be finite and > 0")
    if hi < lo:
        raise _usage(f"--step-range '{text}' is inverted: HI = {hi:g} s < LO = {lo:g} s")
    if n < 1 or (n == 1 and hi != lo):
        raise _usage(f"--step-range '{text}' is empty: N = {n} steps (need N >= 2 for LO < HI)")
    if n > MAX_STEPS:
        raise _usage(
            f"--step-range '{text}': N = {n} steps, more than the {MAX_STEPS} a study sweeps"
        )
    return lo, hi, n


#: preferred step mantissas (a geometric series of ratio about 1.26 with exact decimals; its
#: doublings 1, 2, 4, 8 and 1.25, 2.5, 5 stay in it)
PREFERRED = (
    Fraction(1),
    Fraction(5, 4),
    Fraction(8, 5),
    Fraction(2),
    Fraction(5, 2),
    Fraction(16, 5),
    Fraction(4),
    Fraction(5),
    Fraction(32, 5),
    Fraction(8),
)


def _fits(span: Fraction, h: Fraction) -> bool:
    return (span / h).denominator == 1


def _snap(target: float, span: Fraction, lo_f: float, hi_f: float) -> Fraction | None:
    """The fitting step in [lo_f, hi_f] nearest ``target`` (see :func:`geometric_steps`)."""

    def distance(h: Fraction) -> float:
        return abs(math.log(float(h) / target))

    e = math.floor(math.log10(target))
    nice = [m * Fraction(10) ** k for k in (e - 1, e, e + 1) for m in PREFERRED]
    nice = [
        h
        for h in nice
        if lo_f <= float(h) <= hi_f and _fits(span, h) and distance(h) < math.log(1.12)
    ]
    if nice:
        return min(nice, key=distance)
    N = max(1, round(float(span) / target))
    cands = [span / m for m in (N - 1, N, N + 1) if m >= 1 and lo_f <= float(span / m) <= hi_f]
    return min(cands, key=distance) if cands else None


def geometric_steps(start: float, stop: float, lo: float, hi: float, n: int) -> list[Fraction]:
    """``n`` steps spaced geometrically from ``lo`` to ``hi`` (s), each snapped to a step that fits
    the interval exactly: the nearest preferred number (mantissa in :data:`PREFERRED` times a
    power of ten, e.g. 1e-4, 2e-4, 4e-4, 8e-4, 1.6e-3 s) within 12 % if one fits, else the nearest
    (stop - start)/N; duplicates merged, ascending.

    Raises a usage error if no fitting step lies in [lo, hi] (e.g. lo > stop - start).
    """
    span = Fraction(repr(float(stop))) - Fraction(repr(float(start)))
    if span <= 0:
        raise _usage(f"stop time {stop!r} s must be after the start time {start!r} s")
    lo_f, hi_f = lo * (1 - 1e-12), hi * (1 + 1e-12)
    targets = [lo if n == 1 else lo * (hi / lo) ** (i / (n - 1)) for i in range(n)]
    out = {h for h in (_snap(t, span, lo_f, hi_f) for t in targets) if h is not None}
    if not out:
        raise _usage(
            f"no communication step between {lo:g} s and {hi:g} s fits the interval "
            f"{start!r} .. {stop!r} s"
        )
    return sorted(out)


def parse_param(text: str) -> tuple[str, list]:
    """``"controller.w_delta=0,5000"`` -> ("controller.w_delta", [0.0, 5000.0]); values that are
    not numbers stay strings (the FMU's model description decides)."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or "." not in key or not values.strip():
        raise _usage(f"--param '{text}' must be instance.variable=V1,V2,...")
    out: list[int | float | str] = []
    for v in values.split(","):
        v = v.strip()
        if not v:
            raise _usage(f"--param '{text}' has an empty value")
        try:
            f = float(v)
            out.append(int(f) if f.is_integer() and "." not in v and "e" not in v.lower() else f)
        except ValueError:
            out.append(v)
    return key, out


@dataclass
class StudyConfig:
    """A step-size study (see the module docstring for the meaning of each field).

    Attributes
    ----------
    steps : list of Fraction or None
        Explicit communication steps, s; None: the geometric ``step_range``.
    step_range : (float, float, int)
        Geometric grid: smallest step (s), largest step (s), count (default 1e-4, 5e-2, 10).
    schemes : list of str
        Coupling schemes (default both).
    extrapolations : list of int
        Input extrapolation orders (default 0 and 1).
    params : dict
        ``"instance.variable" -> list of values``; the study crosses all of them.
    stop_time : float or None
        End time, s (default: the system's, else the FMUs' default experiment).
    reference : "monolithic" or "finest"
        What the runs are compared with (default: the kind's, else finest).
    workers : int
        Local worker processes (default: ``os.cpu_count()``).
    scheduler : str or None
        Dask scheduler address ``tcp://host:port``; None: local processes.
    output : Path
        Study folder (default ``study``).
    stability : bool
        Find the largest stable step per scheme, order and parameter set by bisection.
    stability_lo, stability_hi : float or None
        Bisection bracket, s (default: the smallest and largest step of the grid).
    stability_rel_tol : float
        Relative width of the final bracket (default 0.01).
    system : Path or None
        A system file (TOML, JSON or SSP); it wins over ``kind``.
    kind : StudyKind, str or None
        A system with code of its own (:mod:`orchestration.study.kinds`), or its dotted path
        ``"module:ATTRIBUTE"``; studied when no ``system`` file is given.
    fmu_dir : Path
        Folder of the kind's FMUs (default ``fmus``).
    preset : str
        Parameter preset of the kind (default "default").
    timeout : float or None
        Wall-time limit per run, s (None: derived from the runs finished so far, see
        :class:`orchestration.study.runner.AutoTimeout`); a run that exceeds it is failed with
        reason "timeout" (and not cached).
    reference_interval : float
        Output interval of the monolithic reference, s (default 1e-3).
    reference_rtol : float
        Relative tolerance of the monolithic reference (default 1e-8).
    metrics : MetricSpec
    verdict : VerdictSpec
    """

    steps: list[Fraction] | None = field(default=None, metadata=_key("steps", _parse_steps))
    step_range: tuple[float, float, int] = field(
        default=DEFAULT_STEP_RANGE, metadata=_key("step_range", _parse_step_range)
    )
    schemes: list[str] = field(
        default_factory=lambda: ["jacobi", "gauss-seidel"],
        metadata=_key("schemes", _parse_schemes),
    )
    extrapolations: list[int] = field(
        default_factory=lambda: [0, 1], metadata=_key("extrapolation", _parse_extrapolation)
    )
    params: dict[str, list] = field(default_factory=dict, metadata=_key("params", _parse_params))
    stop_time: float | None = field(
        default=None, metadata=_key("stop_time", _positive("stop_time", "--stop-time"))
    )
    reference: str | None = field(
        default=None,
        metadata=_key("reference", _choice("reference", "--reference", ("monolithic", "finest"))),
    )
    workers: int = field(
        default_factory=lambda: os.cpu_count() or 1, metadata=_key("workers", _parse_workers)
    )
    scheduler: str | None = field(default=None, metadata=_key("scheduler", _parse_scheduler))
    output: Path = field(default=Path("study"), metadata=_key("output", _path("output")))
    stability: bool = field(default=False, metadata=_key("stability", _parse_stability))
    stability_lo: float | None = None
    stability_hi: float | None = None
    stability_rel_tol: float = 0.01
    system: Path | None = field(default=None, metadata=_key("system", _path("system")))
    kind: StudyKind | str | None = field(default=None, metadata=_key("kind", _parse_kind))
    fmu_dir: Path = field(default=Path("fmus"), metadata=_key("fmu_dir", _path("fmu_dir")))
    preset: str = field(default="default", metadata=_key("preset", _parse_str("preset")))
    timeout: float | None = field(
        default=None, metadata=_key("timeout", _positive("timeout", "--timeout", finite=False))
    )
    reference_interval: float = field(
        default=1e-3,
        metadata=_key("reference_interval", _positive("reference_interval", "reference_interval")),
    )
    reference_rtol: float = field(
        default=1e-8, metadata=_key("reference_rtol", _number("reference_rtol"))
    )
    metric_overrides: dict = field(
        default_factory=dict, metadata=_key("metrics", _overrides("metric_overrides"))
    )
    verdict_overrides: dict = field(
        default_factory=dict, metadata=_key("verdict", _overrides("verdict_overrides"))
    )
    # filled by validate()
    resolved_steps: list[Fraction] = field(default_factory=list)
    metrics: MetricSpec | None = None
    verdict: VerdictSpec | None = None
    start_time: float = 0.0

    # ------------------------------------------------------------------ sources
    @classmethod
    def from_dict(
        cls, data: Mapping, base: Path | None = None, origin: str = "study"
    ) -> "StudyConfig":
        """A configuration from a file's mapping; paths are relative to ``base``."""
        if not isinstance(data, Mapping):
            raise _usage(f"{origin}: the top level must be a table/object")
        unknown = sorted(set(data) - set(SCHEMA))
        if unknown:
            raise _usage(
                f"{origin}: unknown key '{unknown[0]}' (known: {', '.join(sorted(SCHEMA))})"
            )
        cfg = cls()
        cfg.update(data, base)
        return cfg

    def update(self, data: Mapping, base: Path | None = None) -> None:
        """Apply the keys of ``data`` (file keys or flag values, see :data:`SCHEMA`; None values
        are ignored), each checked by its parser."""
        for key, value in data.items():
            if value is None:
                continue
            parse = SCHEMA.get(key)
            if parse is None:
                raise _usage(f"unknown study key '{key}'")
            for name, v in parse(value, self, base).items():
                setattr(self, name, v)

    def resolved_stop_time(self) -> float:
        """The stop time, s, that :meth:`validate` resolved (the system's if none was given)."""
        assert self.stop_time is not None, "StudyConfig.validate() resolves the stop time"
        return self.stop_time

    # ------------------------------------------------------------------ checks
    def study_kind(self) -> StudyKind | None:
        """The kind that builds the system (None for a ``system`` file)."""
        if self.system is not None:
            return None
        kind = load_kind(self.kind)
        if kind is None:
            raise _usage("no system to study: give a system file (--system FILE) or a study kind")
        return kind

    def build_system(self, params: Mapping[str, Any], fmu_dir: Path | None = None):
        """The :class:`orchestration.system.model.System` of one parameter combination."""
        kind = self.study_kind()
        if kind is not None:
            return kind.build_system(params, Path(fmu_dir or self.fmu_dir), self.preset)
        system = self._system_file()
        system = replace(
            system,
            instances=[replace(i, parameters=dict(i.parameters)) for i in system.instances],
            connections=list(system.connections),
            error_signals=list(system.error_signals),
        )
        for k, v in params.items():
            system.set(k, v)
        return system

    def _system_file(self):
        """The system of the ``system`` file, read once (an SSP is unpacked once)."""
        from orchestration.system.files import load_system_file

        key = str(self.system)
        loaded = getattr(self, "_loaded", None)
        if loaded is None or loaded[0] != key:
            loaded = self._loaded = (key, load_system_file(self.system))
        return loaded[1]

    def param_sets(self) -> list[dict[str, Any]]:
        """Every combination of the swept parameter values (one empty dict if none)."""
        keys = list(self.params)
        return [dict(zip(keys, combo)) for combo in itertools.product(*self.params.values())]

    def run_count(self) -> int:
        """The runs of the sweep (steps x schemes x orders x parameter sets), counted without
        expanding it (the steps: the resolved ones, else the explicit or the range's count)."""
        steps = len(self.resolved_steps or self.steps or []) or self.step_range[2]
        n = steps * len(self.schemes) * len(self.extrapolations)
        return n * math.prod(len(v) for v in self.params.values())

    def local_workers(self) -> int:
        """The local worker processes a study starts: ``workers``, at most one per run."""
        return max(1, min(self.workers, self.run_count()))

    def _check_size(self) -> None:
        """At most :data:`MAX_RUNS` runs, checked before the sweep is expanded."""
        n = self.run_count()
        if n > MAX_RUNS:
            counts = [len(self.resolved_steps or self.steps or []) or self.step_range[2]]
            counts += [len(self.schemes), len(self.extrapolations)]
            counts += [len(v) for v in self.params.values()]
            raise _usage(
                f"the study sweeps {n} runs ({' x '.join(map(str, counts))}: steps, schemes, "
                f"extrapolation orders, parameter values), more than the {MAX_RUNS} a study "
                f"holds: sweep fewer values"
            )

    def _check_param_sets(self):
        """The system of the first parameter set, resolved; every other value of each swept
        parameter checked once (with the first values of the others) against its model
        descriptions, not every combination: a value's check does not depend on the others."""
        from orchestration.fmi.types import check_value

        first = {k: v[0] for k, v in self.params.items()}
        r0 = self.build_system(first).resolve()
        by_kind = self.study_kind() is not None  # a kind may derive other values from one
        for k, values in self.params.items():
            inst, var = k.split(".", 1)
            for v in values[1:]:
                if by_kind:
                    self.build_system(dict(first, **{k: v})).resolve(known=r0)
                else:  # a system file's set changes this value only
                    check_value(k, r0.infos[inst].variables[var], v)
        return r0

    def validate(self) -> "StudyConfig":
        """Resolve steps, stop time, metrics and verdict, and check every parameter value against
        the FMUs' model descriptions (nothing runs). Returns self."""
        kind = self.study_kind()
        self._resolve_reference(kind)
        if self.system is not None and not Path(self.system).is_file():
            raise _usage(f"system file '{self.system}' does not exist")
        self._check_size()
        r0 = self._check_param_sets()
        if self.stop_time is None:
            self.stop_time = r0.stop_time()
        self.start_time = r0.start_time()
        self.resolved_steps = self._resolve_steps(self.stop_time)
        base = kind.metric_defaults if kind else GENERIC_METRICS
        names = ("generic", kind.name) if kind else ("generic",)
        self.metrics = MetricSpec.from_dict(base, self.metric_overrides, names)
        self.verdict = VerdictSpec.from_dict(
            self.verdict_overrides, kind.verdict_defaults if kind else None
        )
        _check_signals(r0, self.metrics, self.verdict)
        if self.stability:
            self._resolve_stability()
        return self

    def _resolve_reference(self, kind: StudyKind | None) -> None:
        if self.reference is None:
            self.reference = kind.default_reference if kind else "finest"
        if self.reference == "monolithic" and (
            kind is None or kind.default_reference != "monolithic"
        ):
            raise _usage(
                "--reference monolithic needs a system with a monolithic model of its own (a study "
                "kind such as the paper system): use --reference finest"
            )

    def _resolve_steps(self, stop_time: float) -> list[Fraction]:
        if self.steps is None:
            lo, hi, n = self.step_range
            return geometric_steps(self.start_time, stop_time, lo, hi, n)
        from orchestration.cosim.grid import time_grid

        steps = sorted(set(self.steps))
        for h in steps:
            try:
                time_grid(self.start_time, stop_time, h, {})
            except InputError as exc:
                raise _usage(f"--steps: {exc}") from None
        return steps

    def _resolve_stability(self) -> None:
        steps = self.resolved_steps
        lo = float(self.stability_lo) if self.stability_lo is not None else float(steps[0])
        hi = float(self.stability_hi) if self.stability_hi is not None else float(steps[-1])
        if not (0 < lo < hi):
            raise _usage(f"stability bracket {lo:g} .. {hi:g} s is empty or inverted")
        self.stability_lo, self.stability_hi = lo, hi

    # ------------------------------------------------------------------ output
    def to_dict(self) -> dict:
        """The resolved configuration (JSON-ready; ``load_config`` reads it back from
        ``config.json`` in the study folder): its paths relative to that folder (``output`` is
        ".", the FMUs ``../fmus``), so the folder reruns from its cache where it is, moved or
        copied with what it refers to."""
        folder = Path(self.output).resolve()

        def rel(p) -> str:
            return os.path.relpath(Path(p).resolve(), folder)

        d = {
            "steps": [str(h) for h in (self.resolved_steps or self.steps or [])],
            "schemes": list(self.schemes),
            "extrapolation": list(self.extrapolations),
            "params": {k: list(v) for k, v in self.params.items()},
            "stop_time": self.stop_time,
            "reference": self.reference,
            "workers": self.workers,
            "scheduler": self.scheduler,
            "output": ".",
            "stability": {
                "enabled": self.stability,
                "lo": self.stability_lo,
                "hi": self.stability_hi,
                "rel_tol": self.stability_rel_tol,
            },
            "system": None if self.system is None else rel(self.system),
            "fmu_dir": rel(self.fmu_dir),
            "preset": self.preset,
            "timeout": self.timeout,
            "reference_interval": self.reference_interval,
            "reference_rtol": self.reference_rtol,
        }
        if self.system is None and self.kind is not None:
            d["kind"] = kind_ref(self.kind)
        if self.metrics is not None:
            d["metrics"] = dict(vars(self.metrics))
        if self.verdict is not None:
            d["verdict"] = dict(vars(self.verdict))
        return d


#: key of a study file (or flag) -> its parser: the schema, from StudyConfig's field metadata
SCHEMA: dict[str, Parser] = {
    f.metadata["key"]: f.metadata["parse"] for f in fields(StudyConfig) if "key" in f.metadata
}


def _check_signals(r0, m: MetricSpec, verdict: VerdictSpec) -> None:
    """Every metric signal is a Real output, every power bond's effort a connected input."""
    outputs = {f"{n}.{o}" for n, i in r0.infos.items() for o in i.outputs()}
    real = m.force + m.position + list(m.compare or []) + verdict.growth
    for name in real + list(m.plot_signals or []):
        if name not in outputs:
            raise _usage(f"metric signal '{name}' is not an output of the system")
    for name in real:
        inst, var = name.split(".", 1)
        typ = r0.infos[inst].variables[var].type
        if typ != "Real":
            raise _usage(
                f"metric signal '{name}' is {typ}: metrics are computed on Real signals only"
            )
    _check_bonds(r0, m.power_bonds, outputs)


def _check_bonds(r0, bonds: list[dict], outputs: set[str]) -> None:
    inputs = {f"{n}.{v}" for n, i in r0.infos.items() for v in i.inputs()}
    targets = {f"{ti}.{tv}" for _, _, ti, tv in r0.connections}
    for bond in bonds:
        if bond["effort"] not in targets:
            raise _usage(
                f"power bond effort '{bond['effort']}' is not a connected input"
                + ("" if bond["effort"] in inputs else " (no such input)")
            )
        for k in ("flow", "displacement"):
            if k in bond and bond[k] not in outputs:
                raise _usage(f"power bond {k} '{bond[k]}' is not an output of the system")


def load_config(path: str | Path) -> StudyConfig:
    """Read a study from a TOML (``.toml``) or JSON (``.json``) file."""
    from orchestration.system.files import read_toml_or_json

    p = Path(path)
    data = read_toml_or_json(p, "study file", _usage)
    if not isinstance(data, dict):
        raise _usage(f"study file '{p}': the top level must be a table/object")
    data = {k: v for k, v in data.items() if v is not None}
    return StudyConfig.from_dict(data, p.parent, str(p))
