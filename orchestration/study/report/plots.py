"""The study report's figures of the rows: error against step, work-precision, and the
stability map (every run at its step, the bisection brackets and the theory)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import LogFormatter

from orchestration.study.report.common import (
    _STATUS_STYLE,
    Labels,
    _finite,
    _groups,
    _hashable,
    _key_label,
    _num,
    _stable,
    _varying_params,
    format_value,
)
from orchestration.study.report.fits import _positive, fitted_orders
from orchestration.study.stability import StabilityLimit


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def _no_data(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes)
    ax.set_xticks([])
    ax.set_yticks([])


def _fit_label(f: dict) -> str:
    label = (
        f"{f['label']}: p = {f['order']:.2f}"
        if math.isfinite(f["order"])
        else f"{f['label']}: one step"
    )
    return label + (" (2 points, no fit)" if f["points"] == 2 else "")


def _error_panel(ax, rows: list[dict], metric: str, config: dict) -> None:
    labels = Labels(config)
    fits = {f["key"]: f for f in fitted_orders(rows, metric, config)}
    varying = _varying_params(rows, config)
    for i, (key, rs) in enumerate(_groups(rows, varying).items()):
        if key not in fits:
            continue
        good = [r for r in rs if _stable(r) and _positive(r, metric)]
        h = np.array([_num(r["step"]) for r in good])
        e = np.array([labels.shown(metric, r[metric]) for r in good])
        f = fits[key]
        color = f"C{i % 10}"
        ax.loglog(h, e, "o-", color=color, label=_fit_label(f))
        if math.isfinite(f["order"]):
            hh = np.geomspace(h.min(), h.max(), 20)
            ax.loglog(
                hh,
                labels.shown(metric, f["constant"]) * hh ** f["order"],
                "--",
                color=color,
                lw=0.8,
            )
    ax.set_xlabel("communication step H [s]")
    ax.set_ylabel(labels.label(metric))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    plain_log_ticks(ax)
    ax.set_title(
        f"{labels.what(metric)} against H (dashed: fit)",
        fontsize="medium",
    )


def _plot_errors(path: Path, rows: list[dict], metrics: list[str], config: dict) -> Path:
    panels: list[str | None] = [*metrics[:2]] or [None]
    fig = Figure(figsize=(6.4 * len(panels), 4.8), layout="constrained")
    for j, metric in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), j + 1)
        if metric is None:
            _no_data(ax, "no stable run with a finite error against the reference")
        else:
            _error_panel(ax, rows, metric, config)
    return _save(fig, path)


def _work_panel(
    ax, rows: list[dict], metric: str, cost: str, varying: list[str], labels: Labels | None = None
) -> bool:
    """Error against ``cost`` per configuration; False if no run has both."""
    labels = labels or Labels()
    drawn = False
    for i, (key, rs) in enumerate(_groups(rows, varying).items()):
        good = [r for r in rs if _stable(r) and _positive(r, metric) and _positive(r, cost)]
        if not good:
            continue
        good.sort(key=lambda r: _num(r[cost]))
        ax.loglog(
            [_num(r[cost]) for r in good],
            [labels.shown(metric, r[metric]) for r in good],
            "o-",
            color=f"C{i % 10}",
            label=_key_label(key),
        )
        drawn = True
    return drawn


def _plot_work_precision(path: Path, rows: list[dict], metric: str | None, config: dict) -> Path:
    fig = Figure(figsize=(12.8, 4.8), layout="constrained")
    costs = (("do_step_calls", "doStep calls (all instances)"), ("wall_time_s", "wall time [s]"))
    varying, labels = _varying_params(rows, config), Labels(config)
    for j, (cost, xlabel) in enumerate(costs):
        ax = fig.add_subplot(1, 2, j + 1)
        if metric is None:
            _no_data(ax, "no stable run with a finite error against the reference")
            continue
        if not _work_panel(ax, rows, metric, cost, varying, labels):
            _no_data(ax, f"no run with both an error and {cost}")
            continue
        ax.set_xlabel(xlabel)
        ax.set_ylabel(labels.label(metric))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize="small")
        plain_log_ticks(ax)
    fig.suptitle("work-precision: error against cost (lower left is better)")
    return _save(fig, path)


class _PlainLogFormatter(LogFormatter):
    """matplotlib's choice of which log ticks to label, each label a plain number (3000, 0.25)."""

    def _num_to_string(self, x, vmin, vmax):
        return f"{x:.4g}"


def plain_log_ticks(ax) -> None:
    """Tick labels of the log axes of ``ax`` in plain numbers (3000, 0.25) instead of
    3x10^3: an axis spanning less than a decade labels its minor ticks, and the long scientific
    labels run into each other there."""
    for axis in (ax.xaxis, ax.yaxis):
        if axis.get_scale() == "log":
            axis.set_major_formatter(_PlainLogFormatter(labelOnlyBase=False))
            axis.set_minor_formatter(
                _PlainLogFormatter(labelOnlyBase=False, minor_thresholds=(1, 0.4))
            )


