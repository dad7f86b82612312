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
    stability = true                   # bisection for the largest stable step
    system = "my_system.toml"          # another system (.toml, .json, .ssp; relative to this file)
    fmu_dir = "fmus"                   # the paper FMUs (built if missing or stale)
    preset = "default"
    timeout = 3600                     # s per run (default: derived, see runner.AutoTimeout)
    [params]
    "controller.w_delta" = [0, 5000, 10000, 20000]
    [metrics]                          # signals of the tracking and reference metrics
    settle_time = 3.0                  # s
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
    [stability]
    lo = 1e-4                          # s (default: the smallest step of the grid)
    hi = 5e-2                          # s (default: the largest)
    rel_tol = 0.01
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any, Mapping

from orchestration.cosim.grid import parse_step
from orchestration.cosim.plan import Extrapolation, Scheme
from orchestration.errors import InputError

__all__ = [
    "StudyConfig",
    "MetricSpec",
    "VerdictSpec",
    "load_config",
    "geometric_steps",
    "parse_step_list",
    "parse_step_range",
    "parse_param",
    "PAPER_METRICS",
    "DEFAULT_STEP_RANGE",
]

DEFAULT_STEP_RANGE = (1e-4, 5e-2, 10)  # s, s, count: about a factor 2 between neighbours

#: the paper system's metric set: tracking signals, reference signals, power bonds (joint torque
#: times joint rate: the controller's moments act on the plant's joints)
PAPER_METRICS = {
    "kind": "paper",
    "settle_time": 3.0,
    "force": ["plant.F_n"],
    "position": ["plant.x_D", "plant.y_D", "plant.z_D"],
    "compare": [],
    "order_metric": "ref_max_force_diff",
    "power_bonds": [
        {"effort": f"plant.u{i}", "flow": f"plant.dq{i}", "displacement": f"plant.q{i}"}
        for i in (1, 2, 3)
    ],
    "plot_signals": [
        "plant.F_n",
        "controller.F_d",
        "controller.delta",
        "controller.e_x",
        "controller.e_y",
        "plant.x_D",
        "plant.y_D",
        "plant.z_D",
        "plant.z_s",
        "controller.W_tau_norm",
        "controller.W_n_norm",
        "controller.u1",
        "controller.u2",
        "controller.u3",
    ],
}
#: any other system: no tracking metrics; reference differences over the connection sources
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

_TOP_KEYS = {
    "steps",
    "step_range",
    "schemes",
    "extrapolation",
    "stop_time",
    "reference",
    "workers",
    "scheduler",
    "output",
    "stability",
    "system",
    "fmu_dir",
    "preset",
    "timeout",
    "params",
    "metrics",
    "verdict",
    "reference_interval",
    "reference_rtol",
}


def _usage(message: str) -> Exception:
    from orchestration.errors import UsageError

    return UsageError(message)


@dataclass
class MetricSpec:
    """Which signals the metrics of a run use.

    Attributes
    ----------
    kind : "paper" or "generic"
        "paper" adds the robot's tracking metrics (force error F_d - F_n, tangential path error,
        normal deviation delta, weight norms, the defect's force drop), computed by
        :func:`orchestration.paper.metrics.scenario_metrics`; "generic" has only FMI-generic metrics.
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
    """

    kind: str = "generic"
    settle_time: float = 0.0
    force: list[str] = field(default_factory=list)
    position: list[str] = field(default_factory=list)
    compare: list[str] | None = None
    order_metric: str = "ref_max_output_diff"
    power_bonds: list[dict] = field(default_factory=list)
    plot_signals: list[str] | None = None

    @classmethod
    def from_dict(cls, base: Mapping, overrides: Mapping | None) -> "MetricSpec":
        d = dict(base)
        for k, v in (overrides or {}).items():
            if k not in d:
                raise _usage(f"unknown key 'metrics.{k}' (known: {', '.join(sorted(d))})")
            d[k] = v
        if d["kind"] not in ("paper", "generic"):
            raise _usage(f"metrics.kind '{d['kind']}' must be 'paper' or 'generic'")
        try:
            d["settle_time"] = float(d["settle_time"])
        except (TypeError, ValueError):
            raise _usage(f"metrics.settle_time {d['settle_time']!r} is not a number") from None
        for bond in d["power_bonds"]:
            if (
                not isinstance(bond, Mapping)
                or not {"effort", "flow"} <= set(bond)
                or set(bond) - {"effort", "flow", "displacement"}
            ):
                raise _usage(
                    f"power bond {bond!r} needs 'effort' and 'flow' (and optionally 'displacement')"
                )
        return cls(**d)


