"""Stability limits (orchestration.study.stability) and the analytical oscillator
(orchestration.oscillator.system): step grid, bisection, run verdict, theory, and the measured
limit through the MassBody and SpringDamper FMUs against docs/cosimulation.md 2.2."""

from __future__ import annotations

import contextlib
import math
import zipfile
from fractions import Fraction

import numpy as np
import pytest

from orchestration import CoSimError, cosimulate
from orchestration.cosim.grid import time_grid
from orchestration.cosim.plan import coupling_order
from orchestration.errors import InputError
from orchestration.oscillator.system import (
    OSCILLATOR_SIGNALS,
    build_oscillator_fmus,
    damping_ratio,
    limit_formula,
    one_step_matrix,
    oscillator_recurrence,
    oscillator_system,
    spectral_radius,
    theoretical_limit,
    write_oscillator_system,
)
from orchestration.study.stability import (
    StabilityLimit,
    assess_run,
    divergence_verdict,
    fitting_steps,
    snap_step,
    stability_limit,
    step_counts,
    study_verdict,
)
from orchestration.system.files import load_system

# ------------------------------------------------------------------------------ step grid


def test_fitting_steps_are_exact_and_largest_first():
    steps = fitting_steps(0.0, 1.0, "1/70", "1/50")
    assert steps == [Fraction(1, n) for n in range(50, 71)]
    for h in steps:
        assert time_grid(0.0, 1.0, h, {}) == 1 / h
    # a start time that is not 0: the master's exact reading of the decimal times
    steps = fitting_steps(0.1, 0.7, 0.05, 0.1)
    assert steps == [Fraction(3, 5) / n for n in range(6, 13)]  # 0.1 .. 0.05 s
    assert all(isinstance(h, Fraction) for h in steps)
    for h in steps:
        n = time_grid(0.1, 0.7, h, {})
        assert Fraction(repr(0.1)) + n * h == Fraction(repr(0.7))
    assert steps == sorted(steps, reverse=True)


def test_fitting_steps_bounds_are_inclusive_and_rates_divide():
    assert fitting_steps(0.0, 1.0, 0.25, 0.5) == [Fraction(1, 2), Fraction(1, 3), Fraction(1, 4)]
    assert fitting_steps(0.0, 1.0, 0.1, 0.5, rates={"a": 2, "b": 3}) == [Fraction(1, 6)]
    assert step_counts(0.0, 1.0, 0.1, 0.5, rates={"a": 2}) == (2, 10, 2)


def test_fitting_steps_bad_ranges_are_clear_errors():
    with pytest.raises(InputError, match="empty step range"):
        fitting_steps(0.0, 1.0, 0.5, 0.1)
    with pytest.raises(InputError, match="no communication step in"):
        fitting_steps(0.0, 1.0, 0.6, 0.9)
    with pytest.raises(InputError, match="must be > 0"):
        fitting_steps(0.0, 1.0, 0.0, 0.1)
    with pytest.raises(InputError, match="after the start time"):
        fitting_steps(1.0, 1.0, 0.01, 0.1)
    with pytest.raises(InputError, match="more than the limit"):
        fitting_steps(0.0, 100.0, 1e-6, 1.0, limit=1000)


def test_snap_step_picks_the_nearest_fitting_step():
    assert snap_step(0.0, 1.0, 0.0166) == Fraction(1, 60)
    assert snap_step(0.0, 80.0, 1e-3) == Fraction(1, 1000)
    h = snap_step(0.0, 7.0, 0.3)
    assert time_grid(0.0, 7.0, h, {}) == 23 and h == Fraction(7, 23)


# ------------------------------------------------------------------------------ bisection


def threshold(limit, calls=None):
    def is_stable(h):
        if calls is not None:
            calls.append(h)
        return (h <= limit, f"synthetic threshold {limit}")

    return is_stable