def _limit_key(lim: StabilityLimit) -> tuple | None:
    if lim.scheme is None:
        return None
    return (str(lim.scheme), int(lim.extrapolation) if lim.extrapolation is not None else -1)


def _limit_fits(lim: StabilityLimit, key: tuple) -> bool:
    """The limit belongs to the column ``key``: same scheme and order, and its own parameters
    agree with the column's swept ones."""
    cells = dict(key[2])
    return _limit_key(lim) == key[:2] and all(
        cells.get(n, _hashable(v)) == _hashable(v) for n, v in (lim.params or {}).items()
    )


def _map_columns(rows: list[dict], limits: list[StabilityLimit], config: dict) -> list[tuple]:
    """(label, runs, limits) per column of the stability map: a limit goes to the first column
    of its scheme and order whose swept parameters agree with the limit's own (a limit without
    parameters: the first column of its kind), else to a column of its own."""
    columns: list[tuple[str, list[dict], list[StabilityLimit]]] = []
    used: set[int] = set()
    for key, rs in _groups(rows, _varying_params(rows, config)).items():
        mine = [lim for lim in limits if id(lim) not in used and _limit_fits(lim, key)]
        used.update(id(lim) for lim in mine)
        columns.append((_key_label(key), rs, mine))
    columns += [(lim.label or "limit", [], [lim]) for lim in limits if id(lim) not in used]
    return columns


def _draw_runs(ax, x: int, rs: list[dict]) -> None:
    for status, (marker, color) in _STATUS_STYLE.items():
        hs = [_num(r["step"]) for r in rs if r.get("status") == status and _finite(r.get("step"))]
        if hs:
            ax.scatter([x] * len(hs), hs, marker=marker, color=color, s=40, zorder=3)


def _draw_bracket(ax, x: int, lim: StabilityLimit) -> None:
    a, b = lim.bracket
    est = lim.estimate  # None unless both sides are known
    if a is not None and b is not None and est is not None:
        ax.errorbar(
            [x + 0.22],
            [est],
            yerr=[[est - a], [b - est]],
            fmt="D",
            color="tab:orange",
            ms=8,
            capsize=8,
            capthick=2,
            lw=2,
            zorder=4,
        )
        ax.annotate(
            f"{format_value(a, 4)} .. {format_value(b, 4)} s",
            (x + 0.3, est),
            textcoords="offset points",
            xytext=(4, -3),
            fontsize="x-small",
        )
    elif a is not None or b is not None:
        ax.plot(
            [x + 0.22],
            [a if a is not None else b],
            marker="^" if a else "v",
            color="tab:orange",
            ms=9,
        )


def _draw_limit(ax, x: int, lim: StabilityLimit) -> None:
    ev_s = [float(h) for h, ok, _ in lim.evaluations if ok]
    ev_u = [float(h) for h, ok, _ in lim.evaluations if not ok]
    ax.scatter(
        [x + 0.22] * len(ev_s),
        ev_s,
        marker="o",
        facecolors="none",
        edgecolors="tab:green",
        s=18,
        zorder=3,
    )
    ax.scatter([x + 0.22] * len(ev_u), ev_u, marker="x", color="tab:red", s=18, zorder=3)
    _draw_bracket(ax, x, lim)
    if _has_theory(lim):
        ax.plot([x - 0.4, x + 0.26], [lim.theory] * 2, "--", color="tab:blue", lw=1.2)


def _has_theory(lim: StabilityLimit) -> bool:
    return lim.theory is not None and math.isfinite(lim.theory) and lim.theory > 0


def _map_legend(ax, limits: list[StabilityLimit]) -> None:
    handles = [
        Line2D([], [], ls="", marker=m, color=c, label=s) for s, (m, c) in _STATUS_STYLE.items()
    ]
    if limits:
        handles += [
            Line2D(
                [],
                [],
                color="tab:orange",
                marker="D",
                lw=2,
                label="largest stable step: bracket\n(small markers: bisection runs)",
            ),
        ]
    if any(_has_theory(lim) for lim in limits):  # an entry only for what is drawn
        handles.append(Line2D([], [], color="tab:blue", ls="--", label="theory"))
    ax.legend(handles=handles, fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))


def _plot_stability_map(
    path: Path, rows: list[dict], limits: list[StabilityLimit], config: dict
) -> Path:
    columns = _map_columns(rows, limits, config)
    fig = Figure(figsize=(max(6.4, 1.6 * len(columns) + 4.0), 5.2), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    if not columns:
        _no_data(ax, "no runs")
        return _save(fig, path)
    for x, (_, rs, lims) in enumerate(columns):
        _draw_runs(ax, x, rs)
        for lim in lims:
            _draw_limit(ax, x, lim)
    ax.set_yscale("log")
    ax.set_xticks(
        range(len(columns)), [c[0] for c in columns], rotation=20, ha="right", fontsize="small"
    )
    ax.set_xlim(-0.6, len(columns) - 0.4)
    ax.set_ylabel("communication step H [s]")
    ax.grid(True, axis="y", which="both", alpha=0.3)
    plain_log_ticks(ax)
    _map_legend(ax, limits)
    ax.set_title("stability map: runs by step and configuration", fontsize="medium")
    return _save(fig, path)
