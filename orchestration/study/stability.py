"""Stability of co-simulation runs: the verdict on one run and the largest stable step.

Verdict (:func:`assess_run`, :func:`divergence_verdict`; :func:`study_verdict` for a study's runs,
so the per-run verdict of a study and its stability-limit search use this one rule). A run is
*stable* when its response is bounded: it finished (reached the stop time without an error), every
judged signal is finite, stays within an optional absolute bound, and its amplitude does not grow.
The amplitude of a signal in a window is half its peak-to-peak range, (max - min)/2, which ignores
a constant offset (a force settling at 10 N is not "growing"); the run is growing when the
amplitude in the last ``window`` fraction of the run's time exceeds the amplitude in the first
fraction by more than ``growth_tol``. For an oscillatory instability, whose envelope grows
geometrically, this ratio is exp(sigma (1 - window) T) and separates growth from decay sharply as
soon as the run holds a few periods; a slow monotone drift without oscillation is caught only by the bound. The time of
divergence is the first time the signal leaves the range of the run's first window/5 (5 % of
the run by default) widened by the tolerance, or exceeds the bound, or turns non-finite. A run the
master stopped with an error is diverged if the error is a non-finite output or the record left
its bounds before it, else failed.

Limit (:func:`stability_limit`). Bisection over the integer number of steps N (H = (T - t0)/N,
so every tried step fits the stop time exactly). First the largest fitting step in [lo, hi] is
tried (stable: the whole range is stable, done), then the smallest (unstable: nothing in the
range is stable, done); then the bracket is halved in log H (N_mid = sqrt(N_stable N_unstable))
until (H_unstable - H_stable)/H_stable <= ``rel_tol`` or the two are neighbouring steps of the
grid. It assumes one transition: stable for every step below the limit, unstable above. With
``verify`` = n, n more steps below the largest stable one (geometric, down to lo) and n above the
smallest unstable one (up to hi) are tried after the bisection. A finding that contradicts the
assumption (an unstable step below a stable one, a stable one above an unstable one, or a
stable largest step with an unstable smallest step) sets ``StabilityLimit.monotone = False`` and
says so in ``note``; the largest stable step found is then the edge of *a* stable region, not
necessarily of the one at small steps.
"""

from __future__ import annotations

import fnmatch
import glob
import math
import re
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Callable, Mapping, Sequence

import numpy as np

from orchestration.cosim.grid import parse_step
from orchestration.errors import InputError

__all__ = [
    "fitting_steps",
    "step_counts",
    "snap_step",
    "StabilityLimit",
    "stability_limit",
    "Verdict",
    "assess_run",
    "divergence_verdict",
    "study_verdict",
]


# ------------------------------------------------------------------------------ step grid


def _interval(start: float, stop: float) -> tuple[Fraction, Fraction]:
    """(t0, T - t0) exactly, with the master's conventions (time_grid)."""
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise InputError(f"start time {start!r} s and stop time {stop!r} s must be finite")
    t0, T = Fraction(repr(float(start))), Fraction(repr(float(stop)))
    if T <= t0:
        raise InputError(f"stop time {stop!r} s must be after the start time {start!r} s")
    return t0, T - t0


def _lcm(rates: Mapping[str, int] | None) -> int:
    out = 1
    for name, k in (rates or {}).items():
        if not isinstance(k, int) or k < 1:
            raise InputError(f"rate factor {k!r} of instance '{name}' must be an integer >= 1")
        out = math.lcm(out, k)
    return out


