"""Result figures, counterparts of the paper's Section 6 (Figs. 7-12), as PNG, PDF or SVG.

* ``path``: desired and realised path, in the plane and over time;
* ``force``: desired and measured normal force, and the force error;
* ``surface``: surface and tool height, surface deformation;
* ``normal_deviation``: the tool's deviation from the normal, delta;
* ``control_components``: the task-space control's components (PD, compensation,
  interaction-force compensation, robust term), tangential and normal;
* ``task_space_control``: the task-space control U1-U3 (the paper's Fig. 9);
* ``errors``: the tangential tracking errors e_x, e_y (the force error is in ``force``);
* ``weights``: the neural networks' weight norms ||W_tau||, ||W_n||. The paper's Fig. 12 shows the
  individual weights; the controller FMU outputs only the two norms, so this figure shows those;
* ``joint_moments``: the joint moments u1-u3.

Every line is drawn as its min/max envelope per pixel column (every peak stays, 2 points a column
instead of one per recorded row); the path in the plane keeps a point per 1/8000 of its length.
In a run of at least twice :data:`TRANSIENT_S`, a panel whose start-up transient
(t < :data:`TRANSIENT_S`) would set its y-range is scaled to the path after it, and the transient
is drawn in an inset (axes label ``"transient"``). Desired curves are dashed and drawn above the
realised ones. Every time panel spans the run without margins and shades the intervals in which
the tool is over the surface's depression (:func:`defect_windows`, legend :data:`DEFECT_LABEL`).
A caption, wrapped to the figure's width, names the system, scheme, step, rates and every
non-default parameter.

Matplotlib is imported when figures are drawn, not with this module: ``robocosim run`` looks up
:data:`REQUIRED` here to decide whether the columns allow figures at all.
"""

from __future__ import annotations

import functools
import pathlib
from typing import Callable

import numpy as np

from orchestration.paper.metrics import (
    SETTLE_TIME_S as TRANSIENT_S,  # the start-up transient, s
)

__all__ = [
    "REQUIRED",
    "FORMATS",
    "TRANSIENT_S",
    "build_figure",
    "build_figures",
    "write_figures",
    "start_painters",
    "warm_up",
    "caption_from_metadata",
    "envelope",
    "thin_path",
    "panels",
]

DPI = 120
MM = 1e3  # m -> mm
FORMATS = ("png", "pdf", "svg")
COLUMNS = 2000  # envelope columns per line (more than any axes is wide in pixels)
INSET_LABEL = "transient"
_DESIRED_Z, _REALISED_Z = 3, 2
# a title's height given (where matplotlib puts it anyway): it then skips placing it above every
# inset's tick labels, which measures them all (a twentieth of the drawing time)
_TITLE_Y = 1.0
# characters of an x-small caption line per inch of figure width (DejaVu Sans at 6.9 pt: about
# 0.55 em a character, with the figure's side margins left free)
_CAPTION_CHARS_PER_INCH = 16

# Fields each figure needs (the time axis is checked for every figure).
REQUIRED: dict[str, tuple[str, ...]] = {
    "path": ("controller.x_d", "controller.y_d", "plant.x_D", "plant.y_D"),
    "force": ("plant.F_n", "controller.F_d", "controller.e_F"),
    "surface": ("plant.z_s", "plant.z_D", "plant.penetration"),
    "normal_deviation": ("controller.delta",),
    "control_components": tuple(
        f"controller.U_{k}{i}" for k in ("PD", "comp", "lambda", "robust") for i in (1, 2, 3)
    ),
    "task_space_control": ("controller.U1", "controller.U2", "controller.U3"),
    "errors": ("controller.e_x", "controller.e_y"),
    "weights": ("controller.W_tau_norm", "controller.W_n_norm"),
    "joint_moments": ("controller.u1", "controller.u2", "controller.u3"),
}


