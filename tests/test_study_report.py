"""The study report (orchestration.study.report) on synthetic rows whose answers are known:
fitted orders from errors built with a known slope, tables with the stated numbers, plots written,
robust to NaN, failed runs, one step, one scheme."""

from __future__ import annotations

import json
import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from figure_helpers import overlaps, rendered
from matplotlib.image import imread

from orchestration.paper.study import KIND
from orchestration.paper.study_report import REPORT_EXTRAS
from orchestration.study.report import (
    REQUIRED_KEYS,
    error_metrics,
    fit_order,
    fitted_orders,
    format_value,
    write_report,
)
from orchestration.study.stability import StabilityLimit

#: every test here draws figures with matplotlib (seconds each): `make test-fast` leaves them out
pytestmark = pytest.mark.plots

NAN = math.nan
STEPS = [Fraction(1, 2000), Fraction(1, 1000), Fraction(1, 500), Fraction(1, 250)]


def row(run_id, scheme, step, k=0, status="stable", params=None, **metrics):
    r = {key: NAN for key in REQUIRED_KEYS}
    r.update(
        run_id=run_id,
        scheme=scheme,
        step=float(step),
        step_exact=str(step),
        extrapolation=k,
        params=dict(params or {}),
        status=status,
        reason="finished within bounds" if status == "stable" else metrics.pop("reason"),
        fail_time=None if status == "stable" else metrics.pop("fail_time", NAN),
        do_step_calls=int(2 * 10 / step),
        wall_time_s=5e-5 * 2 * 10 / float(step),
        real_time_factor=float(step) / 1e-4,
    )
    r.update(metrics)
    return r


def sweep(c_gs=300.0, p_gs=1.0, c_j=2.0e4, p_j=2.0):
    """Gauss-Seidel: e = c_gs H^p_gs; Jacobi k=1: e = c_j H^p_j, plus a diverged and a failed run."""
    rows = []
    for i, h in enumerate(STEPS):
        rows.append(
            row(
                f"gs-{i}",
                "gauss-seidel",
                h,
                0,
                ref_max_force_diff=c_gs * float(h) ** p_gs,
                ref_max_position_diff=1e-3 * float(h) ** p_gs,
                observed_order=p_gs if i else NAN,
            )
        )
        rows.append(
            row(
                f"j-{i}",
                "jacobi",
                h,
                1,
                ref_max_force_diff=c_j * float(h) ** p_j,
                ref_max_position_diff=NAN,
            )
        )
    rows.append(
        row(
            "j-big",
            "jacobi",
            Fraction(1, 50),
            1,
            status="diverged",
            reason="amplitude of plant.F_n grows | ratio 3.1",
            fail_time=1.25,
        )
    )
    rows.append(
        row(
            "gs-crash",
            "gauss-seidel",
            Fraction(1, 100),
            0,
            status="failed",
            reason="worker crashed: signal SIGSEGV",
            fail_time=None,
        )
    )
    return rows


def limit(scheme, k, a, b, theory):
    return StabilityLimit(
        f"{scheme} k={k}",
        Fraction(a),
        Fraction(b),
        [
            (Fraction(1, 10), False, "grows"),
            (Fraction(a), True, "bounded"),
            (Fraction(b), False, "grows"),
        ],
        scheme=scheme,
        extrapolation=k,
        theory=theory,
    )


#: what a study of the paper's kind passes the report: its metrics' labels and its ranking
PAPER_REPORT = {"metrics": KIND.metric_labels, "ranking": list(KIND.ranking_columns)}
CONFIG = {
    "report": PAPER_REPORT,
    "steps": [str(h) for h in STEPS],
    "schemes": ["jacobi", "gauss-seidel"],
    "extrapolation": [0, 1],
    "params": {},
    "stop_time": 10.0,
    "reference": "monolithic",
}