def test_bisection_brackets_a_known_threshold():
    calls = []
    lim = stability_limit(
        threshold(Fraction(123, 10000), calls),
        0.0,
        20.0,
        1e-3,
        0.1,
        rel_tol=0.01,
        label="synthetic",
    )
    a, b = lim.largest_stable, lim.smallest_unstable
    assert a <= Fraction(123, 10000) < b
    assert lim.bracket_width <= 0.01 and lim.converged and lim.monotone
    assert [h for h, _, _ in lim.evaluations] == calls  # each step judged once, in order
    assert len(calls) == len(set(calls)) <= 2 + math.ceil(math.log2(math.log(100) / 0.01))
    assert calls[0] == Fraction(1, 10) and calls[1] == Fraction(1, 1000)
    for h in calls:  # every tried step fits the grid
        assert (20 / h).denominator == 1
    assert abs(lim.estimate - 0.0123) / 0.0123 < 0.01
    d = lim.as_dict()
    assert d["largest_stable"] == str(a) and d["converged"] is True
    assert len(d["evaluations"]) == len(calls)


def test_bisection_edge_cases():
    lim = stability_limit(threshold(1.0), 0.0, 10.0, 0.01, 0.1)
    assert lim.largest_stable == Fraction(1, 10) and lim.smallest_unstable is None
    assert "limit is above" in lim.note and lim.estimate is None and len(lim.evaluations) == 2
    lim = stability_limit(threshold(1e-9), 0.0, 10.0, 0.01, 0.1)
    assert lim.largest_stable is None and lim.smallest_unstable == Fraction(1, 100)
    assert "limit is below" in lim.note and not lim.converged
    # a short run: neighbouring grid steps bound the bracket, and the note says so
    lim = stability_limit(threshold(0.3), 0.0, 1.0, 0.1, 0.6, rel_tol=1e-3)
    assert (lim.largest_stable, lim.smallest_unstable) == (Fraction(1, 4), Fraction(1, 3))
    assert "limited by the time grid" in lim.note and lim.converged


def test_bisection_reports_a_non_monotone_finding():
    lim = stability_limit(lambda h: (h > 0.05, "inverted"), 0.0, 10.0, 0.01, 0.1)
    assert not lim.monotone and "non-monotone" in lim.note

    # a band of instability below the limit, found by the verification steps below it
    def band(h):
        return (h <= 0.05 and not 0.004 < h < 0.006, "band")

    assert stability_limit(band, 0.0, 10.0, 0.001, 0.1).monotone  # bisection cannot see it
    lim = stability_limit(band, 0.0, 10.0, 0.001, 0.1, verify=4)
    assert not lim.monotone and "unstable below the stable 0.05 s" in lim.note

    # an island of stability above the limit, found by the verification steps above it
    def island(h):
        return (h <= 0.01 or 0.05 < h < 0.07, "island")

    lim = stability_limit(island, 0.0, 10.0, 0.001, 0.1, verify=3)
    assert not lim.monotone and "stable above the unstable" in lim.note
    lim = stability_limit(threshold(0.05), 0.0, 10.0, 0.001, 0.1, verify=4)
    assert lim.monotone and lim.note == ""


def test_bisection_bad_input():
    with pytest.raises(InputError, match="empty step range"):
        stability_limit(threshold(0.1), 0.0, 1.0, 0.5, 0.1)
    with pytest.raises(InputError, match="relative tolerance"):
        stability_limit(threshold(0.1), 0.0, 1.0, 0.01, 0.1, rel_tol=0.0)
    with pytest.raises(InputError, match="no communication step"):
        stability_limit(threshold(0.1), 0.0, 1.0, 0.6, 0.9)


# ------------------------------------------------------------------------------ verdict


def record(t, **cols):
    dtype = [("time", "f8")] + [(k, "f8") for k in cols]
    out = np.empty(len(t), dtype=dtype)
    out["time"] = t
    for k, v in cols.items():
        out[k] = v
    return out


T_ = np.linspace(0.0, 20.0, 2001)


