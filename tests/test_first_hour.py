"""What a new user meets first: the help, the error lines, units in the results, the figures'
text, the study report's names and the documented examples."""

from __future__ import annotations

from pathlib import Path

import pytest
from figure_helpers import overlaps, rendered

# --------------------------------------------------------------------------- study report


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
    from orchestration.study.report import _picks, _Report

    rows = _report_rows()[:2]
    rep = _Report(Path("x"), rows, [], {}, ["ref_max_force_diff"], [])
    assert [w for w, _ in _picks(rep)] == ["1 (best)", "2 (worst)"]


def test_runs_are_named_by_step_scheme_and_parameters_not_hashes():
    from orchestration.study.report import _run_label, run_name

    rows = _report_rows()
    assert run_name(rows[0]) == "H = 0.001 s, gauss-seidel, k = 0, w_delta = 5000"
    assert run_name(rows[2]).startswith("H = 0.00630915 (2/317) s, gauss-seidel")
    assert rows[0]["run_id"] not in _run_label(rows[0]["run_id"], rows[0])


def test_work_precision_tick_labels_do_not_collide(tmp_path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from orchestration.study.report import _work_panel, plain_log_ticks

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

    from orchestration.study.report import _draw_limit, _map_legend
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


# --------------------------------------------------------------------------- study files


def test_the_documented_study_file_parses():
    import textwrap
    import tomllib

    from orchestration.study import config

    block = config.__doc__.split("every key optional)::")[1].split("\n\n\n")[0]
    data = tomllib.loads(textwrap.dedent(block))
    cfg = config.StudyConfig.from_dict(data, Path("/somewhere"), "documented")
    assert cfg.stability and cfg.stability_lo == 1e-4 and cfg.stability_rel_tol == 0.01
    assert cfg.params == {"controller.w_delta": [0, 5000, 10000, 20000]}
    spec = config.MetricSpec.from_dict(config.GENERIC_METRICS, cfg.metric_overrides)
    assert spec.window == [0.02, 80.0] and spec.settle_time == 3.0
    assert config.MetricSpec.from_dict(config.GENERIC_METRICS, {}).window == [0.02]
    with pytest.raises(Exception, match=r"metrics.window \[0.5, 0.1\]"):
        config.MetricSpec.from_dict(config.GENERIC_METRICS, {"window": [0.5, 0.1]})


def test_reference_differences_in_the_window_leave_the_start_up_out():
    import numpy as np

    from orchestration.study.config import GENERIC_METRICS, MetricSpec
    from orchestration.study.metrics import reference_diffs

    t = np.linspace(0.0, 1.0, 1001)
    ref = {"time": t, "p.F": np.zeros_like(t)}
    # 5 N in the first 20 ms (the start-up), 0.1 N after
    run = {"time": t, "p.F": np.where(t < 0.02, 5.0, 0.1)}
    spec = MetricSpec.from_dict(GENERIC_METRICS, {"force": ["p.F"]})
    d = reference_diffs(run, ref, spec)
    assert d["ref_max_force_diff"] == 5.0 and d["ref_max_force_diff_window"] == 0.1
    spec.window = [0.0, 0.01]
    assert reference_diffs(run, ref, spec)["ref_max_force_diff_window"] == 5.0


@pytest.mark.slow  # three studies, each starting its worker
def test_a_study_folder_reruns_from_its_cache_where_it_is_and_moved(tmp_path):
    import json
    import os
    import shutil
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from cli_helpers import robocosim
    from script_fmus import build_test_fmus
    from system_files import loop_toml

    work = tmp_path / "a"
    work.mkdir()
    fmus = build_test_fmus(work)
    loop_toml(work / "loop.toml", fmus["integrator"].name, fmus["gain"].name)
    args = ["--steps", "1/10", "--schemes", "gauss-seidel", "--extrapolation", "0", "--no-report"]
    first = robocosim("study", "--system", "loop.toml", *args, "--output", "s1", cwd=work)
    assert first.returncode == 0, first.stderr
    cfg = json.loads((work / "s1" / "config.json").read_text())
    assert cfg["output"] == "." and cfg["system"] == os.path.join("..", "loop.toml")
    assert not any(str(v).startswith("/") for v in (cfg["fmu_dir"], cfg["system"]))
    again = robocosim("study", "--config", "s1/config.json", "--no-report", cwd=work)
    assert again.returncode == 0 and "1 from the cache" in again.stdout, again.stdout
    assert not (work / "s1" / "s1").exists()  # the folder itself, not one inside it
    moved = tmp_path / "elsewhere"
    shutil.copytree(work, moved)
    shutil.rmtree(work)  # nothing refers back to where it was
    there = robocosim("study", "--config", "s1/config.json", "--no-report", cwd=moved)
    assert there.returncode == 0 and "1 from the cache" in there.stdout, there.stdout + there.stderr


def test_the_report_writes_steps_as_the_command_line_does():
    from orchestration.study.report import _h, _ranking_section, _Report, _summary

    rows = _report_rows()
    rep = _Report(Path("x"), rows, [], {}, ["ref_max_force_diff"], [])
    table = "\n".join(_ranking_section(rep))
    assert "| 0.00630915 (2/317) |" in table and "| 0.001 |" in table
    assert "Steps: 0.001 .. 0.00630915 (2/317) s (3 values)" in "\n".join(_summary(rows, {}, []))
    assert _h(2 / 317) == "0.00630915 (2/317)" and _h(float("nan")) == "n/a"