def test_fit_order_recovers_a_known_slope():
    h = np.geomspace(1e-4, 1e-2, 6)
    p, c, n = fit_order(h, 7.0 * h**1.5)
    assert p == pytest.approx(1.5, abs=1e-12) and c == pytest.approx(7.0) and n == 6
    p, c, n = fit_order([1e-3, 2e-3, 4e-3], [NAN, 0.0, 1.0])  # one usable point
    assert math.isnan(p) and n == 1
    assert format_value(NAN) == "n/a" and format_value(None) == "n/a"
    assert format_value(0.040161, 3) == "0.0402" and format_value(20000.0) == "20000"


def test_report_states_fitted_orders_limits_and_failures(tmp_path):
    rows = sweep()
    limits = [
        limit("gauss-seidel", 0, Fraction(1, 25), Fraction(1, 24), 0.04),
        limit("jacobi", 1, Fraction(1, 80), Fraction(1, 79), None),
    ]
    sig = {}
    for rid, h in (("gs-0", 5e-4), ("gs-3", 4e-3)):
        t = np.arange(0.0, 10.0 + h / 2, h)
        a = np.zeros(len(t), dtype=[("time", "f8"), ("plant.F_n", "f8"), ("plant.z_D", "f8")])
        a["time"], a["plant.F_n"], a["plant.z_D"] = t, 10 * (1 - np.exp(-t)), 1e-4 * t
        sig[rid] = a
    paths = write_report(tmp_path / "study", rows, limits, CONFIG, sig)
    names = {p.name for p in paths}
    assert names == {
        "error_vs_step.png",
        "work_precision.png",
        "stability_map.png",
        "signals.png",
        "stability_limits.json",
        "report.md",
    }
    for p in paths:
        assert p.exists() and p.stat().st_size > 0, p
        if p.suffix == ".png":
            assert imread(p).shape[0] > 100
    fits = {f["label"]: f["order"] for f in fitted_orders(rows, "ref_max_force_diff", CONFIG)}
    assert fits["gauss-seidel k=0"] == pytest.approx(1.0, abs=1e-9)
    assert fits["jacobi k=1"] == pytest.approx(2.0, abs=1e-9)
    md = (tmp_path / "study" / "report.md").read_text()
    # the summary, the fitted orders and the error range (300 * 1/250 = 1.2 N at the largest step)
    assert "10 runs: 8 stable, 1 diverged, 1 failed." in md
    assert (
        "gauss-seidel k=0: max |F_n - F_n,ref| falls with order p = 1.00 (4 steps, 1.2 N at "
        "H = 0.004 s"
    ) in md
    assert "| jacobi k=1 | ref_max_force_diff | 0.0005 .. 0.004 | 4 | 2.00 |" in md
    # the position metric (NaN for Jacobi) is fitted for Gauss-Seidel only
    assert "| gauss-seidel k=0 | ref_max_position_diff | 0.0005 .. 0.004 | 4 | 1.00 |" in md
    assert "| jacobi k=1 | ref_max_position_diff" not in md
    # the limits table: bracket, width (1/24 - 1/25)/(1/25) = 4.17 %, estimate vs theory
    assert "| gauss-seidel k=0 | 0.04 | 0.041667 | 4.17 % | 0.040833 | 0.04 | +2.08 % | 3 |" in md
    assert "| jacobi k=1 | 0.0125 | 0.012658 | 1.27 % | 0.012579 | n/a | n/a | 3 |" in md
    # failures with their reasons, the pipe escaped so that the table holds
    assert (
        "| jacobi | 1 | 0.02 | - | diverged | 1.25 | amplitude of plant.F_n grows \\| ratio 3.1 "
        "| j-big |" in md
    )
    assert "worker crashed: signal SIGSEGV" in md
    # best run: the smallest error (Jacobi at 1/2000: 2e4 * 2.5e-7 = 0.005 N)
    assert "| 1 (best) | jacobi | 1 | 0.0005 | - | 0.005 |" in md
    assert "| 6 | jacobi | 1 | 0.004 | - | 0.32 |" in md
    assert "| 8 (worst) | gauss-seidel | 0 | 0.004 | - | 1.2 |" in md
    assert "![stability_map](stability_map.png)" in md
    saved = json.loads((tmp_path / "study" / "stability_limits.json").read_text())
    assert saved[0]["largest_stable"] == "1/25" and saved[0]["theory_s"] == 0.04