def test_verdict_decaying_and_growing_sinusoids():
    decaying = record(T_, **{"a.x": np.exp(-0.05 * T_) * np.cos(10 * T_)})
    ok, reason = divergence_verdict(decaying, ["a.x"], stop_time=20.0)
    assert ok and "bounded" in reason
    growing = record(T_, **{"a.x": np.exp(0.05 * T_) * np.cos(10 * T_)})
    v = assess_run(growing, ["a.*"], stop_time=20.0)
    assert v.status == "diverged" and "grows" in v.reason
    # ratio of the last to the first quarter's amplitude: exp(0.05 * 15) within sampling
    assert v.growth == pytest.approx(math.exp(0.05 * 15.0), rel=0.02)
    # it leaves its initial range (|x| <= 1) at the first peak beyond 1 * 1.02: t ~ ln(1.02)/0.05
    assert 0.3 < v.time < 1.5 and f"{v.time:.6g}" in v.reason
    # fast growth: a finite ratio and an early time (not judged against the grown amplitude)
    v = assess_run(record(T_, **{"a.x": np.exp(2.0 * T_) * np.cos(10 * T_)}), ["a.x"])
    assert v.status == "diverged" and math.isfinite(v.growth) and v.time < 1.5
    # from rest: nothing moves in the first quarter, then it oscillates
    late = np.where(T_ > 10.0, np.sin(10 * T_), 0.0)
    v = assess_run(record(T_, **{"a.x": late}), ["a.x"])
    assert v.status == "diverged" and v.growth == math.inf and 10.0 < v.time < 10.2
    # decayed to round-off: its noise is not growth
    tiny = np.exp(-3.0 * T_) * np.cos(10 * T_) + 1e-17 * np.sin(77 * T_) * (T_ > 15)
    assert divergence_verdict(record(T_, **{"a.x": tiny}), ["a.x"])[0]
    # a neutral oscillation and a settled offset are stable
    assert divergence_verdict(record(T_, **{"a.x": np.sin(10 * T_)}), ["a.x"])[0]
    settling = 10.0 * (1.0 - np.exp(-T_)) + 0.01 * np.exp(-0.2 * T_) * np.sin(30 * T_)
    assert divergence_verdict(record(T_, **{"a.F": settling}), ["a.F"])[0]


def test_verdict_non_finite_bounds_errors_and_early_stops():
    y = np.cos(T_)
    y[1200:] = np.nan
    v = assess_run(record(T_, **{"a.x": y}), ["a.x"])
    assert v.status == "diverged" and v.time == pytest.approx(12.0) and "not finite" in v.reason
    v = assess_run(record(T_, **{"a.x": 0.5 * T_}), ["a.x"], bound=4.0)
    assert v.status == "diverged" and v.time == pytest.approx(8.01) and "bound 4" in v.reason
    v = assess_run(
        record(T_, **{"a.x": 0.5 * T_, "b.y": 0 * T_}), ["a.x", "b.y"], bound={"b.*": 1.0}
    )
    assert v.stable  # a.x has no bound; drift alone is not growth
    v = assess_run(
        None,
        ["a.x"],
        error="instance 'mass': non-finite output x, v after fmi2DoStep to t = 3.25 s",
    )
    assert v.status == "diverged" and v.time == 3.25
    v = assess_run(
        record(T_[:10], **{"a.x": y[:10]}),
        ["a.x"],
        error="instance 'mass': fmi2DoStep returned fmi2Discard at t = 0.05 s\nlog",
    )
    assert v.status == "failed" and "\n" not in v.reason and v.time == 0.05
    v = assess_run(record(T_[:500], **{"a.x": y[:500]}), ["a.x"], stop_time=20.0)
    assert v.status == "failed" and "before the stop time" in v.reason
    with pytest.raises(InputError, match="'b.z' to judge is not recorded"):
        assess_run(record(T_, **{"a.x": y}), ["b.z"])