def step_counts(
    start: float, stop: float, lo, hi, rates: Mapping[str, int] | None = None
) -> tuple[int, int, int]:
    """(n_min, n_max, multiple): the steps H = (stop - start)/N with lo <= H <= hi are those with
    n_min <= N <= n_max and N a multiple of ``multiple`` (the lcm of the rate factors).

    Parameters
    ----------
    start, stop : float
        t0 and T, s.
    lo, hi : float, str or Fraction
        Smallest and largest step, s (exact: "1/60" is 1/60; floats as the master reads them).
    rates : mapping, optional
        Rate factors per instance (each must divide N, as in the master).

    Raises
    ------
    InputError
        lo > hi, a non-positive bound, or no fitting step in [lo, hi].
    """
    _, span = _interval(start, stop)
    a, b = parse_step(lo), parse_step(hi)
    if a > b:
        raise InputError(
            f"empty step range: the smallest step {lo} s is larger than the largest {hi} s"
        )
    mult = _lcm(rates)
    n_min = math.ceil(span / b)
    n_max = math.floor(span / a)
    n_min = -(-n_min // mult) * mult
    n_max = n_max // mult * mult
    if n_min > n_max or n_max < 1:
        raise InputError(
            f"no communication step in [{lo}, {hi}] s fits the interval {start!r} .. "
            f"{stop!r} s (steps that fit are {float(span)!r} s / N"
            + (f" with N a multiple of {mult}" if mult > 1 else "")
            + ")"
        )
    return max(n_min, mult), n_max, mult


def fitting_steps(
    start: float,
    stop: float,
    lo,
    hi,
    rates: Mapping[str, int] | None = None,
    limit: int = 1_000_000,
) -> list[Fraction]:
    """All communication steps H = (stop - start)/N with lo <= H <= hi, largest first (exact).

    Parameters
    ----------
    start, stop : float
        t0 and T, s (read as the master reads them: Fraction(repr(float(t)))).
    lo, hi : float, str or Fraction
        Bounds, s, inclusive (``parse_step``: "1/60", 1e-3, Fraction).
    rates : mapping, optional
        Rate factors per instance; only N divisible by all of them.
    limit : int
        Refuse to list more than this many steps (default 1 000 000).

    Returns
    -------
    list of Fraction
        Each passes :func:`orchestration.cosim.grid.time_grid` for the same start and stop.

    Raises
    ------
    InputError
        lo > hi, no fitting step, or more than ``limit`` steps.
    """
    t0, span = _interval(start, stop)
    n_min, n_max, mult = step_counts(start, stop, lo, hi, rates)
    count = (n_max - n_min) // mult + 1
    if count > limit:
        raise InputError(f"{count} steps fit in [{lo}, {hi}] s: more than the limit of {limit}")
    return [span / n for n in range(n_min, n_max + 1, mult)]


def snap_step(start: float, stop: float, step, rates: Mapping[str, int] | None = None) -> Fraction:
    """The fitting step (stop - start)/N nearest to ``step`` in ratio (|log H - log step| least).

    Useful to put a geometric grid (1e-4 .. 5e-2 s) on steps that fit the stop time.
    """
    _, span = _interval(start, stop)
    h = parse_step(step)
    mult = _lcm(rates)
    base = max(1, math.floor(span / h) // mult)
    candidates = [span / (q * mult) for q in (base, base + 1)]
    # the first of equally near candidates, as min() keeps the first of equal keys
    return min(candidates, key=lambda cand: abs(math.log(cand / h)))


# ------------------------------------------------------------------------------ bisection


@dataclass
class StabilityLimit:
    """The largest stable communication step of one configuration, with its bracket.

    Attributes
    ----------
    label : str
        What was searched ("gauss-seidel k=0").
    largest_stable, smallest_unstable : Fraction or None
        The bracket, s. None: no stable (unstable) step was found in [lo, hi].
    evaluations : list of (Fraction, bool, str)
        Every tried step, its verdict and the reason, in evaluation order.
    scheme, extrapolation, params : optional
        The configuration (for the stability map), if given; params: "instance.var" -> value.
    theory : float or None
        A theoretical limit to compare with, s.
    lo, hi : Fraction or None
        The searched range, s.
    rel_tol : float
        Requested relative bracket width.
    monotone : bool
        False if the evaluations contradict a single stable -> unstable transition.
    note : str
        What limited the search or what contradicted the assumption.
    """

    label: str
    largest_stable: Fraction | None
    smallest_unstable: Fraction | None
    evaluations: list[tuple[Fraction, bool, str]] = field(default_factory=list)
    scheme: str | None = None
    extrapolation: int | None = None
    params: dict = field(default_factory=dict)
    theory: float | None = None
    lo: Fraction | None = None
    hi: Fraction | None = None
    rel_tol: float = 0.01
    monotone: bool = True
    note: str = ""

    @property
    def bracket(self) -> tuple[float | None, float | None]:
        """(largest stable, smallest unstable), s, as floats."""

        def f(v):
            return None if v is None else float(v)

        return f(self.largest_stable), f(self.smallest_unstable)

    @property
    def bracket_width(self) -> float | None:
        """(smallest unstable - largest stable) / largest stable, or None if one side is missing."""
        if self.largest_stable is None or self.smallest_unstable is None:
            return None
        return float((self.smallest_unstable - self.largest_stable) / self.largest_stable)

    @property
    def estimate(self) -> float | None:
        """The limit, s: the bracket's midpoint (None if one side is missing: then only a bound is
        known)."""
        a, b = self.bracket
        if a is None or b is None:
            return None
        return 0.5 * (a + b)

    @property
    def converged(self) -> bool:
        """Both sides found and the bracket within ``rel_tol`` (or neighbouring grid steps)."""
        w = self.bracket_width
        return w is not None and (w <= self.rel_tol or "neighbouring" in self.note)

    def relative_difference(self, reference: float | None = None) -> float | None:
        """(estimate - reference) / reference; the reference defaults to ``theory``."""
        ref = self.theory if reference is None else reference
        est = self.estimate
        if ref is None or est is None or not (ref > 0 and math.isfinite(ref)):
            return None
        return (est - ref) / ref

    def as_dict(self) -> dict:
        """JSON-ready: exact steps as strings "p/q", floats in seconds."""

        def s(v):
            return None if v is None else str(v)

        a, b = self.bracket
        return {
            "label": self.label,
            "scheme": self.scheme,
            "extrapolation": self.extrapolation,
            "params": dict(self.params),
            "largest_stable": s(self.largest_stable),
            "largest_stable_s": a,
            "smallest_unstable": s(self.smallest_unstable),
            "smallest_unstable_s": b,
            "bracket_width": self.bracket_width,
            "estimate_s": self.estimate,
            "theory_s": self.theory,
            "relative_difference": self.relative_difference(),
            "lo": s(self.lo),
            "hi": s(self.hi),
            "rel_tol": self.rel_tol,
            "converged": self.converged,
            "monotone": self.monotone,
            "note": self.note,
            "evaluations": [
                {"step": str(h), "step_s": float(h), "stable": ok, "reason": r}
                for h, ok, r in self.evaluations
            ],
        }


def stability_limit(
    is_stable: Callable[[Fraction], tuple[bool, str]],
    start: float,
    stop: float,
    lo,
    hi,
    rel_tol: float = 0.01,
    label: str = "",
    *,
    scheme: str | None = None,
    extrapolation: int | None = None,
    params: Mapping | None = None,
    theory: float | None = None,
    verify: int = 0,
    rates: Mapping[str, int] | None = None,
) -> StabilityLimit:
    """Find the largest stable communication step in [lo, hi] by bisection over N (the module
    docstring describes the search, its assumption and ``verify``): about
    log2(log(hi/lo)/rel_tol) + 2 runs.

    Parameters
    ----------
    is_stable : callable
        ``is_stable(H) -> (stable, reason)`` for one run with step H (Fraction, s). Whether a
        failed run counts as unstable is the caller's choice.
    start, stop, lo, hi : float (lo, hi also str or Fraction)
        t0 and T, s; the range of steps, s.
    rel_tol : float
        Relative bracket width at which to stop (default 0.01), > 0.
    label, scheme, extrapolation, params, theory : optional
        Copied into the result (label: the configuration's name, for reports; theory: a
        theoretical limit, s, to compare with).
    verify : int
        Extra checks on each side of the found bracket (default 0; each costs a run).
    rates : mapping, optional
        Rate factors (each must divide N).

    Returns
    -------
    StabilityLimit

    Raises
    ------
    InputError
        Bad rel_tol, lo > hi, no step in [lo, hi] fits the interval.
    """
    _check_search(rel_tol, verify)
    _, span = _interval(start, stop)
    n_min, n_max, mult = step_counts(start, stop, lo, hi, rates)
    scheme = getattr(scheme, "value", scheme)
    k = None if extrapolation is None else int(extrapolation)
    result = StabilityLimit(label, None, None, [], scheme, k, dict(params or {}), theory)
    result.lo, result.hi, result.rel_tol = parse_step(lo), parse_step(hi), float(rel_tol)
    search = _Bisection(is_stable, span, mult, result)
    if search.at_an_end(n_min, n_max):
        return result
    n_s, n_u = search.bisect(n_max, n_min)
    search.verify(n_s, n_u, n_min, n_max, verify)  # nothing to do for verify = 0
    result.note = "; ".join(search.notes)
    return result


def _check_search(rel_tol, verify) -> None:
    if not (isinstance(rel_tol, (int, float)) and math.isfinite(rel_tol) and rel_tol > 0):
        raise InputError(f"relative tolerance {rel_tol!r} of the stability limit must be > 0")
    if not isinstance(verify, int) or verify < 0:
        raise InputError(f"verify = {verify!r} must be an integer >= 0")


class _Bisection:
    """The state of one search of :func:`stability_limit`: the verdict per step count N (each
    run once), the result being filled in and its notes."""

    def __init__(self, is_stable, span: Fraction, mult: int, result: StabilityLimit):
        self.is_stable, self.span, self.mult, self.result = is_stable, span, mult, result
        self.verdicts: dict[int, bool] = {}
        self.notes: list[str] = []

    def judge(self, n: int) -> bool:
        if n not in self.verdicts:
            h = self.span / n
            ok, reason = self.is_stable(h)
            self.verdicts[n] = bool(ok)
            self.result.evaluations.append((h, bool(ok), str(reason)))
        return self.verdicts[n]

    def _s(self, n: int) -> str:
        return f"{float(self.span / n):.6g}"

    def at_an_end(self, n_min: int, n_max: int) -> bool:
        """Judge the largest and the smallest step; True (the result complete) if the largest is
        stable or the smallest unstable."""
        result, span = self.result, self.span
        if self.judge(n_min):
            result.largest_stable = span / n_min
            self.notes.append(
                f"stable up to the largest step of the range ({self._s(n_min)} s): "
                f"the limit is above it"
            )
            if n_max != n_min and not self.judge(n_max):
                result.smallest_unstable = span / n_max
                result.monotone = False
                self.notes.append(
                    f"non-monotone: the smallest step {self._s(n_max)} s is unstable "
                    f"while the largest is stable"
                )
            result.note = "; ".join(self.notes)
            return True
        result.smallest_unstable = span / n_min
        if n_max == n_min or not self.judge(n_max):
            result.smallest_unstable = span / n_max
            result.note = (
                f"unstable down to the smallest step of the range "
                f"({self._s(n_max)} s): the limit is below it"
            )
            return True
        return False

    def bisect(self, n_s: int, n_u: int) -> tuple[int, int]:
        """Halve [n_u, n_s] (unstable at few steps, stable at many) in log H; the final bracket."""
        mult, rel_tol = self.mult, self.result.rel_tol
        while n_s - n_u > mult and (Fraction(n_s, n_u) - 1) > rel_tol:
            mid = math.isqrt(n_s * n_u) // mult * mult
            mid = min(max(mid, n_u + mult), n_s - mult)
            if self.judge(mid):
                n_s = mid
            else:
                n_u = mid
        self.result.largest_stable = self.span / n_s
        self.result.smallest_unstable = self.span / n_u
        if n_s - n_u == mult and Fraction(n_s, n_u) - 1 > rel_tol:
            self.notes.append(
                f"bracket limited by the time grid: neighbouring steps {self._s(n_s)} "
                f"and {self._s(n_u)} s (a longer stop time refines it)"
            )
        return n_s, n_u

    def _inside(self, a: int, b: int, count: int) -> list[int]:
        ns = np.round(np.geomspace(a, b, count + 2)[1:-1]).astype(int) // self.mult * self.mult
        return sorted({int(n) for n in ns if min(a, b) < n < max(a, b)})

    def verify(self, n_s: int, n_u: int, n_min: int, n_max: int, count: int) -> None:
        """``count`` more steps on each side of the bracket; a contradiction clears monotone."""
        for n in self._inside(n_s, n_max, count):  # below the limit: all should be stable
            if not self.judge(n):
                self.result.monotone = False
                self.notes.append(
                    f"non-monotone: {self._s(n)} s is unstable below the stable {self._s(n_s)} s"
                )
        for n in self._inside(n_u, n_min, count):  # above it: all should be unstable
            if self.judge(n):
                self.result.monotone = False
                self.notes.append(
                    f"non-monotone: {self._s(n)} s is stable above the unstable {self._s(n_u)} s"
                )


# ------------------------------------------------------------------------------ verdict


@dataclass(frozen=True)
class Verdict:
    """The stability verdict on one run.

    Attributes
    ----------
    status : str
        "stable", "diverged" (non-finite, out of bounds, growing) or "failed" (an error that is not
        a divergence, or a run that stopped early).
    reason : str
        One line with the numbers.
    time : float or None
        Time of divergence or failure, s (None if stable).
    growth : float or None
        Largest amplitude ratio last window / first window over the judged signals.
    """

    status: str
    reason: str
    time: float | None = None
    growth: float | None = None

    @property
    def stable(self) -> bool:
        return self.status == "stable"


_TIME_IN_ERROR = re.compile(r"t = ([-+0-9.eE]+) s")


def _not_judged(signals: np.ndarray, pattern: str) -> InputError:
    fields = [f for f in (signals.dtype.names or ()) if f != "time"]
    if any(fnmatch.fnmatchcase(f, pattern) for f in fields):
        return InputError(f"signal '{pattern}' to judge is not Real: only Real signals are judged")
    shown = ", ".join(fields[:12]) + (", ..." if len(fields) > 12 else "")
    return InputError(f"signal '{pattern}' to judge is not recorded (recorded: {shown})")


def _select(signals: np.ndarray, names: Sequence[str]) -> list[str]:
    """The Real fields matching the patterns ``names``, in order, each once."""
    dtype = signals.dtype
    real = [f for f in (dtype.names or ()) if f != "time" and dtype[f].kind == "f"]
    out: dict[str, None] = {}
    for pat in names:
        hits = [f for f in real if fnmatch.fnmatchcase(f, pat)]
        if not hits:
            raise _not_judged(signals, pat)
        out.update(dict.fromkeys(hits))
    return list(out)


def _bound_of(bound, name: str) -> float | None:
    """The bound on |name|: ``bound`` itself, or the smallest value of the patterns it matches."""
    if bound is None:
        return None
    if isinstance(bound, Mapping):
        hits = [float(v) for pat, v in bound.items() if fnmatch.fnmatchcase(name, pat)]
        return min(hits) if hits else None
    return float(bound)


def _error_verdict(signals: np.ndarray | None, error: str) -> Verdict:
    """A run the master stopped: "non-finite" is a divergence, anything else a failure, at the
    time the message names (else the last recorded row)."""
    first = str(error).strip().splitlines()[0] if str(error).strip() else "error"
    m = _TIME_IN_ERROR.search(first)
    t_err: float | None
    if m:
        t_err = float(m.group(1))
    else:
        t_err = float(signals["time"][-1]) if signals is not None and len(signals) else None
    return Verdict("diverged" if "non-finite" in first else "failed", first, t_err)


def _first_offence(t: np.ndarray, y: np.ndarray, name: str, b: float | None):
    """(time, reason) of the first non-finite or out-of-bounds value of one signal, or None."""
    bad = ~np.isfinite(y)
    found = []
    if bad.any():
        k = int(np.argmax(bad))
        found.append((float(t[k]), f"{name} is not finite ({y[k]!r}) at t = {t[k]:.6g} s"))
    if b is not None:
        over = np.abs(np.where(bad, 0.0, y)) > b
        if over.any():
            k = int(np.argmax(over))
            found.append(
                (
                    float(t[k]),
                    f"|{name}| = {abs(y[k]):.4g} exceeds the bound {b:.4g} at t = {t[k]:.6g} s",
                )
            )
    return min(found, key=lambda c: c[0]) if found else None


def _bounds_verdict(signals: np.ndarray, cols: list[str], bound) -> Verdict | None:
    """Diverged at the earliest non-finite or out-of-bounds value of the judged signals."""
    t = np.asarray(signals["time"], dtype=float)
    worst = None
    for name in cols:
        cand = _first_offence(
            t, np.asarray(signals[name], dtype=float), name, _bound_of(bound, name)
        )
        if cand is not None and (worst is None or cand[0] < worst[0]):
            worst = cand
    return None if worst is None else Verdict("diverged", worst[1], worst[0])


def _windows(t: np.ndarray, window: float) -> tuple[np.ndarray, np.ndarray]:
    """Masks of the first and the last ``window`` fraction of the run's time (of its rows if a
    time window holds fewer than two)."""
    t0, t1 = t[0], t[-1]
    first = t <= t0 + window * (t1 - t0)
    last = t >= t1 - window * (t1 - t0)
    if first.sum() < 2 or last.sum() < 2:
        first = np.zeros(len(t), bool)
        last = np.zeros(len(t), bool)
        n = max(2, int(round(window * len(t))))
        first[:n] = True
        last[-n:] = True
    return first, last


def _amplitude_ratio(y: np.ndarray, first, last, floor: float) -> tuple[float, float, float]:
    """(a2 / a1, a1, a2): the amplitudes (max - min)/2 in the first and last window; 0 if the
    signal settled (to round-off), inf if it grows from rest."""
    scale = float(np.max(np.abs(y[first])))  # the signal's size at the start
    a1 = 0.5 * float(y[first].max() - y[first].min())
    a2 = 0.5 * float(y[last].max() - y[last].min())
    if a2 == 0.0 or (scale > 0.0 and a2 <= floor * scale):
        return 0.0, a1, a2
    if a1 == 0.0 or a1 <= floor * scale:
        return math.inf, a1, a2
    return a2 / a1, a1, a2


def _divergence_time(t, y, last, window: float, growth_tol: float, floor: float) -> float:
    """The first time the signal leaves the range of the run's first window/5, widened by the
    tolerance, for good growth (an oscillation from rest may leave it earlier)."""
    t0, t1 = t[0], t[-1]
    ref = t <= t0 + 0.2 * window * (t1 - t0)
    if ref.sum() < 2:
        ref = np.zeros(len(t), bool)
        ref[:2] = True
    centre = 0.5 * float(y[ref].max() + y[ref].min())
    a0 = max(0.5 * float(y[ref].max() - y[ref].min()), floor * float(np.max(np.abs(y[ref]))))
    out = (np.abs(y - centre) > (1.0 + growth_tol) * a0) & ~ref
    return float(t[int(np.argmax(out))]) if out.any() else float(t[last][0])


def _growth_verdict(
    signals: np.ndarray, cols: list[str], window: float, growth_tol: float, floor: float
) -> Verdict:
    """Diverged if the amplitude of a judged signal grows from the first to the last window."""
    t = np.asarray(signals["time"], dtype=float)
    if len(t) < 4:
        return Verdict(
            "stable",
            f"bounded: finished at t = {t[-1]:.6g} s with {len(t)} rows (too few to judge growth)",
        )
    if not cols:
        return Verdict(
            "stable", f"bounded: finished at t = {t[-1]:.6g} s, finite (no growth judged)"
        )
    first, last = _windows(t, window)
    growth_max = 0.0
    culprit: tuple[str, float, float] | None = None
    for name in cols:
        ratio, a1, a2 = _amplitude_ratio(np.asarray(signals[name], dtype=float), first, last, floor)
        if culprit is None or ratio > growth_max:
            growth_max, culprit = ratio, (name, a1, a2)
    assert culprit is not None  # cols is not empty
    name, a1, a2 = culprit
    pct = f"{100 * window:.0f}%"
    if growth_max <= 1.0 + growth_tol:
        return Verdict(
            "stable",
            f"bounded: finished at t = {t[-1]:.6g} s, finite; largest amplitude ratio last/first "
            f"{pct} {growth_max:.4g} ({name}: {a2:.4g} against {a1:.4g})",
            None,
            growth_max,
        )
    y = np.asarray(signals[name], dtype=float)
    t_div = _divergence_time(t, y, last, window, growth_tol, floor)
    return Verdict(
        "diverged",
        f"amplitude of {name} grows: {a2:.4g} in the last {pct} against {a1:.4g} "
        f"in the first (ratio {growth_max:.4g} > {1 + growth_tol:.4g}); it leaves the "
        f"range of its first {100 * 0.2 * window:.0f}% at t = {t_div:.6g} s",
        t_div,
        growth_max,
    )


def _stopped_early(signals: np.ndarray, stop_time: float | None) -> Verdict | None:
    if stop_time is None:
        return None
    T, t_end = float(stop_time), float(signals["time"][-1])
    if t_end < T - 1e-12 * max(1.0, abs(T)):
        return Verdict(
            "failed", f"stopped at t = {t_end:.6g} s before the stop time {T:.6g} s", t_end
        )
    return None


def _check_growth(window: float, growth_tol: float) -> None:
    if not (0 < window <= 0.5):
        raise InputError(f"window {window!r} must be in (0, 0.5]")
    if not (growth_tol >= 0 and math.isfinite(growth_tol)):
        raise InputError(f"growth tolerance {growth_tol!r} must be finite and >= 0")


def assess_run(
    signals: np.ndarray | None,
    names: Sequence[str],
    bound=None,
    stop_time: float | None = None,
    error: str | None = None,
    window: float = 0.25,
    growth_tol: float = 0.02,
    floor: float = 1e-9,
    *,
    growth: Sequence[str] | None = None,
) -> Verdict:
    """Judge whether one run's response is bounded (see the module docstring): the one verdict
    of this project, for a single run, a study's runs and the stability-limit search.

    Parameters
    ----------
    signals : structured ndarray or None
        The recorded result (``time`` first, ``instance.variable`` fields), possibly partial.
    names : sequence of str
        Signals judged for finiteness and bounds (``fnmatch`` patterns, e.g. ``"mass.*"``; only
        Real signals are judged).
    bound : float or mapping, optional
        Absolute bound on |signal| (one value, or pattern -> value in the signal's unit; a signal
        matching several patterns has the smallest); None: no bound (default).
    stop_time : float, optional
        T, s: a run whose last row is before T did not finish.
    error : str, optional
        The master's error message (``CoSimError``), if the run stopped: "non-finite" is a
        divergence, anything else a failure, unless the record shows a non-finite or
        out-of-bounds value before it (then the run diverged there).
    window : float
        Fraction of the run's time in the first and in the last window (default 0.25), in
        (0, 0.5].
    growth_tol : float
        Relative amplitude growth tolerated between the windows (default 0.02).
    floor : float
        Amplitudes below ``floor`` times the signal's largest magnitude in the first window count
        as settled (default 1e-9), so a response decayed to round-off is not judged by its noise;
        a signal at rest in the first window that moves later is growing (ratio inf).
    growth : sequence of str, optional
        Signals judged for amplitude growth (patterns; default: ``names``; empty: none).

    Returns
    -------
    Verdict
    """
    _check_growth(window, growth_tol)
    if signals is None or len(signals) == 0:
        return _error_verdict(signals, error) if error else Verdict("failed", "no rows recorded")
    cols = _select(signals, names)
    out = _bounds_verdict(signals, cols, bound)
    if out is None and error:
        out = _error_verdict(signals, error)
    out = out or _stopped_early(signals, stop_time)
    if out is not None:
        return out
    judged = cols if growth is None else _select(signals, growth)
    return _growth_verdict(signals, judged, window, growth_tol, floor)


def divergence_verdict(
    signals: np.ndarray | None, names: Sequence[str], bound=None, **kwargs
) -> tuple[bool, str]:
    """``(stable, reason)`` of :func:`assess_run` (same parameters); the reason gives the numbers
    and, for a divergence, its time."""
    v = assess_run(signals, names, bound, **kwargs)
    return v.stable, v.reason


def study_verdict(
    signals: np.ndarray | None, spec, error: str | None, stop_time: float | None = None
) -> Verdict:
    """:func:`assess_run` with a study's ``[verdict]`` (``VerdictSpec``): every Real output is
    judged for finiteness and for ``max_abs`` and its ``bounds``, the outputs in ``growth`` for
    amplitude growth over ``growth_window`` of the run's time with ``growth_tol``."""
    real: list[str] = []
    if signals is not None:
        dtype = signals.dtype
        real = [n for n in dtype.names or () if n != "time" and dtype[n].kind == "f"]
    return assess_run(
        signals,
        [glob.escape(n) for n in real],
        {"*": spec.max_abs, **spec.bounds},
        stop_time,
        error,
        spec.growth_window,
        spec.growth_tol,
        growth=[glob.escape(n) for n in spec.growth],
    )