def test_report_is_robust_to_a_single_step_one_scheme_and_no_stable_run(tmp_path):
    one = [row("a", "jacobi", Fraction(1, 100), ref_max_force_diff=0.3)]
    paths = write_report(tmp_path / "one", one, [], {"schemes": ["jacobi"]})
    md = (tmp_path / "one" / "report.md").read_text()
    assert (
        "one stable step only (H = 0.01 s, 0.3); no order can be fitted." in md
    )  # no unit: generic
    assert "No bisection was run." in md and {p.name for p in paths} >= {
        "report.md",
        "stability_map.png",
    }
    bad = [
        row(
            "x", "gauss-seidel", Fraction(1, 10), status="failed", reason="FMU error", fail_time=0.2
        ),
        row(
            "y",
            "gauss-seidel",
            Fraction(1, 20),
            status="diverged",
            reason="non-finite",
            fail_time=NAN,
        ),
    ]
    write_report(
        tmp_path / "bad",
        bad,
        [
            StabilityLimit(
                "gauss-seidel k=0", None, Fraction(1, 20), scheme="gauss-seidel", extrapolation=0
            )
        ],
        {},
    )
    md = (tmp_path / "bad" / "report.md").read_text()
    assert "0 stable, 1 diverged, 1 failed" in md
    assert "No stable run has a finite error against the reference" in md
    assert "unstable down to the smallest step tried, 0.05 s." in md
    assert error_metrics(bad) == []
    write_report(tmp_path / "empty", [], [], {})
    # parameter values that are not numbers (lists, strings) still group and print
    odd = [
        row(f"o{i}", "jacobi", h, params={"plant.path": v}, ref_max_force_diff=float(h))
        for i, (h, v) in enumerate([(Fraction(1, 100), [1, 2]), (Fraction(1, 50), "circle")])
    ]
    write_report(tmp_path / "odd", odd, [], {})
    assert "path=circle" in (tmp_path / "odd" / "report.md").read_text()
    assert "0 runs" in (tmp_path / "empty" / "report.md").read_text()


@pytest.mark.slow
def test_w_delta_sweep_gives_the_tradeoff_curve(tmp_path):
    ke, depth = 1e4, 1e-3  # N/m, m: delta = Ke h/(Ke + w), drop = Ke h w/(Ke + w)
    rows = []
    for h in (Fraction(1, 1000), Fraction(1, 500)):
        for w in (0.0, 5000.0, 10000.0, 20000.0):
            # the coarser step loses 0.01 N of the drop at w = 20000 (the step-size dependence)
            loss = 0.01 if (w == 20000.0 and h == Fraction(1, 500)) else 0.0
            rows.append(
                row(
                    f"w{w:g}-{h}",
                    "gauss-seidel",
                    h,
                    0,
                    params={"controller.w_delta": w},
                    ref_max_force_diff=100 * float(h),
                    force_drop_in_defect=ke * depth * w / (ke + w) - loss,
                    mean_delta_in_defect=ke * depth / (ke + w),
                )
            )
    config = dict(CONFIG, params={"controller.w_delta": [0.0, 5000.0, 10000.0, 20000.0]})
    lim = StabilityLimit(
        "gauss-seidel k=0, w_delta=5000",
        Fraction(1, 100),
        Fraction(1, 99),
        scheme="gauss-seidel",
        extrapolation=0,
        params={"controller.w_delta": 5000.0},
    )
    # the trade-off is the paper kind's part of the report: without it, no trace of w_delta
    write_report(tmp_path / "generic", rows, [lim], config)
    generic = (tmp_path / "generic" / "report.md").read_text()
    assert (
        "Cooperation gain" not in generic and not (tmp_path / "generic" / "tradeoff.png").exists()
    )
    paths = write_report(tmp_path, rows, [lim], config, extras=REPORT_EXTRAS)
    assert (tmp_path / "tradeoff.png") in paths
    md = (tmp_path / "report.md").read_text()
    assert "## Cooperation gain (w_delta) in the defect" in md
    assert "| 20000 | 0.001 | gauss-seidel | 0 | 6.667 | 0.3333 |" in md
    assert (
        "force drop in the defect goes from 0 to 6.67 N and the mean deviation from 1 to 0.333 mm"
        in md
    )
    assert (
        "over H = 0.001 .. 0.002 s the force drop at one w_delta varies by at most 0.01 N and "
        "the mean deviation by at most 0 mm"
    ) in md
    assert "controller.w_delta = 0.0, 5000.0, 10000.0, 20000.0" in md  # by value, not as text
    # one curve per configuration and w_delta value: each has two steps and order 1
    fits = fitted_orders(rows, "ref_max_force_diff", config)
    assert len(fits) == 4 and all(f["order"] == pytest.approx(1.0) for f in fits)
    assert "gauss-seidel k=0, w_delta=5000" in {f["label"] for f in fits}
    # without the defect keys the report says why there is no curve
    for r in rows:
        del r["force_drop_in_defect"]
    write_report(tmp_path / "no_defect", rows, [], config, extras=REPORT_EXTRAS)
    assert "no trade-off curve" in (tmp_path / "no_defect" / "report.md").read_text()