def test_a_study_run_gets_the_documented_verdict():
    """The study's verdict is assess_run's (amplitude over a fraction of the run's time). The
    former study rule, max |value| over a fraction of the rows, called a settling step response
    diverged and an oscillation growing about an offset stable."""
    from orchestration.study.config import VerdictSpec

    spec = VerdictSpec(growth=["a.x"])
    settling = record(T_, **{"a.x": 10.0 * (1.0 - np.exp(-T_ / 5.0))})  # time constant 5 s
    v = study_verdict(settling, spec, None, stop_time=20.0)
    assert v.status == "stable" and v.growth < 0.1, v
    growing = record(T_, **{"a.x": 100.0 + np.exp(0.05 * T_) * np.cos(10 * T_)})
    v = study_verdict(growing, spec, None, stop_time=20.0)
    assert v.status == "diverged" and "amplitude of a.x grows" in v.reason, v
    assert v.growth == pytest.approx(math.exp(0.05 * 15.0), rel=0.02)
    # every Real output is bounded by max_abs and its bounds (the smallest that matches)
    spec = VerdictSpec(max_abs=50.0, bounds={"a.*": 120.0, "b.*": 5.0})
    v = study_verdict(record(T_, **{"a.x": 0.0 * T_, "b.y": 0.5 * T_}), spec, None, 20.0)
    assert (
        v.status == "diverged" and "|b.y| = 5.005 exceeds the bound 5 at t = 10.01 s" in v.reason
    ), v
    v = study_verdict(record(T_, **{"a.x": 3.0 * T_}), spec, None, 20.0)
    assert v.status == "diverged" and "exceeds the bound 50" in v.reason, v
    # a bound left before the master's error: diverged there, not failed
    v = study_verdict(
        record(T_[:1000], **{"a.x": 6.0 * T_[:1000]}), spec, "fmi2DoStep returned fmi2Error"
    )
    assert v.status == "diverged" and v.time == pytest.approx(8.34), v
    v = study_verdict(record(T_[:1000], **{"a.x": 0 * T_[:1000]}), spec, "FMU error at t = 9.99 s")
    assert v.status == "failed" and v.time == 9.99, v


# ------------------------------------------------------------------------------ theory


def test_theory_matches_the_notes():
    # Gauss-Seidel: det = 1 - 2 zeta mu + mu^2/2 < 1 <=> H < 2c/k, whatever m
    for m, k, c in ((1.0, 100.0, 2.0), (3.0, 100.0, 2.0), (1.0, 400.0, 2.0)):
        assert theoretical_limit("gauss-seidel", m, k, c) == pytest.approx(2 * c / k, rel=1e-8)
        assert limit_formula("gauss-seidel", k, c) == pytest.approx(2 * c / k)
    h = 0.03
    A = one_step_matrix("gauss-seidel", h, 1.0, 100.0, 2.0)[:2, :2]
    zeta, mu = 0.1, 10.0 * h
    assert np.linalg.det(A) == pytest.approx(1 - 2 * zeta * mu + mu**2 / 2, rel=1e-12)
    # Jacobi: mu*/zeta = 1.333 at zeta = 0.01, 1.32 at 0.1, 1.27 at 0.2 (docs/cosimulation.md 2.2)
    for zeta, ratio in ((0.01, 1.333), (0.1, 1.32), (0.2, 1.27)):
        c = 2 * zeta * math.sqrt(100.0)
        mu_star = 10.0 * theoretical_limit("jacobi", 1.0, 100.0, c)
        assert mu_star / zeta == pytest.approx(ratio, abs=0.006)
    assert theoretical_limit("jacobi") == pytest.approx(0.0131753, rel=1e-5)
    assert theoretical_limit("gauss-seidel", 1.0, 100.0, 0.0) == 0.0  # undamped: never stable
    assert damping_ratio(1.0, 100.0, 2.0) == pytest.approx(0.1)
    assert spectral_radius("jacobi", 0.0125) < 1.0 < spectral_radius("jacobi", 0.0139)
    with pytest.raises(InputError, match="unknown coupling scheme"):
        theoretical_limit("newton")
    with pytest.raises(InputError, match="m = -1.0 must be finite and > 0"):
        oscillator_system("unused", m=-1.0, build=False)


# ------------------------------------------------------------------------------ the FMUs


@pytest.fixture(scope="module")
def osc_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("oscillator_fmus")
    build_oscillator_fmus(d)
    return d