@dataclass
class VerdictSpec:
    """When a run counts as stable (:func:`orchestration.study.stability.study_verdict`): it
    finished, every Real output stayed finite, below ``max_abs`` and below its ``bounds`` (fnmatch
    pattern -> largest |value|), and the outputs in ``growth`` did not grow: the amplitude
    (max - min)/2 in the last ``growth_window`` of the run's time (fraction, default 0.25) is at
    most (1 + ``growth_tol``) (default 0.02) times that in the first one."""

    max_abs: float = 1e6
    bounds: dict[str, float] = field(default_factory=dict)
    growth: list[str] = field(default_factory=list)
    growth_window: float = 0.25
    growth_tol: float = 0.02

    @classmethod
    def from_dict(cls, d: Mapping | None, paper: bool) -> "VerdictSpec":
        out = cls(bounds={"plant.F_n": 1000.0} if paper else {})
        for k, v in (d or {}).items():
            if k == "max_abs":
                out.max_abs = float(v)
            elif k == "bounds":
                out.bounds = {str(p): float(b) for p, b in dict(v).items()}
            elif k == "growth":
                out.growth = [str(s) for s in v]
            elif k in ("growth_window", "growth_tol"):
                setattr(out, k, float(v))
            else:
                raise _usage(
                    f"unknown key 'verdict.{k}' (known: bounds, growth, growth_tol, "
                    f"growth_window, max_abs)"
                )
        if not 0 < out.growth_window <= 0.5 or not out.growth_tol >= 0:
            raise _usage(
                f"verdict.growth_window {out.growth_window!r} must be in (0, 0.5] and "
                f"growth_tol {out.growth_tol!r} >= 0"
            )
        return out


def parse_step_list(text: "str | list") -> list[Fraction]:
    """``"0.001,1/500"`` or a list -> exact steps (s)."""
    items = [
        s for s in (text.split(",") if isinstance(text, str) else list(text)) if str(s).strip()
    ]
    if not items:
        raise _usage("--steps is empty: give at least one step, e.g. --steps 0.001,0.002")
    out = []
    for s in items:
        try:
            out.append(parse_step(s.strip() if isinstance(s, str) else s))
        except InputError as exc:
            raise _usage(f"--steps: {exc}") from None
    return out


def parse_step_range(text: "str | list") -> tuple[float, float, int]:
    """``"LO:HI:N"`` or ``[lo, hi, n]`` -> (lo s, hi s, n >= 1); an empty or inverted range is an
    error."""
    parts = text.split(":") if isinstance(text, str) else list(text)
    if len(parts) != 3:
        raise _usage(f"--step-range '{text}' must be LO:HI:N (s, s, count), e.g. 1e-4:5e-2:10")
    try:
        lo, hi = float(parts[0]), float(parts[1])
        n = int(str(parts[2]).strip())
    except ValueError:
        raise _usage(
            f"--step-range '{text}' must be LO:HI:N with numbers LO, HI and an integer N"
        ) from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo > 0):
        raise _usage(f"--step-range '{text}': LO and HI must be finite and > 0")
    if hi < lo:
        raise _usage(f"--step-range '{text}' is inverted: HI = {hi:g} s < LO = {lo:g} s")
    if n < 1 or (n == 1 and hi != lo):
        raise _usage(f"--step-range '{text}' is empty: N = {n} steps (need N >= 2 for LO < HI)")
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
    out: set[Fraction] = set()
    for i in range(n):
        target = lo if n == 1 else lo * (hi / lo) ** (i / (n - 1))
        e = math.floor(math.log10(target))
        nice = [m * Fraction(10) ** k for k in (e - 1, e, e + 1) for m in PREFERRED]
        nice = [
            h
            for h in nice
            if lo_f <= float(h) <= hi_f
            and _fits(span, h)
            and abs(math.log(float(h) / target)) < math.log(1.12)
        ]
        if nice:
            out.add(min(nice, key=lambda h: abs(math.log(float(h) / target))))
            continue
        N = max(1, round(float(span) / target))
        cands = [span / m for m in (N - 1, N, N + 1) if m >= 1 and lo_f <= float(span / m) <= hi_f]
        if cands:
            out.add(min(cands, key=lambda h: abs(math.log(float(h) / target))))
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
    out = []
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