def _with_reference():
    """A monolithic reference and two runs whose F_n differ from it most at t = 0.1 s (the
    coarse one by 0.5 N), z_D in m."""
    out = {}
    for rid, h, bump in (
        ("monolithic reference", 1e-3, 0.0),
        ("gs-0", 5e-4, 0.01),
        ("gs-3", 4e-3, 0.5),
    ):
        t = np.arange(0.0, 10.0 + h / 2, h)
        a = np.zeros(len(t), dtype=[("time", "f8"), ("plant.F_n", "f8"), ("plant.z_D", "f8")])
        a["time"] = t
        a["plant.F_n"] = (
            10 * (1 - np.exp(-t))
            + bump * np.exp(-(((t - 0.1) / 0.02) ** 2))
            + (1e-4 * bump) * np.sin(t)
        )
        a["plant.z_D"] = 1e-4 * t
        out[rid] = a
    return out


@pytest.mark.slow
def test_signals_show_the_difference_to_the_reference_and_where_it_is_largest(tmp_path):
    from orchestration.study.report import largest_difference, signals_figure

    rows, sig = sweep(), _with_reference()
    units = {"plant.F_n": ("N", 1.0), "plant.z_D": ("mm", 1e3)}  # what the study passes
    config = dict(
        CONFIG, report=dict(PAPER_REPORT, signals=["plant.F_n", "plant.z_D"], units=units)
    )
    where = largest_difference(sig, rows, config)
    assert where["run_id"] == "gs-3" and where["column"] == "plant.F_n"
    assert where["time"] == pytest.approx(0.1, abs=4e-3)
    assert where["value"] == pytest.approx(0.5, rel=0.01) and where["unit"] == "N"
    lo, hi = where["window"]
    assert lo <= 0.1 <= hi and hi - lo <= 0.5
    fig = signals_figure(sig, rows, config)
    axes = fig.axes
    assert len(axes) == 6  # 2 signals x (values, diff, zoom)
    assert [ax.get_ylabel() for ax in axes[::3]] == ["plant.F_n [N]", "plant.z_D [mm]"]
    assert all(ax.get_yscale() == "log" for i, ax in enumerate(axes) if i % 3)
    assert axes[2].get_xlim() == pytest.approx(where["window"])
    zlo, zhi = axes[2].get_ylim()
    assert zlo < 0.01 and zhi > 0.5  # both runs' peaks inside the zoom
    labels = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert "monolithic reference (solve_ivp)" in labels
    assert not any("?" in lab or "n/a" in lab for lab in labels)
    ref_line = [
        ln for ln in axes[0].get_lines() if ln.get_label() == "monolithic reference (solve_ivp)"
    ][0]
    assert ref_line.get_linestyle() == "--" and ref_line.get_zorder() > 2
    write_report(tmp_path / "study", rows, [], config, sig)
    md = (tmp_path / "study" / "report.md").read_text()
    assert "## Where the largest difference is made" in md
    assert "gs-3 differs most from the monolithic reference in plant.F_n: 0.5 N at t = 0.1" in md