def envelope(t: np.ndarray, y: np.ndarray, columns: int = COLUMNS) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` reduced to its minimum and maximum in each of ``columns`` equal time columns
    (NaN left out; a column of NaN only stays NaN, a gap). The points of a column are in the
    order the signal passes them (falling: maximum first), so a line through them covers what a
    line through every point covers in that column. Short signals come back unchanged."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(t) <= 2 * columns or not (np.isfinite(t[0]) and np.isfinite(t[-1])) or t[-1] <= t[0]:
        return t, y
    edges = np.linspace(t[0], t[-1], columns + 1)[:-1]
    starts = np.unique(np.searchsorted(t, edges, side="left"))
    ends = np.r_[starts[1:], len(t)] - 1
    with np.errstate(invalid="ignore"):
        lo = np.fmin.reduceat(y, starts)
        hi = np.fmax.reduceat(y, starts)
    falling = y[starts] > y[ends]
    first = np.where(falling, hi, lo)
    second = np.where(falling, lo, hi)
    tt = np.empty(2 * len(starts))
    yy = np.empty(2 * len(starts))
    tt[0::2], tt[1::2] = t[starts], t[ends]
    yy[0::2], yy[1::2] = first, second
    return tt, yy


def thin_path(
    x: np.ndarray, y: np.ndarray, points: int = 4 * COLUMNS
) -> tuple[np.ndarray, np.ndarray]:
    """A plane curve reduced to a point every ``L / points`` of its arc length ``L`` (each left-out
    point lies within that distance of a kept one), its ends and its gaps (non-finite points and
    their neighbours) kept."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(x) <= points:
        return x, y
    seg = np.hypot(np.diff(x), np.diff(y))
    bad = ~np.isfinite(seg)
    seg[bad] = 0.0
    arc = np.r_[0.0, np.cumsum(seg)]
    step = arc[-1] / points
    keep = np.zeros(len(x), bool)
    if step > 0:
        keep[1:] = np.diff(np.floor(arc / step)) != 0
    keep[[0, -1]] = True
    keep[:-1] |= bad
    keep[1:] |= bad
    return x[keep], y[keep]


class _Signals:
    """Field access returning float arrays with non-finite values replaced by NaN (plot gaps)."""

    def __init__(self, signals: np.ndarray) -> None:
        self._s = signals

    def __call__(self, name: str, scale: float = 1.0) -> np.ndarray:
        y = np.asarray(self._s[name], dtype=float) * scale
        return np.where(np.isfinite(y), y, np.nan)


def _line(ax, t: np.ndarray, y: np.ndarray, label: str, desired: bool = False) -> None:
    """A time series (its envelope); the full series is kept on the axes for the inset."""
    tt, yy = envelope(t, y)
    ax.plot(
        tt,
        yy,
        "--" if desired else "-",
        label=label,
        lw=1.2,
        zorder=_DESIRED_Z if desired else _REALISED_Z,
    )
    if not hasattr(ax, "_series"):
        ax._series = []
    ax._series.append((t, y, label, desired, ax.get_lines()[-1].get_color()))


def _range(ys: list[np.ndarray]) -> tuple[float, float] | None:
    finite = [y[np.isfinite(y)] for y in ys]
    finite = [y for y in finite if y.size]
    if not finite:
        return None
    return min(float(y.min()) for y in finite), max(float(y.max()) for y in finite)


def _scale_after_transient(ax) -> None:
    """Scale a time panel to t >= TRANSIENT_S when the transient would set its range (more than
    1.5 times the later span) and the run lasts at least twice the transient, and draw
    t < TRANSIENT_S in an inset in the upper right."""
    series = getattr(ax, "_series", [])
    if not series:
        return
    t = series[0][0]
    after = t >= TRANSIENT_S
    if not after.any() or after.all() or t[-1] < 2 * TRANSIENT_S:
        return  # no transient, or a run too short to have a path after it
    late = _late_range(series, after)
    if late is None:
        return
    span = late[1] - late[0]
    span = span if span > 0 else max(abs(late[0]), 1e-12)
    # the data fill the lower half: the legend (upper left) and the inset (upper right) above
    ax.set_ylim(late[0] - 0.05 * span, late[1] + 1.2 * span)
    ax.set_xlim(t[0], t[-1])
    _transient_inset(ax, series, t)


def _late_range(series, after: np.ndarray) -> tuple[float, float] | None:
    """The range of the series after the transient, if the transient would set the panel's range
    (more than 1.5 times the later span); else None."""
    whole = _range([s[1] for s in series])
    late = _range([s[1][after] for s in series])
    if whole is None or late is None:
        return None
    if not (whole[1] - whole[0] > 1.5 * (late[1] - late[0])):
        return None
    return late


def _transient_inset(ax, series, t: np.ndarray) -> None:
    """t < TRANSIENT_S of every series in an inset in the upper right of ``ax``."""
    inset = ax.inset_axes([0.62, 0.52, 0.36, 0.34])  # its title inside the panel
    inset.set_label(INSET_LABEL)
    before = t <= TRANSIENT_S
    for tt, y, label, desired, color in series:
        inset.plot(
            *envelope(tt[before], y[before], 400),
            "--" if desired else "-",
            lw=0.9,
            color=color,
            zorder=_DESIRED_Z if desired else _REALISED_Z,
        )
    inset.set_xlim(t[0], TRANSIENT_S)
    # at the right, clear of the frame and of a y multiplier (1e-5) at the left
    inset.set_title(
        f"start-up, t < {TRANSIENT_S:g} s", fontsize="x-small", pad=4, y=_TITLE_Y, loc="right"
    )
    inset.tick_params(labelsize="x-small")
    inset.grid(True, alpha=0.3)


def _finish(ax, ylabel: str, xlabel: str = "time [s]") -> None:
    if xlabel.startswith("time"):
        series = getattr(ax, "_series", [])
        if series:  # the run's interval, no margins: every time panel alike
            ax.set_xlim(series[0][0][0], series[0][0][-1])
        _scale_after_transient(ax)
    if ax.get_shared_x_axes().get_siblings(ax) != [ax] and not ax.get_subplotspec().is_last_row():
        xlabel = ""  # shared time axis: label only the bottom row
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.locator_params(nbins=6)  # fewer tick objects: they are most of the drawing time
    if len(ax.get_lines()) > 1:
        _legend(ax)


def _legend(ax) -> None:
    ax.legend(loc="upper left" if ax.child_axes else "best", fontsize="small")


def defect_windows(t: np.ndarray, z_s: np.ndarray) -> list[tuple[float, float]]:
    """The time intervals in which the tool is over the surface's depression: z_s below its
    nominal plane (its maximum), as (start, end) pairs, s."""
    finite = np.isfinite(z_s)
    if not finite.any():
        return []
    below = finite & (z_s < np.max(z_s[finite]) - 1e-12)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], below.astype(np.int8), [0]))))
    return [(float(t[a]), float(t[min(b, len(t) - 1)])) for a, b in zip(edges[::2], edges[1::2])]


DEFECT_LABEL = "over the defect"


def _shade_defect(fig, windows: list[tuple[float, float]]) -> None:
    """Shade ``windows`` (:func:`defect_windows`) in every time panel, named in its legend."""
    for ax in panels(fig):
        if not hasattr(ax, "_series"):
            continue  # not a time axis (the path in the plane)
        for k, (a, b) in enumerate(windows):
            label = DEFECT_LABEL if k == 0 else None
            ax.axvspan(a, b, color="0.85", zorder=0, lw=0, label=label)
        if ax.get_legend() is not None or windows:
            _legend(ax)


def _path(axes, t, s) -> None:
    ax1, ax2 = axes
    ax1.plot(*thin_path(s("plant.x_D"), s("plant.y_D")), "-", label="realised", zorder=_REALISED_Z)
    ax1.plot(
        *thin_path(s("controller.x_d"), s("controller.y_d")),
        "--",
        label="desired",
        zorder=_DESIRED_Z,
    )
    ax1.set_aspect("equal", adjustable="datalim")
    _finish(ax1, "y [m]", "x [m]")
    _line(ax2, t, s("plant.x_D"), "x_D")
    _line(ax2, t, s("controller.x_d"), "x_d", True)
    _line(ax2, t, s("plant.y_D"), "y_D")
    _line(ax2, t, s("controller.y_d"), "y_d", True)
    _finish(ax2, "position [m]")


def _force(axes, t, s) -> None:
    ax1, ax2 = axes
    _line(ax1, t, s("plant.F_n"), "F_n (measured)")
    _line(ax1, t, s("controller.F_d"), "F_d (desired)", True)
    _finish(ax1, "normal force [N]")
    _line(ax2, t, s("controller.e_F"), "e_F")
    _finish(ax2, "force error e_F [N]")


def _surface(axes, t, s) -> None:
    ax1, ax2 = axes
    z_s = s("plant.z_s")
    finite = z_s[np.isfinite(z_s)]
    z0 = finite[0] if finite.size else 0.0
    _line(ax1, t, (s("plant.z_D") - z0) * MM, "z_D (tool)")
    _line(ax1, t, (z_s - z0) * MM, "z_s (surface)", True)
    _finish(ax1, "height rel. to initial z_s [mm]")
    _line(ax2, t, s("plant.penetration", MM), "penetration")
    _finish(ax2, "deformation [mm]")


def _normal_deviation(ax, t, s) -> None:
    _line(ax, t, s("controller.delta", MM), "delta")
    _finish(ax, "normal deviation delta [mm]")


def _control_components(axes, t, s) -> None:
    rows = (
        ("PD", "PD"),
        ("comp", "compensation"),
        ("lambda", "interaction-force comp."),
        ("robust", "robust"),
    )
    for (key, name), (ax_t, ax_n) in zip(rows, axes):
        _line(ax_t, t, s(f"controller.U_{key}1"), f"U_{key}1")
        _line(ax_t, t, s(f"controller.U_{key}2"), f"U_{key}2")
        _finish(ax_t, f"{name} [N]")
        _line(ax_n, t, s(f"controller.U_{key}3"), f"U_{key}3")
        _finish(ax_n, f"{name} [N]")
        _legend(ax_n)  # one line, named as in the left column
    axes[0, 0].set_title("tangential", y=_TITLE_Y)
    axes[0, 1].set_title("normal", y=_TITLE_Y)


def _task_space_control(axes, t, s) -> None:
    for i, ax in enumerate(axes, start=1):
        _line(ax, t, s(f"controller.U{i}"), f"U{i}")
        _finish(ax, f"U{i} [N]")
    axes[0].set_title("task-space control (tangential U1, U2; normal U3)", y=_TITLE_Y)


def _errors(ax, t, s) -> None:
    _line(ax, t, s("controller.e_x", MM), "e_x")
    _line(ax, t, s("controller.e_y", MM), "e_y")
    _finish(ax, "tangential error [mm]")


def _weights(ax, t, s) -> None:
    _line(ax, t, s("controller.W_tau_norm"), "||W_tau||")
    _line(ax, t, s("controller.W_n_norm"), "||W_n||")
    _finish(ax, "weight norm [-]")


def _joint_moments(ax, t, s) -> None:
    for i in (1, 2, 3):
        _line(ax, t, s(f"controller.u{i}"), f"u{i}")
    _finish(ax, "joint moment [N m]")


#: each figure: its drawing function (given the axes of the grid), size in inches, and grid of
#: panels (rows, columns, shared time axis)
_FIGURES: dict[str, tuple[Callable, tuple[float, float], tuple[int, int, bool]]] = {
    "path": (_path, (11, 5), (1, 2, False)),
    "force": (_force, (8, 6), (2, 1, True)),
    "surface": (_surface, (8, 6), (2, 1, True)),
    "normal_deviation": (_normal_deviation, (8, 4), (1, 1, False)),
    "control_components": (_control_components, (11, 10), (4, 2, True)),
    "task_space_control": (_task_space_control, (8, 7), (3, 1, True)),
    "errors": (_errors, (8, 4), (1, 1, False)),
    "weights": (_weights, (8, 4), (1, 1, False)),
    "joint_moments": (_joint_moments, (8, 4), (1, 1, False)),
}


def _format_value(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def caption_from_metadata(meta: dict) -> str:
    """One line: the system, the scheme and step (or the solver), the rates that are not 1 and
    every non-default parameter, from a run's ``metadata.json`` content."""
    if meta.get("mode") == "monolithic":
        parts, params = _monolithic_caption(meta)
    else:
        parts, params = _cosim_caption(meta)
    parts.append("non-default parameters: " + (", ".join(params) if params else "none"))
    return "; ".join(parts)


def _monolithic_caption(meta: dict) -> tuple[list[str], list[str]]:
    """(caption parts, non-default parameters) of a monolithic run."""
    solver = meta.get("solver") or {}
    parts = [
        "monolithic reference (plant and controller as one ODE), solve_ivp "
        f"{solver.get('method', '?')} rtol {_format_value(solver.get('rtol', '?'))}"
    ]
    params = [f"{k} = {_format_value(v)}" for k, v in (meta.get("overrides") or {}).items()]
    if meta.get("preset", "default") != "default":
        params.insert(0, f"preset {meta['preset']}")
    return parts, params


def _cosim_caption(meta: dict) -> tuple[list[str], list[str]]:
    """(caption parts, non-default parameters) of a co-simulation."""
    instances = (meta.get("system") or {}).get("instances", [])
    parts = [
        "system "
        + ", ".join(f"{i['name']} = {pathlib.Path(str(i['fmu'])).name}" for i in instances),
        f"{meta.get('scheme', '?')}, {_step_text(meta)}",
    ]
    parts += _options_text(meta)
    params = [
        f"{i['name']}.{k} = {_format_value(v)}"
        for i in instances
        for k, v in (i.get("parameters") or {}).items()
    ]
    return parts, params


def _options_text(meta: dict) -> list[str]:
    """The caption parts of a co-simulation's rates, input extrapolation and decimation, where
    they are not the defaults."""
    parts = []
    rates = {k: v for k, v in (meta.get("rates") or {}).items() if v != 1}
    if rates:
        parts.append("rates " + ", ".join(f"{k} = {v}" for k, v in rates.items()))
    extrap = {k: v for k, v in (meta.get("extrapolation") or {}).items() if v}
    if extrap:
        orders = sorted(set(extrap.values()))
        parts.append("input extrapolation order " + "/".join(map(str, orders)))
    if meta.get("decimation", 1) != 1:
        parts.append(f"every {meta['decimation']}th point recorded")
    return parts


def _step_text(meta: dict) -> str:
    """The communication step of a co-simulation: fixed, or the adaptive range and tolerances."""
    from orchestration.cosim.grid import step_text

    def h(step) -> str:
        return "?" if step is None else step_text(step)

    if "adaptive" not in meta:
        return f"H = {h(meta.get('step'))} s"
    a = meta["adaptive"]
    return (
        f"adaptive H {h(a.get('min_step'))} .. {h(a.get('max_step'))} s, "
        f"rtol {_format_value(a.get('rtol', '?'))}, "
        f"atol {_format_value(a.get('atol', '?'))}"
    )


def panels(fig) -> list:
    """The figure's panels: its axes without the transient insets."""
    return [ax for ax in fig.axes if ax.get_label() != INSET_LABEL]


def _check(signals: np.ndarray, names) -> None:
    have = set(signals.dtype.names or ())
    for name in names:
        for field in ("time",) + REQUIRED[name]:
            if field not in have:
                raise KeyError(
                    f"field {field!r} needed for figure {name!r} is missing from the signals"
                )


def _layout(fig, title: bool, caption_lines: int) -> None:
    """Fixed margins in inches (a third of the time of matplotlib's layout engines, which
    measure every text first), ``caption_lines`` lines of caption below."""
    w, h = fig.get_size_inches()
    top = 0.6 if title else 0.3
    if any(ax.get_title() for ax in panels(fig)):
        top += 0.2
    bottom = 0.55 + (0.1 + 0.13 * caption_lines if caption_lines else 0.0)
    fig.subplots_adjust(
        left=1.15 / w,
        right=1 - 0.25 / w,
        bottom=bottom / h,
        top=1 - top / h,
        wspace=1.3 / w * 4,
        hspace=0.45 / h * 4,
    )


def _skeleton(name: str, ticks: int = 0):
    """The figure ``name`` before anything is drawn: (Figure, its axes as ``fig.subplots``
    returns them), each axis with ``ticks`` tick objects made ahead (they are reused)."""
    from matplotlib.figure import Figure

    _, size, (rows, cols, sharex) = _FIGURES[name]
    fig = Figure(figsize=size, dpi=DPI)
    axes = fig.subplots(rows, cols, sharex=sharex)
    for ax in np.ravel(axes) if ticks else ():
        ax.xaxis.get_major_ticks(ticks)
        ax.yaxis.get_major_ticks(ticks)
    return fig, axes


def build_figure(name: str, signals: np.ndarray, title: str = "", caption: str = "", skeleton=None):
    """The figure ``name`` (a key of :data:`REQUIRED`) as a matplotlib Figure (no pyplot: the
    caller owns it; nothing global is kept). ``skeleton``: its (Figure, axes) made ahead by
    :func:`_skeleton`."""
    _check(signals, [name])
    draw, size, _ = _FIGURES[name]
    fig, axes = skeleton if skeleton is not None else _skeleton(name)
    s = _Signals(signals)
    draw(axes, s("time"), s)
    if "plant.z_s" in (signals.dtype.names or ()):
        _shade_defect(fig, defect_windows(s("time"), s("plant.z_s")))
    _titles(fig, size, title, caption)
    return fig


def _titles(fig, size, title: str, caption: str) -> None:
    """The title and the caption, wrapped to the figure's width; the margins that fit them."""
    import textwrap

    if title:
        fig.suptitle(title, y=1 - 0.12 / size[1], va="top")
    lines = (
        textwrap.wrap(caption, int(size[0] * _CAPTION_CHARS_PER_INCH), break_on_hyphens=False)
        if caption
        else []
    )
    if lines:
        fig.supxlabel("\n".join(lines), y=0.06 / size[1], va="bottom", fontsize="x-small")
    _layout(fig, bool(title), len(lines))


def build_figures(signals: np.ndarray, title: str = "", caption: str = "") -> dict:
    """Every figure, name -> matplotlib Figure, in the order of :data:`REQUIRED`."""
    _check(signals, REQUIRED)
    return {name: build_figure(name, signals, title, caption) for name in _FIGURES}


def _save(names, signals, out: pathlib.Path, title: str, caption: str, fmt: str) -> None:
    # zlib level 1: a third of the default level's time, files about 10 % larger
    extra = {"pil_kwargs": {"compress_level": 1}} if fmt == "png" else {}
    for name in names:
        fig = build_figure(name, signals, title, caption, _PREPARED.pop(name, None))
        fig.savefig(out / f"{name}.{fmt}", dpi=DPI, **extra)


def _share(names: list[str], head_start: int, ways: int = 2) -> list[list[str]]:
    """Split the figures by their panel counts into ``ways`` shares, the last starting
    ``head_start`` panels behind (it has other work)."""
    weight = {"path": 2, "force": 2, "surface": 2, "control_components": 8, "task_space_control": 3}
    shares: list[list[str]] = [[] for _ in range(ways)]
    load = [0] * (ways - 1) + [head_start]
    for name in sorted(names, key=lambda n: -weight.get(n, 1)):
        k = load.index(min(load))
        shares[k].append(name)
        load[k] += weight.get(name, 1)
    return shares


#: figures made ahead in this process (a painter's, by :func:`warm_up`), name -> skeleton
_PREPARED: dict[str, tuple] = {}
_TICKS_AHEAD = 8  # tick objects made ahead per axis (nbins=6 needs at most 8)


def warm_up(names=()) -> None:
    """Import matplotlib and draw a small figure once (Agg, fonts, text layout, the PNG encoder),
    and make the figures ``names`` ahead, up to their data: what a :func:`start_painters`
    process does while the run steps."""
    import io

    from matplotlib.figure import Figure

    fig = Figure(figsize=(3, 2), dpi=DPI)
    ax = fig.add_subplot()
    ax.plot([0.0, 1.0], [0.0, 1.0], "--", label="desired")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right", fontsize="small")
    fig.suptitle("warm-up")
    fig.supxlabel("caption", fontsize="x-small")
    fig.savefig(io.BytesIO(), format="png", pil_kwargs={"compress_level": 1})
    for name in names:
        _PREPARED[name] = _skeleton(name, _TICKS_AHEAD)


def start_painters(n: int = 2) -> list:
    """``n`` processes forked now (Linux; none elsewhere) that import matplotlib, warm it up and
    make their share of the figures ahead while a run steps, for :func:`write_figures` to draw
    in when the results are there."""
    from orchestration.output.workers import Worker, forking

    if not forking():
        return []
    return [Worker(functools.partial(warm_up, share)) for share in _share(list(_FIGURES), 0, n)]


def _columns_of(signals: np.ndarray, names) -> np.ndarray:
    """The columns the figures ``names`` draw, packed (what a painter is sent)."""
    fields = ["time"] + sorted({f for n in names for f in REQUIRED[n]} | {"plant.z_s"})
    out = np.empty(len(signals), dtype=[(f, signals.dtype[f]) for f in fields])
    for f in fields:
        out[f] = signals[f]
    return out


def _draw_in(painters: list, names, signals, out, title, caption, fmt, meanwhile) -> None:
    """Draw ``names`` in the started ``painters`` (a share each) while ``meanwhile()`` runs here;
    a share whose painter is gone is drawn here."""
    shares = _share(names, 0, len(painters))
    args = (signals, out, title, caption, fmt)
    sent, left = [], []
    for w, share in zip(painters, shares):
        if w.submit(_save, share, _columns_of(signals, share), *args[1:]):
            sent.append((w, share))
        else:
            left.append(share)
    try:
        if meanwhile is not None:
            meanwhile()
    finally:
        reports = [(w.wait(), share) for w, share in sent]
    failures = [r for r, _ in reports if r]
    if failures:
        raise RuntimeError(f"drawing figures failed: {failures[0]}")
    for share in left + [share for r, share in reports if r is None]:
        _save(share, *args)


def write_figures(
    signals: np.ndarray,
    out_dir: str | pathlib.Path,
    title: str = "",
    caption: str = "",
    fmt: str = "png",
    processes: int = 1,
    meanwhile: Callable[[], object] | None = None,
    painters: list | None = None,
) -> list[pathlib.Path]:
    """Write the result figures, ``<name>.<fmt>`` in the order of :data:`REQUIRED`; return their
    paths.

    ``signals`` is a structured array of results: field ``time`` (s) and fields
    ``plant.<name>`` / ``controller.<name>`` in SI units; ``out_dir`` is created if missing.
    ``title`` is every figure's suptitle, ``caption`` a line under it (e.g. from
    :func:`caption_from_metadata`; none if empty), ``fmt`` one of :data:`FORMATS`. With
    ``processes=2`` a share of the figures is drawn in a forked child process (on Linux), the rest
    here, after ``meanwhile()`` (e.g. writing the results file while the child draws). With
    ``painters`` (from :func:`start_painters`, forked before the run) the figures are drawn in
    those, a share each, while ``meanwhile()`` runs here; they are ended in any case. A share
    whose painter is gone (killed) is drawn here. Non-finite values (e.g. a diverged run) are
    left out of the plots.

    Raises KeyError if a field a figure needs is missing (checked before anything is written),
    ValueError for an unknown ``fmt``, RuntimeError if a child process failed to draw its
    figures.
    """
    try:
        if fmt not in FORMATS:
            raise ValueError(f"figure format {fmt!r} is not one of {', '.join(FORMATS)}")
        _check(signals, REQUIRED)
        out = pathlib.Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        names = list(_FIGURES)
        if painters and not isinstance(signals, np.memmap):  # a memmap would be copied to them
            _draw_in(painters, names, signals, out, title, caption, fmt, meanwhile)
        else:
            _draw_here(names, signals, out, title, caption, fmt, processes, meanwhile)
    finally:
        for w in painters or ():
            w.close()
    return [out / f"{name}.{fmt}" for name in names]


def _draw_here(names, signals, out, title, caption, fmt, processes, meanwhile) -> None:
    """Draw ``names`` here, a share in a worker forked now if ``processes > 1`` (it draws on
    the memory forked: a memory-mapped result is not copied)."""
    import matplotlib.figure  # noqa: F401  (imported once, before the fork: the child has it)

    from orchestration.output.workers import Worker, forking

    child = None
    mine = names
    if processes > 1 and forking():  # fork is safe with Agg there
        shared, mine = _share(names, head_start=3 if meanwhile else 0)
        child = Worker(job=lambda: _save(shared, signals, out, title, caption, fmt))
    try:
        if meanwhile is not None:
            meanwhile()
        _save(mine, signals, out, title, caption, fmt)
    finally:
        report = "" if child is None else child.wait()
    if report is None:
        report = "the child process ended without a report"
    if report:
        raise RuntimeError(f"drawing figures failed: {report}")


#: the three networks of the weights figure: state-name prefix, panel title
WEIGHT_NETWORKS = (
    ("W_tau1_", "tangential network 1, W_tau1"),
    ("W_tau2_", "tangential network 2, W_tau2"),
    ("W_n_", "normal network, W_n"),
)


def build_weights_figure(t: np.ndarray, weights: dict[str, np.ndarray], title="", caption=""):
    """The paper's Fig. 12: every output weight of the three networks over time, one panel per
    network. ``weights`` maps the controller's state names (``W_tau1_0`` ...) to their values at
    ``t``; the FMUs keep the weights as internal state, so they come from the reference run."""
    from matplotlib.figure import Figure

    size = (8, 7)
    fig = Figure(figsize=size, dpi=DPI)
    axes = fig.subplots(len(WEIGHT_NETWORKS), 1, sharex=True)
    for ax, (prefix, name) in zip(axes, WEIGHT_NETWORKS):
        names = [n for n in weights if n.startswith(prefix)]
        if not names:
            raise KeyError(f"no weights {prefix}* for the weights figure")
        for n in names:
            ax.plot(*envelope(t, weights[n]), "-", lw=0.8)
        ax.set_title(f"{name}: {len(names)} weights", fontsize="small", y=_TITLE_Y)
        ax.set_ylabel("weight [-]")
        ax.grid(True, alpha=0.3)
        ax.locator_params(nbins=6)
    axes[-1].set_xlabel("time [s]")
    _titles(fig, size, title, caption)
    return fig


def write_weights_figure(
    t: np.ndarray,
    weights: dict[str, np.ndarray],
    out_dir: str | pathlib.Path,
    title: str = "",
    caption: str = "",
    fmt: str = "png",
) -> pathlib.Path:
    """Write ``weights_individual.<fmt>`` (:func:`build_weights_figure`) into ``out_dir``."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"weights_individual.{fmt}"
    extra = {"pil_kwargs": {"compress_level": 1}} if fmt == "png" else {}
    build_weights_figure(t, weights, title, caption).savefig(path, dpi=DPI, **extra)
    return path