def test_fmus_declare_feedthrough_and_rate_ports_and_build_reproducibly(osc_dir, tmp_path):
    resolved = oscillator_system(osc_dir).resolve()
    assert not resolved.infos["mass"].feedthrough and resolved.infos["spring"].feedthrough
    assert resolved.rate_ports("mass", "F") == ["dF", "ddF"]
    assert coupling_order(resolved) == ["mass", "spring"]
    again = build_oscillator_fmus(tmp_path)
    for name, path in again.items():
        assert path.read_bytes() == (osc_dir / f"{name}.fmu").read_bytes(), name
    with zipfile.ZipFile(again["MassBody"]) as z:
        md = z.read("modelDescription.xml").decode()
    assert 'unit="kg"' in md and "generationDateAndTime" not in md


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("order", [0, 1, 2])
def test_cosimulation_is_the_analytical_recurrence(osc_dir, scheme, order):
    with pytest.warns(UserWarning) if order else contextlib.nullcontext():
        r = cosimulate(
            oscillator_system(osc_dir, k=100.0, c=2.0, x0=0.1, v0=0.3),
            "1/100",
            scheme,
            stop_time=2.0,
            extrapolation=order,
        )
    ref = oscillator_recurrence(scheme, 0.01, 200, 1.0, 100.0, 2.0, 0.1, 0.3, order)
    np.testing.assert_allclose(r.signals["mass.x"], ref[:, 0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(r.signals["mass.v"], ref[:, 1], rtol=0, atol=1e-13)
    force = -(100.0 * ref[:, 0] + 2.0 * ref[:, 1])
    # the spring's output at t_{n+1} is computed from the inputs it got at t_{n+1} (Gauss-Seidel)
    # or at t_n (Jacobi: one step of lag)
    expected = force[1:] if scheme == "gauss-seidel" else force[:-1]
    np.testing.assert_allclose(r.signals["spring.F"][1:], expected, rtol=0, atol=1e-12)


def test_system_file_runs(osc_dir, tmp_path):
    path = write_oscillator_system(tmp_path, c=4.0, stop_time=1.0)
    system = load_system(path)
    assert system.instance("spring").parameters == {"k": 100.0, "c": 4.0}
    r = cosimulate(system, "0.01", "jacobi")
    assert r.signals["time"][-1] == 1.0 and len(r.signals) == 101


STOP = 20.0  # s: 32 periods of 0.628 s
M, K, C = 1.0, 100.0, 2.0  # kg, N/m, N s/m: omega = 10 rad/s, zeta = 0.1


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_measured_stability_limit_agrees_with_theory(osc_dir, scheme):
    system = oscillator_system(osc_dir, M, K, C, x0=0.1, v0=0.0, stop_time=STOP)

    def is_stable(h):
        try:
            r = cosimulate(system, h, scheme, stop_time=STOP, record=list(OSCILLATOR_SIGNALS))
        except CoSimError as exc:
            return divergence_verdict(exc.result.signals, OSCILLATOR_SIGNALS, error=str(exc))
        return divergence_verdict(r.signals, OSCILLATOR_SIGNALS, stop_time=STOP)

    exact = theoretical_limit(scheme, M, K, C)
    formula = limit_formula(scheme, K, C)  # 2c/k = 0.04 s, (2/3) c/k = 0.01333 s
    lim = stability_limit(
        is_stable,
        0.0,
        STOP,
        0.005,
        0.08,
        rel_tol=0.01,
        label=scheme,
        scheme=scheme,
        extrapolation=0,
        theory=exact,
    )
    assert isinstance(lim, StabilityLimit) and lim.converged and lim.monotone, lim.note
    assert abs(lim.relative_difference()) < 0.01, (lim.bracket, exact)
    assert abs(lim.relative_difference(formula)) < 0.05, (lim.bracket, formula)
    a, b = lim.bracket
    assert a * 0.995 <= exact <= b * 1.005
    stable_reasons = [r for _, ok, r in lim.evaluations if ok]
    unstable_reasons = [r for _, ok, r in lim.evaluations if not ok]
    assert all("bounded" in r for r in stable_reasons)
    assert all("grows" in r or "not finite" in r for r in unstable_reasons)