def _fraction_str(h: Fraction) -> str:
    return f"{h.numerator}/{h.denominator}" if h.denominator != 1 else str(h.numerator)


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
        What the runs are compared with (default monolithic for the paper system, else finest).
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
        A system file (TOML, JSON or SSP) instead of the paper system.
    fmu_dir : Path
        Folder of the paper FMUs (default ``fmus``).
    preset : str
        Controller gain preset of the paper system (default "default").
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

    steps: list[Fraction] | None = None
    step_range: tuple[float, float, int] = DEFAULT_STEP_RANGE
    schemes: list[str] = field(default_factory=lambda: ["jacobi", "gauss-seidel"])
    extrapolations: list[int] = field(default_factory=lambda: [0, 1])
    params: dict[str, list] = field(default_factory=dict)
    stop_time: float | None = None
    reference: str | None = None
    workers: int = field(default_factory=lambda: os.cpu_count() or 1)
    scheduler: str | None = None
    output: Path = Path("study")
    stability: bool = False
    stability_lo: float | None = None
    stability_hi: float | None = None
    stability_rel_tol: float = 0.01
    system: Path | None = None
    fmu_dir: Path = Path("fmus")
    preset: str = "default"
    timeout: float | None = None
    reference_interval: float = 1e-3
    reference_rtol: float = 1e-8
    metric_overrides: dict = field(default_factory=dict)
    verdict_overrides: dict = field(default_factory=dict)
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
        unknown = set(data) - _TOP_KEYS
        if unknown:
            raise _usage(
                f"{origin}: unknown key '{sorted(unknown)[0]}' (known: "
                f"{', '.join(sorted(_TOP_KEYS))})"
            )
        cfg = cls()
        cfg.update(data, base)
        return cfg

    def update(self, data: Mapping, base: Path | None = None) -> None:
        """Apply the keys of ``data`` (file keys or flag values; None values are ignored)."""

        def path(p):
            p = Path(p)
            return p if p.is_absolute() or base is None else base / p

        for key, value in data.items():
            if value is None:
                continue
            if key == "steps":
                self.steps = parse_step_list(value)
            elif key == "step_range":
                self.step_range = parse_step_range(value)
                self.steps = None
            elif key == "schemes":
                items = value.split(",") if isinstance(value, str) else list(value)
                try:
                    self.schemes = [Scheme.parse(s.strip()).value for s in items if s.strip()]
                except InputError as exc:
                    raise _usage(f"--schemes: {exc}") from None
                if not self.schemes:
                    raise _usage("--schemes is empty")
            elif key == "extrapolation":
                items = (
                    value.split(",")
                    if isinstance(value, str)
                    else (list(value) if isinstance(value, (list, tuple)) else [value])
                )
                try:
                    self.extrapolations = [
                        int(Extrapolation(int(str(k).strip()))) for k in items if str(k).strip()
                    ]
                except ValueError:
                    raise _usage(f"--extrapolation {value!r}: orders must be 0, 1 or 2") from None
                if not self.extrapolations:
                    raise _usage("--extrapolation is empty")
            elif key == "params":
                if isinstance(value, Mapping):
                    items = value.items()
                else:
                    items = [parse_param(v) for v in value]
                for k, vals in items:
                    vals = list(vals) if isinstance(vals, (list, tuple)) else [vals]
                    if "." not in str(k) or not vals:
                        raise _usage(
                            f"parameter '{k}' must be instance.variable with at least one value"
                        )
                    self.params[str(k)] = vals
            elif key == "stop_time":
                self.stop_time = float(value)
                if not (math.isfinite(self.stop_time) and self.stop_time > 0):
                    raise _usage(f"--stop-time {value!r} must be finite and > 0 s")
            elif key == "reference":
                if value not in ("monolithic", "finest"):
                    raise _usage(f"--reference '{value}' must be 'monolithic' or 'finest'")
                self.reference = value
            elif key == "workers":
                if int(value) < 1:
                    raise _usage(f"--workers {value!r} must be >= 1")
                self.workers = int(value)
            elif key == "scheduler":
                if not str(value).startswith(("tcp://", "tls://", "inproc://", "ucx://")):
                    raise _usage(f"--scheduler '{value}' must be an address like tcp://host:port")
                self.scheduler = str(value)
            elif key == "output":
                self.output = path(value)
            elif key == "stability":
                if isinstance(value, Mapping):
                    for k, v in value.items():
                        if k not in ("lo", "hi", "rel_tol", "enabled"):
                            raise _usage(
                                f"unknown key 'stability.{k}' (known: enabled, hi, lo, rel_tol)"
                            )
                    self.stability = bool(value.get("enabled", True))
                    self.stability_lo = value.get("lo", self.stability_lo)
                    self.stability_hi = value.get("hi", self.stability_hi)
                    self.stability_rel_tol = float(value.get("rel_tol", self.stability_rel_tol))
                else:
                    self.stability = bool(value)
            elif key == "system":
                self.system = path(value)
            elif key == "fmu_dir":
                self.fmu_dir = path(value)
            elif key == "preset":
                self.preset = str(value)
            elif key == "timeout":
                self.timeout = float(value)
                if not self.timeout > 0:
                    raise _usage(f"--timeout {value!r} must be > 0 s")
            elif key == "reference_interval":
                self.reference_interval = float(value)
                if not (math.isfinite(self.reference_interval) and self.reference_interval > 0):
                    raise _usage(f"reference_interval {value!r} must be finite and > 0 s")
            elif key == "reference_rtol":
                self.reference_rtol = float(value)
            elif key == "metrics":
                self.metric_overrides.update(dict(value))
            elif key == "verdict":
                self.verdict_overrides.update(dict(value))
            else:
                raise _usage(f"unknown study key '{key}'")

    # ------------------------------------------------------------------ checks
    @property
    def paper(self) -> bool:
        """True for the paper's system (no ``system`` file)."""
        return self.system is None

    def build_system(self, params: Mapping[str, Any], fmu_dir: Path | None = None):
        """The :class:`orchestration.system.model.System` of one parameter combination."""
        from orchestration.paper.wiring import paper_system
        from orchestration.system.files import load_system

        if self.paper:
            return paper_system(fmu_dir or self.fmu_dir, self.preset, dict(params))
        if Path(self.system).suffix.lower() == ".ssp":
            from orchestration.system.ssp import load_ssp

            system = load_ssp(self.system)
        else:
            system = load_system(self.system)
        for k, v in params.items():
            system.set(k, v)
        return system

    def param_sets(self) -> list[dict[str, Any]]:
        """Every combination of the swept parameter values (one empty dict if none)."""
        keys = list(self.params)
        return [dict(zip(keys, combo)) for combo in itertools.product(*self.params.values())]

    def validate(self) -> "StudyConfig":
        """Resolve steps, stop time, metrics and verdict, and check every parameter set against
        the FMUs' model descriptions (nothing runs). Returns self."""
        if self.reference is None:
            self.reference = "monolithic" if self.paper else "finest"
        if self.reference == "monolithic" and not self.paper:
            raise _usage(
                "--reference monolithic needs the paper system (a monolithic model of "
                "another system is unknown): use --reference finest"
            )
        if self.system is not None and not Path(self.system).is_file():
            raise _usage(f"system file '{self.system}' does not exist")
        systems = [self.build_system(p) for p in self.param_sets()]
        resolved = [s.resolve() for s in systems]  # names, types and values of parameters
        r0 = resolved[0]
        if self.stop_time is None:
            self.stop_time = r0.stop_time()
        if self.steps is not None:
            steps = sorted(set(self.steps))
            from orchestration.cosim.grid import time_grid

            for h in steps:
                try:
                    time_grid(self.start_time, self.stop_time, h, {})
                except InputError as exc:
                    raise _usage(f"--steps: {exc}") from None
        else:
            lo, hi, n = self.step_range
            steps = geometric_steps(self.start_time, self.stop_time, lo, hi, n)
        self.resolved_steps = steps
        base = PAPER_METRICS if self.paper else GENERIC_METRICS
        self.metrics = MetricSpec.from_dict(base, self.metric_overrides)
        self.verdict = VerdictSpec.from_dict(self.verdict_overrides, self.paper)
        outputs = {f"{n}.{o}" for n, i in r0.infos.items() for o in i.outputs()}
        inputs = {f"{n}.{v}" for n, i in r0.infos.items() for v in i.inputs()}
        targets = {f"{ti}.{tv}" for _, _, ti, tv in r0.connections}
        m = self.metrics
        for name in (
            m.force
            + m.position
            + list(m.compare or [])
            + list(m.plot_signals or [])
            + self.verdict.growth
        ):
            if name not in outputs:
                raise _usage(f"metric signal '{name}' is not an output of the system")
        for name in m.force + m.position + list(m.compare or []) + self.verdict.growth:
            inst, var = name.split(".", 1)
            typ = r0.infos[inst].variables[var].type
            if typ != "Real":
                raise _usage(
                    f"metric signal '{name}' is {typ}: metrics are computed on Real signals only"
                )
        for bond in m.power_bonds:
            if bond["effort"] not in targets:
                raise _usage(
                    f"power bond effort '{bond['effort']}' is not a connected input"
                    + ("" if bond["effort"] in inputs else " (no such input)")
                )
            for k in ("flow", "displacement"):
                if k in bond and bond[k] not in outputs:
                    raise _usage(f"power bond {k} '{bond[k]}' is not an output of the system")
        if self.stability:
            lo = float(self.stability_lo) if self.stability_lo is not None else float(steps[0])
            hi = float(self.stability_hi) if self.stability_hi is not None else float(steps[-1])
            if not (0 < lo < hi):
                raise _usage(f"stability bracket {lo:g} .. {hi:g} s is empty or inverted")
            self.stability_lo, self.stability_hi = lo, hi
        return self

    # ------------------------------------------------------------------ output
    def to_dict(self) -> dict:
        """The resolved configuration (JSON-ready; ``load_config`` reads it back)."""
        d = {
            "steps": [_fraction_str(h) for h in (self.resolved_steps or self.steps or [])],
            "schemes": list(self.schemes),
            "extrapolation": list(self.extrapolations),
            "params": {k: list(v) for k, v in self.params.items()},
            "stop_time": self.stop_time,
            "reference": self.reference,
            "workers": self.workers,
            "scheduler": self.scheduler,
            "output": str(self.output),
            "stability": {
                "enabled": self.stability,
                "lo": self.stability_lo,
                "hi": self.stability_hi,
                "rel_tol": self.stability_rel_tol,
            },
            "system": None if self.system is None else str(Path(self.system).resolve()),
            "fmu_dir": str(Path(self.fmu_dir).resolve()),
            "preset": self.preset,
            "timeout": self.timeout,
            "reference_interval": self.reference_interval,
            "reference_rtol": self.reference_rtol,
        }
        if self.metrics is not None:
            d["metrics"] = dict(vars(self.metrics))
        if self.verdict is not None:
            d["verdict"] = dict(vars(self.verdict))
        return d


def load_config(path: str | Path) -> StudyConfig:
    """Read a study from a TOML (``.toml``) or JSON (``.json``) file."""
    from orchestration.system.files import read_toml_or_json

    p = Path(path)
    data = read_toml_or_json(p, "study file", _usage)
    if not isinstance(data, dict):
        raise _usage(f"study file '{p}': the top level must be a table/object")
    data = {k: v for k, v in data.items() if v is not None}
    return StudyConfig.from_dict(data, p.parent, str(p))
