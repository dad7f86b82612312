"""Tests for orchestration.paper.figures: files, content (labels, caption, panels, axis limits after
the start-up transient), the min/max envelope."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
from cli_helpers import robocosim
from figure_helpers import overlaps, rendered

from orchestration.cli.main import main
from orchestration.paper.figures import (
    INSET_LABEL,
    REQUIRED,
    TRANSIENT_S,
    build_figures,
    caption_from_metadata,
    envelope,
    panels,
    start_painters,
    thin_path,
    write_figures,
)

#: every test here draws figures with matplotlib (seconds each): `make test-fast` leaves them out
pytestmark = pytest.mark.plots

NAMES = [
    "path",
    "force",
    "surface",
    "normal_deviation",
    "control_components",
    "task_space_control",
    "errors",
    "weights",
    "joint_moments",
]
FILES = [f"{n}.png" for n in NAMES]


def _fields() -> list[str]:
    names: list[str] = []
    for fields in REQUIRED.values():
        names += [f for f in fields if f not in names]
    return ["time"] + names


def _signals(drop: str | None = None, n: int = 200) -> np.ndarray:
    names = [f for f in _fields() if f != drop]
    out = np.zeros(n, dtype=np.dtype([(f, "f8") for f in names]))
    t = np.linspace(0.0, 10.0, n)
    out["time"] = t
    for k, f in enumerate(names[1:], start=1):
        out[f] = 0.01 * k * np.sin(0.5 * k * t) + 0.001 * k
    if "controller.x_d" in names:
        out["controller.x_d"] = 0.4 + 0.1 * np.cos(0.6 * t)
        out["controller.y_d"] = 0.1 * np.sin(0.6 * t)
        out["plant.x_D"] = out["controller.x_d"] + 0.002 * np.sin(3 * t)
        out["plant.y_D"] = out["controller.y_d"] + 0.002 * np.cos(3 * t)
    if "controller.F_d" in names:
        out["controller.F_d"] = 10.0
    out["plant.F_n"] = 10.0 + np.sin(2 * t)
    out["plant.z_s"] = 0.2 + 0.005 * np.sin(t)
    out["plant.z_D"] = out["plant.z_s"] - 0.001
    out["plant.penetration"] = 0.001
    return out


def test_writes_all_figures(tmp_path):
    out_dir = tmp_path / "figs"
    paths = write_figures(_signals(), out_dir, title="synthetic run")
    assert paths == [out_dir / f for f in FILES]
    for p in paths:
        assert p.is_file()
        data = p.read_bytes()
        assert data.startswith(b"\x89PNG")
        assert len(data) > 5000, p.name


def test_missing_field_raises(tmp_path):
    with pytest.raises(KeyError, match="controller.F_d") as info:
        write_figures(_signals(drop="controller.F_d"), tmp_path)
    assert "'force'" in str(info.value)
    assert not list(tmp_path.iterdir())


def test_non_finite_values_plot(tmp_path):
    sig = _signals()
    sig["plant.F_n"][50:120] = np.nan
    sig["plant.F_n"][150:] = np.inf
    sig["controller.delta"][:] = np.nan
    paths = write_figures(sig, tmp_path)
    assert [p.name for p in paths] == FILES
    assert all(p.read_bytes().startswith(b"\x89PNG") for p in paths)


def _with_transient(n: int = 4000) -> np.ndarray:
    """Tangential errors of 4 mm in the first second, 0.1-0.2 mm on the path afterwards."""
    sig = _signals(n=n)
    t = sig["time"]
    sig["controller.e_x"] = np.where(t < 1.0, -4e-3, 1e-4 * np.sin(t))
    sig["controller.e_y"] = np.where(t < 1.0, 1e-3, 2e-4 * np.cos(t))
    sig["controller.U_PD1"] = np.where(t < 0.5, 8.0, 0.2 * np.sin(t))
    return sig


CAPTION = (
    "system plant = RobotPlant.fmu, controller = CooperativeController.fmu; jacobi, "
    "H = 1/500 s; rates controller = 2; non-default parameters: controller.w_delta = 0"
)


@pytest.fixture(scope="module")
def figures():
    figs = build_figures(_with_transient(), title="synthetic run", caption=CAPTION)
    yield figs


def test_figures_have_their_panels_labels_and_caption(figures):
    assert list(figures) == NAMES
    counts = {
        "path": 2,
        "force": 2,
        "surface": 2,
        "normal_deviation": 1,
        "control_components": 8,
        "task_space_control": 3,
        "errors": 1,
        "weights": 1,
        "joint_moments": 1,
    }
    for name, fig in figures.items():
        assert len(panels(fig)) == counts[name], name
        texts = [" ".join(t.get_text().split()) for t in fig.texts]  # the caption is wrapped
        assert "synthetic run" in texts and CAPTION in texts, name
        for ax in panels(fig):
            assert ax.get_ylabel(), (name, ax)
            # SI units (or a prefixed one) in brackets
            assert ax.get_ylabel().endswith("]"), ax.get_ylabel()
    ylabels = {n: [ax.get_ylabel() for ax in panels(f)] for n, f in figures.items()}
    assert ylabels["task_space_control"] == ["U1 [N]", "U2 [N]", "U3 [N]"]
    assert ylabels["errors"] == ["tangential error [mm]"]
    # the force error is drawn once, in force, not again in errors
    drawn = [
        line.get_label() for f in figures.values() for ax in panels(f) for line in ax.get_lines()
    ]
    assert drawn.count("e_F") == 1


def test_desired_curves_lie_above_the_realised_ones(figures):
    for name in ("path", "force", "surface"):
        for ax in panels(figures[name]):
            lines = ax.get_lines()
            desired = [ln for ln in lines if ln.get_linestyle() == "--"]
            realised = [ln for ln in lines if ln.get_linestyle() == "-"]
            if desired and realised:
                assert min(ln.get_zorder() for ln in desired) > max(
                    ln.get_zorder() for ln in realised
                ), name


def test_in_path_panels_are_scaled_after_the_transient(figures):
    (ax,) = panels(figures["errors"])
    lo, hi = ax.get_ylim()
    # the path's errors span -0.2 .. 0.2 mm; the 4 mm of the transient do not set the range
    assert -0.3 < lo < -0.19 and 0.19 < hi < 0.75, (lo, hi)
    (inset,) = ax.child_axes
    assert inset.get_label() == INSET_LABEL
    assert inset.get_xlim() == (0.0, TRANSIENT_S)
    ilo, ihi = inset.get_ylim()
    assert ilo <= -4.0 and ihi >= 1.0  # the transient in full in the inset
    pd = panels(figures["control_components"])[0]
    assert pd.get_ylabel() == "PD [N]" and pd.get_ylim()[1] < 1.0 and pd.child_axes
    # a panel without a transient keeps matplotlib's own limits and no inset
    (weights,) = panels(figures["weights"])
    assert not weights.child_axes


def test_a_run_shorter_than_twice_the_transient_is_not_rescaled():
    sig = _with_transient()
    sig = sig[sig["time"] <= 1.9 * TRANSIENT_S]
    fig = build_figures(sig)["errors"]
    (ax,) = panels(fig)
    assert not ax.child_axes and ax.get_ylim()[0] < -4.0


@pytest.mark.parametrize("fmt,magic", [("pdf", b"%PDF"), ("svg", b"<?xml")])
def test_vector_formats(tmp_path, fmt, magic):
    paths = write_figures(_signals(), tmp_path, caption=CAPTION, fmt=fmt)
    assert [p.name for p in paths] == [f"{n}.{fmt}" for n in NAMES]
    assert all(p.read_bytes().startswith(magic) for p in paths)
    assert b"non-default" in (tmp_path / "errors.svg").read_bytes() if fmt == "svg" else True


def test_unknown_figure_format_raises(tmp_path):
    with pytest.raises(ValueError, match="'jpg'"):
        write_figures(_signals(), tmp_path, fmt="jpg")


def test_two_processes_write_the_same_files(tmp_path):
    calls = []
    paths = write_figures(_signals(), tmp_path, processes=2, meanwhile=lambda: calls.append(1))
    assert calls == [1]
    assert [p.name for p in paths] == FILES
    assert all(p.read_bytes().startswith(b"\x89PNG") for p in paths)


def test_envelope_keeps_every_peak_and_gap():
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 80.0, 80001)
    y = np.sin(t) + 0.01 * rng.standard_normal(t.size)
    y[12345] = 7.0  # a one-sample spike
    y[50000] = -5.0
    y[60000:60500] = np.nan  # a gap of several columns
    tt, yy = envelope(t, y, 1000)
    assert len(tt) == 2000 and np.all(np.diff(tt) >= 0)
    assert np.nanmax(yy) == 7.0 and np.nanmin(yy) == -5.0
    # every column keeps its own extremes
    cols = np.searchsorted(t, np.linspace(0, 80, 1001)[:-1])
    for a, b in zip(cols[::37], np.r_[cols[1:], len(t)][::37]):
        part = y[a:b]
        if np.isfinite(part).any():
            keep = yy[(tt >= t[a]) & (tt <= t[b - 1])]
            assert np.nanmax(keep) == np.nanmax(part) and np.nanmin(keep) == np.nanmin(part)
    assert np.isnan(yy[(tt > 60.05) & (tt < 60.45)]).all()
    short_t, short_y = envelope(t[:100], y[:100], 1000)
    assert short_t is not None and np.array_equal(short_y, y[:100])


def test_caption_names_scheme_step_rates_and_parameters():
    meta = {
        "system": {
            "instances": [
                {"name": "plant", "fmu": "fmus/RobotPlant.fmu", "parameters": {}},
                {
                    "name": "controller",
                    "fmu": "fmus/CooperativeController.fmu",
                    "parameters": {"w_delta": 0.0, "K_Dn": 12.5},
                },
            ]
        },
        "scheme": "jacobi",
        "step": "1/500",
        "rates": {"plant": 1, "controller": 2},
        "extrapolation": {"plant.u1": 0},
        "decimation": 1,
    }
    cap = caption_from_metadata(meta)
    assert cap == (
        "system plant = RobotPlant.fmu, controller = CooperativeController.fmu; "
        "jacobi, H = 0.002 s; rates controller = 2; non-default parameters: "
        "controller.w_delta = 0, controller.K_Dn = 12.5"
    )
    mono = caption_from_metadata(
        {
            "mode": "monolithic",
            "preset": "paper-table1",
            "overrides": {"plant.mu": 0.2},
            "solver": {"method": "LSODA", "rtol": 1e-8},
        }
    )
    assert "monolithic" in mono and "LSODA rtol 1e-08" in mono
    assert mono.endswith("non-default parameters: preset paper-table1, plant.mu = 0.2")
    adaptive = caption_from_metadata(
        {
            "system": {"instances": []},
            "scheme": "gauss-seidel",
            "step": "adaptive",
            "adaptive": {"min_step": "1/100000", "max_step": "1/100", "rtol": 1e-3, "atol": 1e-4},
        }
    )
    assert "gauss-seidel, adaptive H 0.00001 .. 0.01 s, rtol 0.001, atol 0.0001" in adaptive


def test_thin_path_stays_within_its_spacing_of_the_curve():
    t = np.linspace(0.0, 80.0, 80001)
    x, y = 0.35 + 0.15 * np.cos(t / 12.7), 0.15 * np.sin(t / 12.7) + 1e-4 * np.sin(40 * t)
    x[30000:30010] = np.nan
    tx, ty = thin_path(x, y, 2000)
    assert 1900 < len(tx) < 2100
    assert (tx[0], ty[0], tx[-1], ty[-1]) == (x[0], y[0], x[-1], y[-1])
    assert np.isnan(tx).sum() == 10
    seg = np.hypot(np.diff(x), np.diff(y))
    length = np.nansum(seg)
    ok = np.isfinite(x)
    kept = np.column_stack([tx, ty])[np.isfinite(tx)]
    pts = np.column_stack([x, y])[ok][::97]
    dist = np.min(
        np.hypot(pts[:, None, 0] - kept[None, :, 0], pts[:, None, 1] - kept[None, :, 1]), axis=1
    )
    assert dist.max() <= length / 2000 * 1.01


def test_a_failure_in_the_child_process_is_reported(tmp_path, monkeypatch):
    import orchestration.paper.figures as figures

    def broken(fig, t, s):
        raise ValueError("cannot draw this")

    _, size, grid = figures._FIGURES["control_components"]
    monkeypatch.setitem(figures._FIGURES, "control_components", (broken, size, grid))
    with pytest.raises(RuntimeError, match="ValueError: cannot draw this"):
        write_figures(_signals(), tmp_path, processes=2)
    # the same from painters started before (they draw with the code they were forked with)
    with pytest.raises(RuntimeError, match="ValueError: cannot draw this"):
        write_figures(_signals(), tmp_path / "p", painters=start_painters())


def _bytes(paths) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in paths}


@pytest.mark.slow
def test_painters_draw_the_same_files_as_this_process(tmp_path):
    """Figures made ahead in painters (axes and ticks before the data) are byte for byte those
    drawn here from nothing."""
    here = write_figures(_signals(2000), tmp_path / "here", title="t", caption=CAPTION)
    calls = []
    painters = start_painters()
    there = write_figures(
        _signals(2000),
        tmp_path / "there",
        title="t",
        caption=CAPTION,
        painters=painters,
        meanwhile=lambda: calls.append(1),
    )
    assert calls == [1]
    assert [p.name for p in there] == FILES
    assert _bytes(there) == _bytes(here)
    assert all(w.pid is None for w in painters)  # waited for


@pytest.mark.parametrize("when", ["before its job", "during its job"])
def test_the_share_of_a_killed_painter_is_drawn_here(tmp_path, monkeypatch, when):
    import orchestration.paper.figures as figures

    parent = os.getpid()

    def slow_in_a_painter(draw):
        def drawn(axes, t, s):
            if os.getpid() != parent:
                time.sleep(60)  # killed meanwhile
            draw(axes, t, s)

        return drawn

    for name, (draw, size, grid) in list(figures._FIGURES.items()):
        monkeypatch.setitem(figures._FIGURES, name, (slow_in_a_painter(draw), size, grid))
    painters = start_painters()

    def kill() -> None:
        for w in painters:
            os.kill(w.pid, signal.SIGKILL)
        time.sleep(0.2)

    if when == "before its job":
        kill()
    paths = write_figures(
        _signals(),
        tmp_path,
        painters=painters,
        meanwhile=kill if when != "before its job" else None,
    )
    assert [p.name for p in paths] == FILES
    assert all(p.is_file() and p.read_bytes().startswith(b"\x89PNG") for p in paths)


def test_weights_figure_shows_every_weight_of_each_network():
    """The paper's Fig. 12: the individual weights, from the reference run's states."""
    from controller_src import CooperativeController
    from orchestration.paper.figures import WEIGHT_NETWORKS, build_weights_figure
    from orchestration.paper.monolithic import run_monolithic
    from orchestration.paper.scenario import Scenario

    sc = Scenario.paper("default", stop_time=1.0)
    res = run_monolithic(sc, output_interval=0.01)
    names = CooperativeController(sc.controller).state_names()
    w = res.states[:, -len(names) :]
    weights = {n: w[:, k] for k, n in enumerate(names)}
    fig = build_weights_figure(res.signals["time"], weights, "title", "caption line")
    axes = fig.axes
    assert len(axes) == len(WEIGHT_NETWORKS) == 3
    for ax, (prefix, _) in zip(axes, WEIGHT_NETWORKS):
        mine = [n for n in names if n.startswith(prefix)]
        assert len(ax.get_lines()) == len(mine) == 15
        assert f"{len(mine)} weights" in ax.get_title() and ax.get_ylabel() == "weight [-]"
        assert ax.get_legend() is None
        # each line is the weight itself (its envelope keeps every value of this short run)
        finals = sorted(line.get_ydata()[-1] for line in ax.get_lines())
        assert finals == sorted(weights[n][-1] for n in mine)
        assert any(abs(v) > 1e-3 for v in finals)  # the networks have learnt something
    assert axes[-1].get_xlabel() == "time [s]"
    assert fig._suptitle.get_text() == "title" and fig._supxlabel.get_text() == "caption line"
    with pytest.raises(KeyError, match="W_n_"):
        build_weights_figure(res.signals["time"], {n: weights[n] for n in names[:30]})


@pytest.mark.slow
def test_reference_writes_the_weights_figure(tmp_path):
    r = robocosim("reference", "--stop-time", "0.5", "--output", str(tmp_path / "ref"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "ref" / "figures" / "weights_individual.png").is_file()


# ---------------------------------------------------------------------- captions, defect, legends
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
    renderer = rendered(fig)
    caption = fig._supxlabel
    assert " ".join(caption.get_text().split()) == LONG_CAPTION
    assert caption.get_text().count("\n") >= 1  # wrapped
    box, page = caption.get_window_extent(renderer), fig.bbox
    assert page.x0 <= box.x0 and box.x1 <= page.x1 and page.y0 <= box.y0, (box, page)
    for ax in fig.axes:  # no tick label or axis label runs into it
        for text in ax.get_xticklabels() + [ax.xaxis.label]:
            if text.get_text() and text.get_visible():
                assert not overlaps(text.get_window_extent(renderer), box), text.get_text()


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
    renderer = rendered(fig)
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
                assert not overlaps(label.get_window_extent(renderer), box)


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


def _run(fmu_dir, out, *extra) -> None:
    argv = ["run", "--stop-time", "0.02", "--fmu-dir", str(fmu_dir), "--output", str(out)]
    assert main([*argv, "--no-figures", *extra]) == 0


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
