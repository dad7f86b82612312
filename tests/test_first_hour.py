"""What a new user meets first: the help, the error lines, units in the results, the figures'
text, the study report's names and the documented examples."""

from __future__ import annotations

from pathlib import Path

import pytest

from orchestration.cli.main import build_parser, main


def test_help_is_a_description_with_version_and_commands(capsys):
    parser = build_parser()
    text = parser.format_help()
    assert "``" not in text and "robocosim COMMAND --help" in text
    for name, sub in parser.subcommands.items():
        assert sub.description, name  # every command says what it does above its flags
        assert sub.description in " ".join(sub.format_help().split())
    with pytest.raises(SystemExit) as ended:
        main(["--version"])
    assert ended.value.code == 0
    from orchestration import __version__

    assert capsys.readouterr().out.strip() == f"robocosim {__version__}"


def test_a_bare_robocosim_prints_usage_and_commands_status_2(capsys):
    assert main([]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: robocosim")
    for name in ("run", "adaptive", "reference", "build", "inspect", "export-ssp", "study"):
        assert f"    {name}" in err


def test_flags_state_their_defaults_and_units():
    subs = build_parser().subcommands
    helps = {
        (name, s): a.help
        for name, p in subs.items()
        for a in p._actions
        for s in a.option_strings + ([a.dest] if not a.option_strings else [])
    }
    assert "(default: default)" in helps["run", "--preset"]
    assert "s," in helps["run", "--timeout"] and "default: no limit" in helps["run", "--timeout"]
    assert "default 1" in helps["run", "--rate"]
    assert helps["inspect", "files"]  # the positional says what it takes
    assert ("build", "--fmu-dir") in helps  # like run, adaptive and study
    assert "--output-dir" not in subs["build"].format_help()  # the old name: hidden


def test_build_keeps_its_old_flag_name():
    args = build_parser().parse_args(["build", "--output-dir", "x"])
    assert args.fmu_dir == "x"


@pytest.mark.parametrize(
    "argv, prefix",
    [
        (["run", "--stop-time", "-1"], "robocosim run: error: --stop-time"),  # raised by us
        (["run", "--scheme", "euler"], "robocosim run: error: argument --scheme"),  # argparse
        (["reference", "--output-interval", "0"], "robocosim reference: error: --output-int"),
        (["nope"], "robocosim: error: argument COMMAND: invalid choice"),
    ],
)
def test_one_error_prefix_the_command_s(tmp_path, capsys, argv, prefix):
    try:
        status = main([*argv, "--output", str(tmp_path / "o")])
    except SystemExit as ended:
        status = ended.code
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and err[0].startswith(prefix), err


def test_a_step_that_does_not_fit_is_one_line_before_the_announcement(built_fmus, tmp_path, capsys):
    fmu_dir = next(iter(built_fmus.values())).parent
    argv = ["run", "--step", "0.0003", "--stop-time", "0.01", "--fmu-dir", str(fmu_dir)]
    assert main([*argv, "--output", str(tmp_path / "o")]) == 2
    out, err = capsys.readouterr()
    assert "co-simulation:" not in out, out
    assert len(err.strip().splitlines()) == 1, err
    assert "step 0.0003 s does not fit the interval" in err, err
    assert not (tmp_path / "o").exists()


def _run(fmu_dir, out, *extra) -> None:
    argv = ["run", "--stop-time", "0.02", "--fmu-dir", str(fmu_dir), "--output", str(out)]
    assert main([*argv, "--no-figures", *extra]) == 0


@pytest.mark.parametrize("fmt", ["csv", "npz"])
def test_every_result_format_carries_the_fmus_units(built_fmus, tmp_path, capsys, fmt):
    import json

    from orchestration.cosim.master import cosimulate
    from orchestration.fmi.inspect import declared_units
    from orchestration.output.tables import read_results
    from orchestration.paper.wiring import paper_system

    fmu_dir = next(iter(built_fmus.values())).parent
    out = tmp_path / "o"
    _run(fmu_dir, out, "--format", fmt)
    plant = declared_units(built_fmus["RobotPlant"])
    units = json.loads((out / "metadata.json").read_text())["units"]
    assert units["time"] == "s" and units["plant.F_n"] == plant["F_n"] == "N"
    back = read_results(out / f"results.{fmt}")  # the file itself, not only its folder
    assert back.dtype.names[:2] == ("time", "plant.x_D")
    if fmt == "csv":
        head = (out / "results.csv").read_text().splitlines()[0].split(",")
        assert head[0] == "time [s]" and "plant.F_n [N]" in head
        assert "controller.u1 [N.m]" in head
    frame = cosimulate(paper_system(fmu_dir), "0.001", stop_time=0.005).to_pandas()
    assert frame.attrs["units"]["plant.q1"] == "rad" and frame.attrs["units"]["time"] == "s"


def test_an_old_results_csv_without_units_still_reads(tmp_path):
    from orchestration.output.tables import read_results

    (tmp_path / "results.csv").write_text("time,a.x\n0.0,1.5\n0.1,2.5\n")
    back = read_results(tmp_path)
    assert back.dtype.names == ("time", "a.x") and back["a.x"].tolist() == [1.5, 2.5]
    assert read_results(tmp_path / "results.csv")["time"].tolist() == [0.0, 0.1]


def test_the_reference_declares_the_fmus_units(built_fmus):
    from orchestration.fmi.inspect import declared_units
    from orchestration.paper.monolithic import result_units

    units = result_units()
    for col, unit in declared_units(built_fmus["CooperativeController"]).items():
        if f"controller.{col}" in units:
            assert units[f"controller.{col}"] == unit, col
    assert units["plant.F_n"] == declared_units(built_fmus["RobotPlant"])["F_n"]


def test_a_run_without_the_figures_signals_says_why_in_one_line(built_fmus, tmp_path, capsys):
    fmu_dir = next(iter(built_fmus.values())).parent
    argv = ["run", "--stop-time", "0.01", "--fmu-dir", str(fmu_dir), "--record", "plant.*"]
    assert main([*argv, "--output", str(tmp_path / "o")]) == 0
    notes = [ln for ln in capsys.readouterr().out.splitlines() if "no figures" in ln]
    assert notes == [
        "note: no figures: they plot signals not recorded: controller.x_d, controller.y_d, "
        "controller.F_d, controller.e_F, ... (27 in all)"
    ]
    assert not (tmp_path / "o" / "figures").exists()


# --------------------------------------------------------------------------- figures


def _paper_signals(n: int = 4001, stop: float = 10.0, dip=(4.0, 6.0)):
    """Synthetic paper-system signals; z_s 1 mm below the nominal plane for t in ``dip``."""
    import numpy as np

    from orchestration.paper.figures import REQUIRED

    names = ["time"] + sorted({f for fields in REQUIRED.values() for f in fields})
    sig = np.zeros(n, dtype=[(f, "f8") for f in names])
    t = np.linspace(0.0, stop, n)
    sig["time"] = t
    for k, f in enumerate(names[1:], start=1):
        sig[f] = 0.01 * k * np.sin(0.3 * k * t) + np.where(t < 1.0, 2.0, 0.0)
    sig["plant.z_s"] = 0.1 - np.where((t >= dip[0]) & (t <= dip[1]), 0.001, 0.0) if dip else 0.1
    return sig


def _rendered(fig):
    fig.canvas.draw() if hasattr(fig.canvas, "draw") else None
    return fig.canvas.get_renderer()


def _overlaps(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


LONG_CAPTION = (
    "system plant = RobotPlant.fmu, controller = CooperativeController.fmu; gauss-seidel, "
    "H = 0.001 s; rates controller = 2; non-default parameters: plant.Ke = 20000, plant.mu = 0.2, "
    "controller.F_max = 12, controller.K_Dtau1 = 120, controller.Lambda_n = 3, "
    "controller.w_delta = 5000"
)


@pytest.mark.parametrize("name", ["normal_deviation", "control_components"])
def test_a_long_caption_is_wrapped_inside_the_figure(name):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from orchestration.paper.figures import build_figure

    fig = build_figure(name, _paper_signals(), "title", LONG_CAPTION)
    FigureCanvasAgg(fig)
    renderer = _rendered(fig)
    caption = fig._supxlabel
    assert " ".join(caption.get_text().split()) == LONG_CAPTION
    assert caption.get_text().count("\n") >= 1  # wrapped
    box, page = caption.get_window_extent(renderer), fig.bbox
    assert page.x0 <= box.x0 and box.x1 <= page.x1 and page.y0 <= box.y0, (box, page)
    for ax in fig.axes:  # no tick label or axis label runs into it
        for text in ax.get_xticklabels() + [ax.xaxis.label]:
            if text.get_text() and text.get_visible():
                assert not _overlaps(text.get_window_extent(renderer), box), text.get_text()


@pytest.fixture(scope="module")
def paper_figures():
    from orchestration.paper.figures import build_figures

    return build_figures(_paper_signals())


def test_the_defect_window_is_shaded_in_every_time_panel(paper_figures):
    from orchestration.paper.figures import DEFECT_LABEL, defect_windows, panels

    sig = _paper_signals()
    ((a, b),) = defect_windows(sig["time"], sig["plant.z_s"])
    assert a == pytest.approx(4.0, abs=3e-3) and b == pytest.approx(6.0, abs=3e-3)
    for name, fig in paper_figures.items():
        for ax in panels(fig):
            shades = [p for p in ax.patches if p.get_label() == DEFECT_LABEL]
            if ax.get_xlabel() in ("x [m]",):  # the path in the plane has no time axis
                assert not shades
                continue
            assert len(shades) == 1, (name, ax.get_ylabel())
            x0 = shades[0].get_x()
            assert x0 == pytest.approx(a) and x0 + shades[0].get_width() == pytest.approx(b)
            legend = [t.get_text() for t in ax.get_legend().get_texts()]
            assert DEFECT_LABEL in legend, (name, ax.get_ylabel())
    assert defect_windows(sig["time"], sig["plant.z_s"] * 0 + 0.1) == []


def test_every_panel_names_its_signals_and_time_axes_have_no_margins(paper_figures):
    from orchestration.paper.figures import DEFECT_LABEL, panels

    figs = paper_figures
    right = panels(figs["control_components"])[1::2]
    assert [[t.get_text() for t in ax.get_legend().get_texts()] for ax in right] == [
        [name, DEFECT_LABEL] for name in ("U_PD3", "U_comp3", "U_lambda3", "U_robust3")
    ]
    for name, fig in figs.items():
        for ax in panels(fig):
            if ax.get_xlabel() != "x [m]":
                assert ax.get_xlim() == (0.0, 10.0), (name, ax.get_ylabel())


def test_inset_titles_clear_their_frames_and_the_panel():
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from orchestration.paper.figures import build_figure, panels

    fig = build_figure("control_components", _paper_signals(), "title", "caption")
    FigureCanvasAgg(fig)
    renderer = _rendered(fig)
    insets = [(ax, inset) for ax in panels(fig) for inset in ax.child_axes]
    assert len(insets) == 8
    for ax, inset in insets:
        title = inset.title if inset.title.get_text() else inset._right_title
        box = title.get_window_extent(renderer)
        frame = inset.get_window_extent(renderer)
        assert box.y0 >= frame.y1 - 0.5, (box, frame)  # above the inset's frame
        assert box.y1 <= ax.get_window_extent(renderer).y1  # inside the panel
        for label in inset.get_yticklabels() + [inset.yaxis.get_offset_text()]:
            if label.get_text():
                assert not _overlaps(label.get_window_extent(renderer), box)


def test_a_multirate_run_names_the_slower_instance_in_its_title(built_fmus, tmp_path, capsys):
    import json

    fmu_dir = next(iter(built_fmus.values())).parent
    _run(fmu_dir, tmp_path / "o", "--rate", "controller=2")
    meta = json.loads((tmp_path / "o" / "metadata.json").read_text())
    assert meta["title"] == (
        "co-simulation, preset default, H = 0.001 s, controller at 0.002 s, gauss-seidel"
    )
    out = capsys.readouterr().out
    assert "real-time factor" in out and "simulated s per wall-clock s" in out


def test_reference_counts_the_figures_it_writes_and_says_why_metrics_are_nan(tmp_path, capsys):
    out = tmp_path / "ref"
    assert main(["reference", "--stop-time", "0.1", "--output", str(out)]) == 0
    text = capsys.readouterr().out
    figures = sorted((out / "figures").iterdir())
    assert len(figures) == 10 and f"{len(figures)} figures (png)" in text
    assert "note: the metrics after settling cover t >= 3 s and this run ends at 0.1 s" in text
    from orchestration.output.tables import read_results

    t = read_results(out)["time"]
    assert len(t) == 101 and t[1] == 0.001  # 1 ms rows, as run's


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
    renderer = _rendered(fig)
    for axis in (ax.xaxis, ax.yaxis):
        ticks = [t for t in axis.get_ticklabels(which="both") if t.get_text() and t.get_visible()]
        ticks = [t for t in ticks if ax.bbox.x0 - 30 <= t.get_window_extent(renderer).x0]
        boxes = [t.get_window_extent(renderer) for t in ticks]
        assert len(boxes) >= 2 and all("10^" not in t.get_text() for t in ticks)
        for i, a in enumerate(boxes):
            for b in boxes[i + 1 :]:
                assert not _overlaps(a, b), [t.get_text() for t in ticks]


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
    from orchestration.study.report.common import _h
    from orchestration.study.report.markdown import _ranking_section, _Report, _summary

    rows = _report_rows()
    rep = _Report(Path("x"), rows, [], {}, ["ref_max_force_diff"], [])
    table = "\n".join(_ranking_section(rep))
    assert "| 0.00630915 (2/317) |" in table and "| 0.001 |" in table
    assert "Steps: 0.001 .. 0.00630915 (2/317) s (3 values)" in "\n".join(_summary(rows, {}, []))
    assert _h(2 / 317) == "0.00630915 (2/317)" and _h(float("nan")) == "n/a"


def test_a_bad_adaptive_step_is_one_line_before_the_announcement(built_fmus, tmp_path, capsys):
    fmu_dir = next(iter(built_fmus.values())).parent
    argv = ["adaptive", "--stop-time", "0.01", "--min-step", "0.02", "--fmu-dir", str(fmu_dir)]
    assert main([*argv, "--output", str(tmp_path / "o")]) == 2
    out, err = capsys.readouterr()
    assert "co-simulation:" not in out and len(err.strip().splitlines()) == 1, (out, err)
    assert err.startswith("robocosim adaptive: error:") and not (tmp_path / "o").exists()