def test_two_point_fits_are_flagged_positions_are_in_mm_constant_columns_explained(tmp_path):
    rows = [
        row(
            f"gs-{i}",
            "gauss-seidel",
            h,
            0,
            ref_max_force_diff=300.0 * float(h),
            ref_max_position_diff=2e-3 * float(h) / 1e-3 * 1e-3,
            max_force_error=9.74,
        )
        for i, h in enumerate(STEPS[:2])
    ]
    config = dict(CONFIG, steps=[str(h) for h in STEPS[:2]], schemes=["gauss-seidel"])
    write_report(tmp_path / "s", rows, [], config)
    md = (tmp_path / "s" / "report.md").read_text()
    assert "(2 steps, 0.3 N at H = 0.001 s to 0.15 N at H = 0.0005 s); through 2 points only" in md
    assert (
        "| gauss-seidel k=0 | ref_max_force_diff | 0.0005 .. 0.001 | 2 | 1.00 (2 points, no fit) |"
        in md
    )
    # positions in mm: 2e-3 * H / 1e-3 mm -> 0.002 mm at H = 1 ms
    assert "max |p - p_ref| [mm]" in md
    line = [
        ln for ln in md.splitlines() if ln.startswith("| gauss-seidel k=0 | ref_max_position_diff")
    ][0]
    assert line.split("|")[6].strip() == "0.001" and line.split("|")[7].strip() == "0.002"
    # max |F_d - F_n| is 9.74 N in both runs: left out of the table, with a note
    assert "max |F_d - F_n| [N] is 9.74 in every stable run" in md
    best = md.split("## Best and worst runs")[1].split("## Stability limits")[0]
    assert "| max |F_d - F_n| [N] |" not in best.splitlines()[2]


# ---------------------------------------------------------------------- names and steps as printed
def _report_rows():
    from fractions import Fraction

    rows = []
    for i, (h, e, wall) in enumerate(
        [(Fraction(1, 1000), 0.16, 0.3), (Fraction(1, 500), 0.3, 0.23)]
    ):
        rows.append(
            dict(
                run_id=f"{i:016x}",
                scheme="gauss-seidel",
                step=float(h),
                step_exact=str(h),
                extrapolation=0,
                params={"controller.w_delta": 5000.0},
                status="stable",
                reason="finished",
                fail_time=None,
                ref_max_force_diff=e,
                do_step_calls=int(2 / h),
                wall_time_s=wall,
                real_time_factor=1 / wall,
            )
        )
    rows.append(dict(rows[0], run_id="f" * 16, step=1 / 317 * 2, step_exact="2/317"))
    return rows


def test_a_two_run_study_has_one_best_and_one_worst():
    from orchestration.study.report.markdown import _picks, _Report

    rows = _report_rows()[:2]
    rep = _Report(Path("x"), rows, [], {}, ["ref_max_force_diff"], [])
    assert [w for w, _ in _picks(rep)] == ["1 (best)", "2 (worst)"]


def test_runs_are_named_by_step_scheme_and_parameters_not_hashes():
    from orchestration.study.report.common import run_name
    from orchestration.study.report.signals import _run_label

    rows = _report_rows()
    assert run_name(rows[0]) == "H = 0.001 s, gauss-seidel, k = 0, w_delta = 5000"
    assert run_name(rows[2]).startswith("H = 0.00630915 (2/317) s, gauss-seidel")
    assert rows[0]["run_id"] not in _run_label(rows[0]["run_id"], rows[0])


def test_work_precision_tick_labels_do_not_collide(tmp_path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from orchestration.study.report.plots import _work_panel, plain_log_ticks

    fig = Figure(figsize=(6.4, 4.8))
    ax = fig.add_subplot()
    assert _work_panel(ax, _report_rows()[:2], "ref_max_force_diff", "wall_time_s", [])
    plain_log_ticks(ax)
    FigureCanvasAgg(fig)
    renderer = rendered(fig)
    for axis in (ax.xaxis, ax.yaxis):
        ticks = [t for t in axis.get_ticklabels(which="both") if t.get_text() and t.get_visible()]
        ticks = [t for t in ticks if ax.bbox.x0 - 30 <= t.get_window_extent(renderer).x0]
        boxes = [t.get_window_extent(renderer) for t in ticks]
        assert len(boxes) >= 2 and all("10^" not in t.get_text() for t in ticks)
        for i, a in enumerate(boxes):
            for b in boxes[i + 1 :]:
                assert not overlaps(a, b), [t.get_text() for t in ticks]


@pytest.mark.parametrize("theory", [None, 0.002])
def test_the_stability_map_legend_lists_theory_only_when_drawn(tmp_path, theory):
    from fractions import Fraction

    from matplotlib.figure import Figure

    from orchestration.study.report.plots import _draw_limit, _map_legend
    from orchestration.study.stability import StabilityLimit

    lim = StabilityLimit(
        "gauss-seidel k=0",
        Fraction(1, 500),
        None,
        [(Fraction(1, 500), True, "ok")],
        scheme="gauss-seidel",
        extrapolation=0,
        theory=theory,
    )
    ax = Figure().add_subplot()
    _draw_limit(ax, 0, lim)
    _map_legend(ax, [lim])
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert ("theory" in texts) == (theory is not None)
    dashed = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert len(dashed) == (theory is not None)


def test_the_cli_prints_a_limit_without_none_and_steps_as_decimals():
    from fractions import Fraction

    from orchestration.cli.study import _limit_text
    from orchestration.cosim.grid import step_text
    from orchestration.study.stability import StabilityLimit

    def lim(a, b):
        return StabilityLimit("gs", a, b, [])

    assert _limit_text(lim(Fraction(1, 500), None)) == (
        "0.002 s, the largest step tried (no step tried was unstable)"
    )
    assert _limit_text(lim(Fraction(2, 317), Fraction(1, 150))) == (
        "0.00630915 (2/317) s (first unstable 0.00666667 (1/150) s)"
    )
    assert "None" not in _limit_text(lim(None, Fraction(1, 1000)))
    assert [step_text(s) for s in ("1/1000", "1/8", "2", "1/60")] == [
        "0.001",
        "0.125",
        "2",
        "0.0166667 (1/60)",
    ]


def test_the_report_writes_steps_as_the_command_line_does():
    from orchestration.study.report.common import _h
    from orchestration.study.report.markdown import _ranking_section, _Report, _summary

    rows = _report_rows()
    rep = _Report(Path("x"), rows, [], {}, ["ref_max_force_diff"], [])
    table = "\n".join(_ranking_section(rep))
    assert "| 0.00630915 (2/317) |" in table and "| 0.001 |" in table
    assert "Steps: 0.001 .. 0.00630915 (2/317) s (3 values)" in "\n".join(_summary(rows, {}, []))
    assert _h(2 / 317) == "0.00630915 (2/317)" and _h(float("nan")) == "n/a"


def test_without_a_kind_the_report_names_no_quantity_of_the_paper(tmp_path):
    """The generic labels and units: a study kind brings the paper's (F_n, mm)."""
    rows = [
        row(f"gs-{i}", "gauss-seidel", h, 0, ref_max_position_diff=2.0 * float(h))
        for i, h in enumerate(STEPS[:3])
    ]
    config = {k: v for k, v in CONFIG.items() if k != "report"}
    write_report(tmp_path / "g", rows, [], dict(config, schemes=["gauss-seidel"]))
    md = (tmp_path / "g" / "report.md").read_text()
    assert "Best and worst runs (by max position difference to the reference)" in md
    assert "F_n" not in md and "mm" not in md and "p_ref" not in md
    write_report(tmp_path / "p", rows, [], dict(CONFIG, schemes=["gauss-seidel"]))
    md = (tmp_path / "p" / "report.md").read_text()
    assert "Best and worst runs (by max |p - p_ref| [mm])" in md
