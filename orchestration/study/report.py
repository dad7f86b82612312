"""The study report: PNG plots and a Markdown summary that states the findings in numbers.

:func:`write_report` turns the per-run rows of a study (one dict per co-simulation, keys listed in
:data:`REQUIRED_KEYS`), the stability limits found by bisection and the resolved study
configuration into, in the study folder,

* ``error_vs_step.png``: error against the reference over the communication step, log-log, one
  curve per configuration (scheme, extrapolation order, swept parameter values) with the fitted
  order p of e = C H^p in the legend;
* ``work_precision.png``: the same error against the doStep calls and the wall time;
* ``stability_map.png``: every run at its step, per configuration, marked stable, diverged or
  failed, with the bisection brackets of the largest stable step and the theory where given;
* ``signals.png``: recorded signals of selected runs overlaid (if ``signals`` are passed), in the
  units of ``config["report"]["units"]`` (the FMUs' declared units; the paper's kind shows
  positions and deviations in mm); with a reference among them, the difference to it on a
  log scale, whole run and zoomed into the window of the largest difference, which ``report.md``
  states with its time;
* the figures of a study kind's extras (``extras``, e.g. a :class:`Tradeoff`: two metrics of a
  parameter sweep against each other, one curve per step, as the paper's ``tradeoff.png`` of
  the cooperation gain ``controller.w_delta``);
* ``stability_limits.json`` (if there are limits) and ``report.md``.

Rows may hold NaN or None for metrics that do not apply; failed and diverged runs are left out of
fits and error plots and listed with their reasons; one step, one scheme or no stable run at all
still give a report. The fitted order is the least-squares slope of log e against log H over the
stable runs of a configuration with a finite, positive error; one through 2 points only is the
slope of a line and says so. Positions and deviations are shown in mm (the rows hold m). A column
of the best/worst table with one value in every stable run is left out with a note. The
Markdown is a sequence of sections (:data:`SECTIONS`), each a function of one :class:`_Report`;
a kind's extras add findings and sections after the generic ones.
"""

from __future__ import annotations

import json
import math
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import LogFormatter

from orchestration.study.execute import ROW_KEYS
from orchestration.study.stability import StabilityLimit

__all__ = [
    "write_report",
    "fit_order",
    "fitted_orders",
    "error_metrics",
    "format_value",
    "largest_difference",
    "signals_figure",
    "Tradeoff",
    "TradeoffAxis",
    "SECTIONS",
    "REQUIRED_KEYS",
    "METRIC_LABELS",
    "METRIC_SCALE",
]

#: keys every row has (NaN or None where they do not apply): the study row's fields
REQUIRED_KEYS = ROW_KEYS

#: metric -> (what, unit shown); the rows hold SI values, shown times :data:`METRIC_SCALE`
METRIC_LABELS: dict[str, tuple[str, str]] = {
    "ref_max_force_diff": ("max |F_n - F_n,ref|", "N"),
    "ref_rms_force_diff": ("RMS of F_n - F_n,ref", "N"),
    "ref_max_position_diff": ("max |p - p_ref|", "mm"),
    "ref_rms_position_diff": ("RMS of p - p_ref", "mm"),
    "ref_max_force_diff_window": ("max |F_n - F_n,ref| in the metrics window", "N"),
    "ref_max_position_diff_window": ("max |p - p_ref| in the metrics window", "mm"),
    "max_force_error": ("max |F_d - F_n|", "N"),
    "rms_force_error": ("RMS of F_d - F_n", "N"),
    "max_path_error": ("max tangential path error", "mm"),
    "max_delta": ("max normal deviation delta", "mm"),
    "coupling_defect_max": ("max coupling defect", ""),
    "coupling_energy": ("energy through the coupling", "J"),
    "force_drop_in_defect": ("force drop in the defect", "N"),
    "mean_delta_in_defect": ("mean delta in the defect", "mm"),
}
#: metric -> factor from the row's SI value to the unit shown (positions m -> mm)
METRIC_SCALE: dict[str, float] = {m: 1e3 for m, (_, unit) in METRIC_LABELS.items() if unit == "mm"}


def _shown(metric: str, value: Any) -> float:
    """A row's SI value of ``metric`` in the unit the report shows."""
    return _num(value) * METRIC_SCALE.get(metric, 1.0)


_PREFERRED_ERRORS = (
    "ref_max_force_diff",
    "ref_max_force_diff_window",  # after the start-up transient
    "ref_rms_force_diff",
    "ref_max_position_diff",
    "ref_rms_position_diff",
)
_SCHEME_ORDER = {"gauss-seidel": 0, "jacobi": 1}
_STATUS_STYLE = {
    "stable": ("o", "tab:green"),
    "diverged": ("x", "tab:red"),
    "failed": ("s", "black"),
}


# ------------------------------------------------------------------------------ numbers


def _num(value: Any) -> float:
    """A float, NaN for None and anything not a number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return math.nan
    return v


def _finite(value: Any) -> bool:
    return math.isfinite(_num(value))


def format_value(value: Any, digits: int = 3) -> str:
    """``digits`` significant digits ("0.0402", "1.5e-05"); "n/a" for None, NaN and non-numbers."""
    v = _num(value)
    if math.isnan(v):
        return "n/a"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if v == int(v) and abs(v) < 1e15:
        return str(int(v))
    return f"{v:.{digits}g}"


def _cell(text: Any, width: int = 160) -> str:
    s = " ".join(str(text).split()).replace("|", "\\|")
    return s if len(s) <= width else s[: width - 1] + "…"


def _table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> list[str]:
    out = ["| " + " | ".join(_cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return out


def _label_of(metric: str) -> str:
    what, unit = METRIC_LABELS.get(metric, (metric, ""))
    return f"{what} [{unit}]" if unit else what


# ------------------------------------------------------------------------------ grouping


def _varying_params(rows: list[dict], config: dict) -> list[str]:
    names = list((config.get("params") or {}).keys())
    values: dict[str, set] = {}
    for r in rows:
        for k, v in (r.get("params") or {}).items():
            values.setdefault(k, set()).add(json.dumps(v, sort_keys=True, default=str))
    names += [k for k, vs in values.items() if len(vs) > 1 and k not in names]
    return [n for n in names if n in values]


def _hashable(value: Any) -> Any:
    try:
        hash(value)
        return value
    except TypeError:
        return json.dumps(value, sort_keys=True, default=str)


def _param_text(value: Any) -> str:
    return format_value(value, 4) if _finite(value) else str(value)


def _key(row: dict, varying: list[str]) -> tuple:
    params = row.get("params") or {}
    k = row.get("extrapolation")
    return (
        str(row.get("scheme")),
        int(k) if _finite(k) else -1,
        tuple((n, _hashable(params.get(n))) for n in varying),
    )


def _key_label(key: tuple) -> str:
    scheme, k, params = key
    text = f"{scheme} k={k}" if k >= 0 else str(scheme)
    if params:
        text += ", " + ", ".join(f"{n.split('.')[-1]}={_param_text(v)}" for n, v in params)
    return text


def _groups(rows: list[dict], varying: list[str]) -> "OrderedDict[tuple, list[dict]]":
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(_key(r, varying), []).append(r)

    def order(key):
        scheme, k, params = key
        return (
            _SCHEME_ORDER.get(scheme, 9),
            scheme,
            k,
            tuple((_num(v), "") if _finite(v) else (math.inf, str(v)) for _, v in params),
        )

    return OrderedDict(
        (k, sorted(groups[k], key=lambda r: _num(r.get("step")))) for k in sorted(groups, key=order)
    )


def _stable(row: dict) -> bool:
    return row.get("status") == "stable"


# ------------------------------------------------------------------------------ orders


def fit_order(steps: Sequence[float], errors: Sequence[float]) -> tuple[float, float, int]:
    """Least-squares fit of log e = log C + p log H over the pairs with H > 0 and e > 0 finite.

    Returns
    -------
    (p, C, n)
        Order, constant (error unit / s^p) and number of points used; p and C are NaN with fewer
        than two distinct steps.
    """
    pts = [
        (float(h), float(e))
        for h, e in zip(steps, errors)
        if _finite(h) and _finite(e) and float(h) > 0 and float(e) > 0
    ]
    if len({h for h, _ in pts}) < 2:
        return math.nan, math.nan, len(pts)
    x = np.log([h for h, _ in pts])
    y = np.log([e for _, e in pts])
    p, c = np.polyfit(x, y, 1)
    return float(p), float(math.exp(c)), len(pts)


def _positive(row: dict, key: str) -> bool:
    """The row has a finite, positive ``key``."""
    return _finite(row.get(key)) and _num(row.get(key)) > 0


def _candidate_errors(rows: list[dict], config: dict) -> list[str]:
    wanted = [
        (config.get("report") or {}).get("error_metric"),
        (config.get("metrics") or {}).get("order_metric"),
    ]
    keys: list[str] = [w for w in wanted if w]
    keys += [k for k in _PREFERRED_ERRORS if k not in keys]
    for r in rows:
        keys += [k for k in r if k.startswith("ref_") and k not in keys]
    return keys


def error_metrics(rows: list[dict], config: dict | None = None) -> list[str]:
    """The error metrics to plot, best first: the configured ``metrics.order_metric`` (or
    ``report.error_metric``), then the reference differences (``ref_*`` keys) that have a finite,
    positive value in some stable run."""
    keys = _candidate_errors(rows, config or {})
    return [k for k in keys if any(_stable(r) and _positive(r, k) for r in rows)]


def _fitted(rows: list[dict], metric: str) -> list[dict]:
    """The stable rows with a finite step and a finite, positive ``metric``."""
    return [r for r in rows if _stable(r) and _positive(r, metric) and _finite(r.get("step"))]


def fitted_orders(rows: list[dict], metric: str, config: dict | None = None) -> list[dict]:
    """Per configuration: the fitted order of ``metric`` over its stable runs.

    Returns
    -------
    list of dict
        ``label``, ``key``, ``order`` (NaN if fewer than two steps), ``constant``, ``points``,
        ``step_min``, ``step_max`` (s), ``error_at_min``, ``error_at_max`` (metric's unit).
    """
    varying = _varying_params(rows, config or {})
    out = []
    for key, rs in _groups(rows, varying).items():
        good = _fitted(rs, metric)
        if not good:
            continue
        p, c, n = fit_order([_num(r["step"]) for r in good], [_num(r[metric]) for r in good])
        lo = min(good, key=lambda r: _num(r["step"]))
        hi = max(good, key=lambda r: _num(r["step"]))
        out.append(
            {
                "label": _key_label(key),
                "key": key,
                "order": p,
                "constant": c,
                "points": n,
                "step_min": _num(lo["step"]),
                "step_max": _num(hi["step"]),
                "error_at_min": _num(lo[metric]),
                "error_at_max": _num(hi[metric]),
            }
        )
    return out


# ------------------------------------------------------------------------------ plots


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
    fits = {f["key"]: f for f in fitted_orders(rows, metric, config)}
    varying = _varying_params(rows, config)
    for i, (key, rs) in enumerate(_groups(rows, varying).items()):
        if key not in fits:
            continue
        good = [r for r in rs if _stable(r) and _positive(r, metric)]
        h = np.array([_num(r["step"]) for r in good])
        e = np.array([_shown(metric, r[metric]) for r in good])
        f = fits[key]
        color = f"C{i % 10}"
        ax.loglog(h, e, "o-", color=color, label=_fit_label(f))
        if math.isfinite(f["order"]):
            hh = np.geomspace(h.min(), h.max(), 20)
            ax.loglog(
                hh, _shown(metric, f["constant"]) * hh ** f["order"], "--", color=color, lw=0.8
            )
    ax.set_xlabel("communication step H [s]")
    ax.set_ylabel(_label_of(metric))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    plain_log_ticks(ax)
    ax.set_title(
        f"{METRIC_LABELS.get(metric, (metric, ''))[0]} against H (dashed: fit)",
        fontsize="medium",
    )


def _plot_errors(path: Path, rows: list[dict], metrics: list[str], config: dict) -> Path:
    panels = metrics[:2] or [None]
    fig = Figure(figsize=(6.4 * len(panels), 4.8), layout="constrained")
    for j, metric in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), j + 1)
        if metric is None:
            _no_data(ax, "no stable run with a finite error against the reference")
        else:
            _error_panel(ax, rows, metric, config)
    return _save(fig, path)


def _work_panel(ax, rows: list[dict], metric: str, cost: str, varying: list[str]) -> bool:
    """Error against ``cost`` per configuration; False if no run has both."""
    drawn = False
    for i, (key, rs) in enumerate(_groups(rows, varying).items()):
        good = [r for r in rs if _stable(r) and _positive(r, metric) and _positive(r, cost)]
        if not good:
            continue
        good.sort(key=lambda r: _num(r[cost]))
        ax.loglog(
            [_num(r[cost]) for r in good],
            [_shown(metric, r[metric]) for r in good],
            "o-",
            color=f"C{i % 10}",
            label=_key_label(key),
        )
        drawn = True
    return drawn


def _plot_work_precision(path: Path, rows: list[dict], metric: str | None, config: dict) -> Path:
    fig = Figure(figsize=(12.8, 4.8), layout="constrained")
    costs = (("do_step_calls", "doStep calls (all instances)"), ("wall_time_s", "wall time [s]"))
    varying = _varying_params(rows, config)
    for j, (cost, xlabel) in enumerate(costs):
        ax = fig.add_subplot(1, 2, j + 1)
        if metric is None:
            _no_data(ax, "no stable run with a finite error against the reference")
            continue
        if not _work_panel(ax, rows, metric, cost, varying):
            _no_data(ax, f"no run with both an error and {cost}")
            continue
        ax.set_xlabel(xlabel)
        ax.set_ylabel(_label_of(metric))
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
    if a is not None and b is not None:
        est = lim.estimate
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


def _common_columns(arrays: list) -> list[str]:
    """The numeric columns every array has (strings are not plotted)."""
    first = arrays[0].dtype
    return [
        n
        for n in first.names
        if n != "time" and first[n].kind in "fiub" and all(n in a.dtype.names for a in arrays)
    ]


def _signal_columns(signals: dict, config: dict) -> list[str]:
    wanted = (config.get("report") or {}).get("signals")
    arrays = [a for a in signals.values() if a is not None and getattr(a.dtype, "names", None)]
    if not arrays:
        return []
    common = _common_columns(arrays)
    hit = [n for n in wanted or () if n in common][:3]
    return hit or common[:2]


REFERENCE_KEY = "monolithic reference"


def signal_units(config: dict) -> dict[str, tuple[str, float]]:
    """column -> (unit shown, factor from the recorded value), from ``config["report"]["units"]``
    (the study gives the FMUs' declared units, with a study kind's display units over them)."""
    units = (config.get("report") or {}).get("units") or {}
    return {c: (str(u), float(k)) for c, (u, k) in units.items()}


def _unit(column: str, units: dict) -> tuple[str, float]:
    return units.get(column, ("", 1.0))


def _axis_label(column: str, units: dict, prefix: str = "") -> str:
    unit = _unit(column, units)[0]
    return f"{prefix}{column}" + (f" [{unit}]" if unit else " (unit not recorded)")


def _reference_of(signals: dict, rows: list[dict]):
    """(run id, array) of the reference: the monolithic one, else the finest stable run."""
    if signals.get(REFERENCE_KEY) is not None and len(signals[REFERENCE_KEY]):
        return REFERENCE_KEY, signals[REFERENCE_KEY]
    by_id = {r.get("run_id"): r for r in rows}
    stable = [
        (by_id[k]["step"], k)
        for k, v in signals.items()
        if v is not None
        and len(v)
        and by_id.get(k, {}).get("status") == "stable"
        and _finite(by_id[k].get("step"))
    ]
    if len(stable) < 2:
        return None, None
    _, key = min(stable)
    return key, signals[key]


def _on_reference(sig, ref, column: str, scale: float = 1.0) -> np.ndarray:
    """The reference's ``column`` interpolated onto the times of ``sig``, times ``scale``."""
    t = np.asarray(sig["time"], dtype=float)
    return np.interp(t, np.asarray(ref["time"], float), np.asarray(ref[column], float) * scale)


def _largest_of_runs(signals: dict, ref_id, ref, c: str) -> dict | None:
    """The run, time and value (SI) of the largest |y - y_ref| of column ``c``."""
    best = None
    for run_id, sig in signals.items():
        if run_id == ref_id or sig is None or len(sig) < 2:
            continue
        d = np.abs(np.asarray(sig[c], dtype=float) - _on_reference(sig, ref, c))
        if not np.isfinite(d).any():
            continue
        i = int(np.nanargmax(d))
        if best is None or d[i] > best["value"]:
            t = float(sig["time"][i])
            best = {"column": c, "run_id": run_id, "time": t, "value": float(d[i])}
    return best


def largest_difference(signals: dict, rows: list[dict], config: dict) -> dict | None:
    """Where the runs differ most from the reference, per plotted signal: for the first signal
    column, the run, the time and the value (in the shown unit) of the largest |y - y_ref|
    (the reference interpolated onto the run's times), and the window around it that the
    signals figure zooms into. None without a reference or other runs."""
    cols = _signal_columns(signals, config)
    ref_id, ref = _reference_of(signals, rows)
    if not cols or ref is None:
        return None
    best = _largest_of_runs(signals, ref_id, ref, cols[0])
    if best is None or not best["value"] > 0:
        return None  # no run differs from the reference anywhere
    unit, scale = _unit(cols[0], signal_units(config))
    t_ref = np.asarray(ref["time"], dtype=float)
    duration = float(t_ref[-1] - t_ref[0]) if len(t_ref) > 1 else 0.0
    half = max(0.02 * duration, 0.05)
    lo = max(float(t_ref[0]), best["time"] - half)
    best.update(
        value=best["value"] * scale,
        unit=unit,
        reference=ref_id,
        window=(lo, min(float(t_ref[-1]), lo + 2 * half)),
    )
    return best


def _step_of(row: dict) -> str:
    """A run's step as the command line prints it (orchestration.cosim.grid.step_text)."""
    from orchestration.cosim.grid import step_text

    exact = row.get("step_exact")
    if exact:
        return step_text(exact)
    return _h(row.get("step"))


def _h(step: Any) -> str:
    """A step (s) as the command line prints it; the report's 4 digits where it is no step."""
    from orchestration.cosim.grid import step_text

    if not _finite(step) or _num(step) <= 0:
        return format_value(step, 4)
    return step_text(_num(step))


def run_name(row: dict) -> str:
    """A run named by what it is: step, scheme, extrapolation order and its swept parameters
    (``H = 0.001 s, gauss-seidel, k = 0, w_delta = 5000``)."""
    label = f"H = {_step_of(row)} s, {row.get('scheme', '?')}"
    if _finite(row.get("extrapolation")):
        label += f", k = {int(_num(row['extrapolation']))}"
    params = row.get("params") or {}
    label += "".join(f", {n.split('.')[-1]} = {_param_text(v)}" for n, v in params.items())
    return label


def _run_label(run_id: str, r: dict) -> str:
    if run_id == REFERENCE_KEY:
        return "monolithic reference (solve_ivp)"
    label = run_name(r)
    if r.get("status") and r.get("status") != "stable":
        label += f" ({r['status']})"
    return label


def _stable_ranges(signals: dict, by_id: dict, ref_id, cols: list[str], units: dict) -> dict:
    """Per column, [min, max] (shown unit) over the reference and the stable runs."""
    out = {c: [math.inf, -math.inf] for c in cols}
    for run_id, sig in signals.items():
        if sig is None or not len(sig):
            continue
        if run_id != ref_id and by_id.get(run_id, {}).get("status") != "stable":
            continue
        for c in cols:
            y = np.asarray(sig[c], dtype=float) * _unit(c, units)[1]
            y = y[np.isfinite(y)]
            if len(y):
                out[c] = [min(out[c][0], y.min()), max(out[c][1], y.max())]
    return out


def _draw_signal(grid, cols, i: int, run_id: str, sig, by_id: dict, ref, where, units) -> None:
    """One run in every row of the grid: the signal, and its difference to the reference
    (``ref``: (run id, array))."""
    ref_id, ref = ref
    is_ref = run_id == ref_id
    style = (
        dict(lw=1.2, ls="--", color="black", zorder=3)
        if is_ref
        else dict(lw=0.9, color=f"C{i % 10}", zorder=2)
    )
    label = _run_label(run_id, by_id.get(run_id, {})) + (
        " = reference" if is_ref and run_id != REFERENCE_KEY else ""
    )
    t = np.asarray(sig["time"], dtype=float)
    for row_axes, c in zip(grid, cols):
        scale = _unit(c, units)[1]
        y = np.asarray(sig[c], dtype=float) * scale
        row_axes[0].plot(t, y, label=label, **style)
        if where and not is_ref:
            d = np.abs(y - _on_reference(sig, ref, c, scale))
            d = np.where(d > 0, d, np.nan)  # exact agreement has no logarithm
            for ax in row_axes[1:]:
                ax.plot(t, d, lw=0.9, color=style["color"], label=label)


def _format_signal_row(row_axes, c: str, stable_range, where, units: dict) -> None:
    ax = row_axes[0]
    ax.set_ylabel(_axis_label(c, units))
    ax.grid(True, alpha=0.3)
    lo, hi = stable_range
    y0, y1 = ax.get_ylim()
    if math.isfinite(lo) and hi > lo and (y1 - y0) > 3 * (hi - lo):
        pad = 0.15 * (hi - lo)
        ax.set_ylim(lo - pad, hi + pad)  # a diverged run would hide the stable ones
        ax.set_title("y range of the stable runs (diverged runs clipped)", fontsize="small")
    if not where:
        return
    unit = _unit(c, units)[0]
    for ax in row_axes[1:]:
        ax.set_yscale("log")
        ax.set_ylabel(f"|{c} - reference|" + (f" [{unit}]" if unit else ""))
        ax.grid(True, which="both", alpha=0.3)
    row_axes[2].set_xlim(*where["window"])
    _autoscale_visible_log(row_axes[2])


def _signal_titles(fig, grid, where) -> None:
    if where:
        grid[0][1].set_title("difference to the reference, whole run", fontsize="small")
        grid[0][2].set_title(
            f"zoom: {where['window'][0]:.3g} .. {where['window'][1]:.3g} s (largest difference)",
            fontsize="small",
        )
    grid[0][0].legend(fontsize="small", loc="best")
    for ax in grid[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(
        "signals of selected runs" + (" and their difference to the reference" if where else "")
    )


def signals_figure(signals: dict, rows: list[dict], config: dict) -> Figure | None:
    """Per signal column: the runs and the reference (dashed, on top); with a reference, also
    |y - y_ref| on a log scale over the whole run and zoomed into the window of the largest
    difference (:func:`largest_difference`). None if there is nothing to plot."""
    cols = _signal_columns(signals, config)
    if not cols:
        return None
    by_id = {r.get("run_id"): r for r in rows}
    ref_id, ref = _reference_of(signals, rows)
    where = largest_difference(signals, rows, config)
    ncol = 3 if where else 1
    fig = Figure(figsize=(5 * ncol if where else 10, 2.8 * len(cols) + 0.8), layout="constrained")
    grid = fig.subplots(len(cols), ncol, squeeze=False)
    units = signal_units(config)
    ranges = _stable_ranges(signals, by_id, ref_id, cols, units)
    for i, (run_id, sig) in enumerate(signals.items()):
        if sig is not None and len(sig):
            _draw_signal(grid, cols, i, run_id, sig, by_id, (ref_id, ref), where, units)
    for row_axes, c in zip(grid, cols):
        _format_signal_row(row_axes, c, ranges[c], where, units)
    _signal_titles(fig, grid, where)
    return fig


def _autoscale_visible_log(ax) -> None:
    """The y range of a log axis from the data inside its x window."""
    lo, hi = ax.get_xlim()
    ys = []
    for line in ax.get_lines():
        x, y = (np.asarray(v, dtype=float) for v in line.get_data())
        y = y[(x >= lo) & (x <= hi) & np.isfinite(y) & (y > 0)]
        if y.size:
            ys.append(y)
    if ys:
        ax.set_ylim(min(y.min() for y in ys) / 2, max(y.max() for y in ys) * 2)


def _plot_signals(path: Path, signals: dict, rows: list[dict], config: dict) -> Path | None:
    fig = signals_figure(signals, rows, config)
    return None if fig is None else _save(fig, path)


# ------------------------------------------------------------------------------ trade-offs


@dataclass(frozen=True)
class TradeoffAxis:
    """One metric of a :class:`Tradeoff`: the row key and how the report names it.

    Attributes
    ----------
    metric : str
        Row key (SI; shown times :data:`METRIC_SCALE`, in the unit of :data:`METRIC_LABELS`).
    short : str
        Name in the table header ("force drop").
    text : str
        Name in the findings ("force drop in the defect").
    axis : str
        Axis label without the unit.
    """

    metric: str
    short: str
    text: str
    axis: str

    @property
    def unit(self) -> str:
        return METRIC_LABELS.get(self.metric, (self.metric, ""))[1]

    def shown(self, row: dict) -> float:
        return _shown(self.metric, row[self.metric])


@dataclass(frozen=True)
class Tradeoff:
    """Two metrics of the stable runs of a sweep of one parameter against each other, one curve
    per step (and scheme and order): a figure, a table, and findings (the range over the swept
    values and how much a step changes it). A study kind contributes its trade-offs to
    :func:`write_report` (``extras``); the report has none of its own.

    Attributes
    ----------
    parameter : str
        The swept parameter ("instance.variable").
    unit : str
        Its unit, for the texts.
    title : str
        Name of the trade-off ("Cooperation gain"); the section is "title (variable)" + ``where``.
    x, y : TradeoffAxis
        The metrics on the x and y axis.
    where : str
        Appended to the section heading (" in the defect").
    plot_title : str
        Title of the figure.
    figure : str
        File name of the figure.
    """

    parameter: str
    unit: str
    title: str
    x: TradeoffAxis
    y: TradeoffAxis
    where: str = ""
    plot_title: str = ""
    figure: str = "tradeoff.png"

    @property
    def short(self) -> str:
        return self.parameter.split(".")[-1]

    def value(self, row: dict) -> float:
        return _num(row["params"][self.parameter])

    def swept(self, rows: list[dict]) -> bool:
        return any(self.parameter in (r.get("params") or {}) for r in rows)

    def rows(self, rows: list[dict]) -> list[dict]:
        """The stable runs of the sweep with both metrics."""
        return [
            r
            for r in rows
            if _stable(r)
            and self.parameter in (r.get("params") or {})
            and _finite(r.get(self.x.metric))
            and _finite(r.get(self.y.metric))
        ]

    def figures(self, out_dir: Path, rows: list[dict]) -> list[Path]:
        good = self.rows(rows)
        return [_plot_tradeoff(out_dir / self.figure, good, self)] if good else []

    def findings(self, rows: list[dict]) -> list[str]:
        good = self.rows(rows)
        return _tradeoff_findings(good, self) if good else []

    def sections(self, rows: list[dict]) -> list[str]:
        good = self.rows(rows)
        if good:
            return _tradeoff_table(good, self)
        if self.swept(rows):
            return [
                f"## {self.title} ({self.short})",
                "",
                f"No stable run of the {self.short} sweep has {self.y.metric} and "
                f"{self.x.metric}: no trade-off curve.",
                "",
            ]
        return []


def _curves(rows: list[dict]) -> dict[tuple, list[dict]]:
    """The rows by (step, scheme, extrapolation order)."""
    curves: dict[tuple, list[dict]] = {}
    for r in rows:
        k = r.get("extrapolation")
        key = (_num(r["step"]), str(r.get("scheme")), int(_num(k)) if _finite(k) else -1)
        curves.setdefault(key, []).append(r)
    return curves


def _plot_tradeoff(path: Path, rows: list[dict], spec: Tradeoff) -> Path:
    fig = Figure(figsize=(7.5, 5.2), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    for i, (key, rs) in enumerate(sorted(_curves(rows).items())):
        rs.sort(key=spec.value)
        x = [spec.x.shown(r) for r in rs]
        y = [spec.y.shown(r) for r in rs]
        h, scheme, k = key
        ax.plot(
            x,
            y,
            "o-",
            color=f"C{i % 10}",
            label=f"H = {format_value(h, 4)} s, {scheme}" + (f" k={k}" if k >= 0 else ""),
        )
        if i == 0:
            for r, xi, yi in zip(rs, x, y):
                ax.annotate(
                    f"{spec.short}={format_value(spec.value(r), 4)}",
                    (xi, yi),
                    textcoords="offset points",
                    xytext=(5, 5),
                    fontsize="x-small",
                )
    ax.set_xlabel(f"{spec.x.axis} [{spec.x.unit}]")
    ax.set_ylabel(f"{spec.y.axis} [{spec.y.unit}]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title(spec.plot_title, fontsize="medium")
    return _save(fig, path)


def _spread(rows: list[dict], axis: TradeoffAxis) -> float:
    """max - min of the metric over ``rows``, in the shown unit."""
    values = [_num(r[axis.metric]) for r in rows]
    return METRIC_SCALE.get(axis.metric, 1.0) * (max(values) - min(values))


def _tradeoff_findings(rows: list[dict], spec: Tradeoff) -> list[str]:
    lo, hi = min(rows, key=spec.value), max(rows, key=spec.value)
    x, y = spec.x, spec.y
    out = [
        f"- {spec.title}: from {spec.short} = {format_value(spec.value(lo), 4)} "
        f"to {format_value(spec.value(hi), 4)} {spec.unit} the {y.text} "
        f"goes from {format_value(y.shown(lo))} to "
        f"{format_value(y.shown(hi))} {y.unit} and the {x.text} from "
        f"{format_value(x.shown(lo))} to "
        f"{format_value(x.shown(hi))} {x.unit} "
        f"(H = {_h(lo['step'])} s, {lo.get('scheme')})."
    ]
    by_value: dict[float, list[dict]] = {}
    for r in rows:
        by_value.setdefault(spec.value(r), []).append(r)
    spread = [
        (_spread(rs, y), _spread(rs, x))
        for rs in by_value.values()
        if len({_num(r["step"]) for r in rs}) > 1
    ]
    if spread:
        steps = sorted({_num(r["step"]) for r in rows})
        out.append(
            f"- Step-size dependence of the trade-off: over H = "
            f"{_h(steps[0])} .. {_h(steps[-1])} s the {y.short} "
            f"at one {spec.short} varies by at most "
            f"{format_value(max(a for a, _ in spread))} {y.unit} and the {x.text} by at "
            f"most {format_value(max(b for _, b in spread))} {x.unit}."
        )
    return out


def _tradeoff_table(rows: list[dict], spec: Tradeoff) -> list[str]:
    ordered = sorted(rows, key=lambda r: (_num(r["step"]), spec.value(r)))
    body = [
        [
            format_value(spec.value(r), 5),
            _h(r["step"]),
            r.get("scheme"),
            format_value(r.get("extrapolation")),
            format_value(spec.y.shown(r), 4),
            format_value(spec.x.shown(r), 4),
        ]
        for r in ordered
    ]
    header = [
        f"{spec.short} [{spec.unit}]",
        "step [s]",
        "scheme",
        "k",
        f"{spec.y.short} [{spec.y.unit}]",
        f"{spec.x.short} [{spec.x.unit}]",
    ]
    return [f"## {spec.title} ({spec.short}){spec.where}", ""] + _table(header, body) + [""]


# ------------------------------------------------------------------------------ Markdown


def _params_text(row: dict, varying: list[str]) -> str:
    p = row.get("params") or {}
    return ", ".join(f"{n}={_param_text(p.get(n))}" for n in varying if n in p) or "-"


def _counts_line(rows: list[dict]) -> str:
    counts = {
        s: sum(1 for r in rows if r.get("status") == s) for s in ("stable", "diverged", "failed")
    }
    return (
        f"{len(rows)} runs: {counts['stable']} stable, {counts['diverged']} diverged, "
        f"{counts['failed']} failed."
    )


def _grid_line(rows: list[dict]) -> list[str]:
    steps = sorted({_num(r.get("step")) for r in rows if _finite(r.get("step"))})
    if not steps:
        return []
    schemes = list(OrderedDict.fromkeys(str(r.get("scheme")) for r in rows))
    ks = sorted({int(_num(r["extrapolation"])) for r in rows if _finite(r.get("extrapolation"))})
    return [
        f"Steps: {_h(steps[0])} .. {_h(steps[-1])} s "
        f"({len(steps)} values); schemes: {', '.join(schemes)}; extrapolation "
        f"orders: {', '.join(map(str, ks)) or 'n/a'}."
    ]


def _by_value(text: str):
    """Sort key of a JSON value: numbers by value (0, 5000, 10000), anything else after them."""
    x = _num(json.loads(text)) if text not in ("null", "") else math.nan
    return (0, x, text) if math.isfinite(x) else (1, 0.0, text)


def _params_line(rows: list[dict], varying: list[str]) -> list[str]:
    if not varying:
        return []
    vals = {
        v: sorted(
            {json.dumps((r.get("params") or {}).get(v), default=str) for r in rows}, key=_by_value
        )
        for v in varying
    }
    return [
        "Swept parameters: " + "; ".join(f"{v} = {', '.join(vs)}" for v, vs in vals.items()) + "."
    ]


def _config_line(config: dict) -> list[str]:
    extra = [
        what.format(config[key])
        for key, what in (
            ("stop_time", "stop time {} s"),
            ("reference", "reference: {}"),
            ("system", "system: {}"),
        )
        if config.get(key) not in (None, "")
    ]
    if not extra:
        return []
    text = "; ".join(extra)
    return [text[0].upper() + text[1:] + "."]


def _summary(rows: list[dict], config: dict, varying: list[str]) -> list[str]:
    lines = [_counts_line(rows)] + _grid_line(rows) + _params_line(rows, varying)
    return [" ".join(lines + _config_line(config))]


def _limits_section(limits: list[StabilityLimit]) -> list[str]:
    head = [
        "configuration",
        "largest stable [s]",
        "smallest unstable [s]",
        "bracket width",
        "estimate [s]",
        "theory [s]",
        "estimate vs theory",
        "runs",
        "note",
    ]
    body = []
    for lim in limits:
        a, b = lim.bracket
        w = lim.bracket_width
        d = lim.relative_difference()
        body.append(
            [
                lim.label or "-",
                format_value(a, 5),
                format_value(b, 5),
                "n/a" if w is None else f"{100 * w:.2f} %",
                format_value(lim.estimate, 5),
                format_value(lim.theory, 5),
                "n/a" if d is None else f"{100 * d:+.2f} %",
                len(lim.evaluations),
                (lim.note or "") + ("" if lim.monotone else " (NON-MONOTONE)"),
            ]
        )
    return _table(head, body)


@dataclass
class _Report:
    """What the Markdown sections are built from."""

    out_dir: Path
    rows: list[dict]
    limits: list[StabilityLimit]
    config: dict
    metrics: list[str]
    figures: list[Path]
    extras: Sequence = ()
    varying: list[str] = field(init=False)
    metric: str | None = field(init=False)
    orders: list[dict] = field(init=False)

    def __post_init__(self):
        self.varying = _varying_params(self.rows, self.config)
        self.metric = self.metrics[0] if self.metrics else None
        self.orders = fitted_orders(self.rows, self.metric, self.config) if self.metric else []

    @property
    def bad(self) -> list[dict]:
        return [r for r in self.rows if r.get("status") in ("diverged", "failed")]


def _order_finding(f: dict, metric: str) -> str:
    unit = METRIC_LABELS.get(metric, (metric, ""))[1]
    unit = f" {unit}" if unit else ""
    if not math.isfinite(f["order"]):
        return (
            f"- {f['label']}: one stable step only (H = {_h(f['step_min'])}"
            f" s, {format_value(_shown(metric, f['error_at_min']))}{unit}); no order "
            f"can be fitted."
        )
    text = (
        f"- {f['label']}: {METRIC_LABELS.get(metric, (metric,))[0]} falls with "
        f"order p = {f['order']:.2f} ({f['points']} steps, "
        f"{format_value(_shown(metric, f['error_at_max']))}{unit} at H = "
        f"{_h(f['step_max'])} s to "
        f"{format_value(_shown(metric, f['error_at_min']))}{unit} at H = "
        f"{_h(f['step_min'])} s)"
    )
    if f["points"] == 2:
        text += (
            "; through 2 points only, the slope of a line, not a fit: a third step would check it"
        )
    return text + "."


def _limit_findings(lim: StabilityLimit) -> list[str]:
    a, b = lim.bracket
    out = []
    if a is not None and b is not None:
        text = (
            f"- Largest stable step, {lim.label}: {format_value(a, 5)} s (unstable at "
            f"{format_value(b, 5)} s)"
        )
        d = lim.relative_difference()
        if d is not None:
            text += f"; theory {format_value(lim.theory, 5)} s, estimate {100 * d:+.2f} %"
        out.append(text + ".")
    elif a is not None:
        out.append(f"- {lim.label}: stable up to the largest step tried, {format_value(a, 5)} s.")
    elif b is not None:
        out.append(
            f"- {lim.label}: unstable down to the smallest step tried, {format_value(b, 5)} s."
        )
    if not lim.monotone:
        out.append(f"  - non-monotone: {lim.note}")
    return out


def _failure_findings(bad: list[dict]) -> list[str]:
    by: dict[str, list[dict]] = OrderedDict()
    for r in bad:
        by.setdefault(r.get("status"), []).append(r)
    out = []
    for status, rs in by.items():
        smallest = min(
            (_num(r.get("step")) for r in rs if _finite(r.get("step"))), default=math.nan
        )
        out.append(
            f"- {len(rs)} run(s) {status}; the smallest such step is "
            f"{format_value(smallest, 4)} s (see the table below)."
        )
    return out


def _findings(rep: _Report) -> list[str]:
    out = [_order_finding(f, rep.metric) for f in rep.orders]
    for lim in rep.limits:
        out += _limit_findings(lim)
    out += _failure_findings(rep.bad)
    for extra in rep.extras:
        out += extra.findings(rep.rows)
    return out or ["- No stable run and no stability limit: nothing to state."]


def _title_section(rep: _Report) -> list[str]:
    title = rep.config.get("name") or rep.config.get("system") or rep.out_dir.name
    return [f"# Step-size study: {title}", ""] + _summary(rep.rows, rep.config, rep.varying) + [""]


def _findings_section(rep: _Report) -> list[str]:
    return ["## Findings", ""] + _findings(rep) + [""]


def _fit_rows(rep: _Report) -> list[list]:
    body = []
    for m in rep.metrics[:3]:
        for f in fitted_orders(rep.rows, m, rep.config):
            order = (
                "n/a"
                if not math.isfinite(f["order"])
                else f"{f['order']:.2f}" + (" (2 points, no fit)" if f["points"] == 2 else "")
            )
            body.append(
                [
                    f["label"],
                    m,
                    f"{_h(f['step_min'])} .. {_h(f['step_max'])}",
                    f["points"],
                    order,
                    format_value(_shown(m, f["error_at_min"])),
                    format_value(_shown(m, f["error_at_max"])),
                ]
            )
    return body


def _observed_orders_table(rep: _Report) -> list[str]:
    """Observed orders between neighbouring steps, as the rows give them."""
    obs = [r for r in rep.rows if _stable(r) and _finite(r.get("observed_order"))]
    if not obs:
        return []
    body = [
        [
            _key_label(_key(r, rep.varying)),
            _h(r["step"]),
            f"{_num(r['observed_order']):.2f}",
        ]
        for r in obs
    ]
    return (
        ["Observed order between neighbouring steps (per run, from the rows):", ""]
        + _table(["configuration", "step [s]", "observed order"], body)
        + [""]
    )


def _convergence_section(rep: _Report) -> list[str]:
    md = ["## Convergence", ""]
    if rep.metric is None:
        return md + [
            "No stable run has a finite error against the reference, so no order is fitted.",
            "",
        ]
    md += [
        f"Error measure: {_label_of(rep.metric)} (least-squares fit of log e = log C + p log H "
        f"over the stable runs).",
        "",
    ]
    md += [f"Also plotted: {_label_of(m)}." for m in rep.metrics[1:3]] + [""]
    header = [
        "configuration",
        "metric",
        "steps [s]",
        "points",
        "order p",
        "error at smallest step",
        "error at largest step",
    ]
    return md + _table(header, _fit_rows(rep)) + [""] + _observed_orders_table(rep)


def _picks(rep: _Report) -> list[tuple[str, dict]]:
    """The three best and three worst stable runs by the error measure."""
    ranked = sorted(
        (r for r in rep.rows if _stable(r) and _finite(r.get(rep.metric))),
        key=lambda r: _num(r[rep.metric]),
    )
    n = len(ranked)
    shown = sorted(set(range(min(3, n))) | set(range(max(n - 3, 0), n)))

    def rank(i: int) -> str:  # 1 (best) .. n (worst): one best and one worst, whatever n
        return f"{i + 1}" + (" (best)" if i == 0 else " (worst)" if i == n - 1 else "")

    return [(rank(i), ranked[i]) for i in shown]


def _ranking_columns(rep: _Report, picks) -> tuple[list[str], list[str]]:
    """(shown, constant): the extra columns of the ranking, and those with one value in every
    stable run (they say nothing about the step: a note instead)."""
    cols = [
        c
        for c in ("ref_max_force_diff", "ref_max_position_diff", "max_force_error", "max_delta")
        if c != rep.metric and any(_finite(r.get(c)) for _, r in picks)
    ]
    stable_rows = [r for r in rep.rows if _stable(r)]
    constant = [
        c
        for c in cols
        if len(stable_rows) > 1
        and len({_num(r.get(c)) for r in stable_rows}) == 1
        and _finite(stable_rows[0].get(c))
    ]
    return [c for c in cols if c not in constant], constant


def _ranking_section(rep: _Report) -> list[str]:
    metric = rep.metric
    if metric is None:
        return []
    picks = _picks(rep)
    cols, constant = _ranking_columns(rep, picks)
    header = (
        ["rank", "scheme", "k", "step [s]", "parameters", _label_of(metric)]
        + [_label_of(c) for c in cols]
        + ["doStep calls", "wall time [s]", "cache id"]
    )
    body = [
        [
            w,
            r.get("scheme"),
            format_value(r.get("extrapolation")),
            _step_of(r),
            _params_text(r, rep.varying),
            format_value(_shown(metric, r[metric])),
        ]
        + [format_value(_shown(c, r.get(c))) for c in cols]
        + [format_value(r.get("do_step_calls"), 9), format_value(r.get("wall_time_s"))]
        + [r.get("run_id")]
        for w, r in picks
    ]
    md = [f"## Best and worst runs (by {_label_of(metric)})", ""] + _table(header, body) + [""]
    stable_rows = [r for r in rep.rows if _stable(r)]
    for c in constant:
        md += [
            f"{_label_of(c)} is {format_value(_shown(c, stable_rows[0][c]))} in every "
            f"stable run, so the table leaves it out: it does not change with the step.",
            "",
        ]
    return md


def _stability_section(rep: _Report) -> list[str]:
    md = ["## Stability limits", ""]
    if not rep.limits:
        return md + ["No bisection was run.", ""]
    md += [
        "Bisection over the step counts N = (T - t0)/H (every tried step fits the stop "
        "time); estimate = midpoint of the bracket.",
        "",
    ]
    return md + _limits_section(rep.limits) + [""]


def _failures_section(rep: _Report) -> list[str]:
    md = ["## Diverged and failed runs", ""]
    if not rep.bad:
        return md + ["None: every run finished within its bounds.", ""]
    body = [
        [
            r.get("scheme"),
            format_value(r.get("extrapolation")),
            _step_of(r),
            _params_text(r, rep.varying),
            r.get("status"),
            format_value(r.get("fail_time"), 5),
            r.get("reason") or "",
            r.get("run_id"),
        ]
        for r in rep.bad
    ]
    header = ["scheme", "k", "step [s]", "parameters", "status", "time [s]", "reason", "cache id"]
    return md + _table(header, body) + [""]


def _extra_sections(rep: _Report) -> list[str]:
    out: list[str] = []
    for extra in rep.extras:
        out += extra.sections(rep.rows)
    return out


def _finite_values(rs: list[dict], key: str) -> list[float]:
    return [_num(r.get(key)) for r in rs if _finite(r.get(key))]


def _cost_section(rep: _Report) -> list[str]:
    body = []
    for key, rs in _groups(rep.rows, rep.varying).items():
        calls = _finite_values(rs, "do_step_calls")
        wall = _finite_values(rs, "wall_time_s")
        rtf = _finite_values(rs, "real_time_factor")
        body.append(
            [
                _key_label(key),
                len(rs),
                f"{format_value(min(calls), 9)} .. {format_value(max(calls), 9)}"
                if calls
                else "n/a",
                format_value(sum(wall)) if wall else "n/a",
                format_value(float(np.median(rtf))) if rtf else "n/a",
            ]
        )
    header = [
        "configuration",
        "runs",
        "doStep calls",
        "wall time, total [s]",
        "real-time factor, median",
    ]
    return ["## Cost", ""] + _table(header, body) + [""]


def _figures_section(rep: _Report) -> list[str]:
    return ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in rep.figures] + [""]


#: the sections of ``report.md``, in order; each takes the :class:`_Report` and gives its lines
SECTIONS = (
    _title_section,
    _findings_section,
    _convergence_section,
    _ranking_section,
    _stability_section,
    _failures_section,
    _extra_sections,
    _cost_section,
    _figures_section,
)


def _markdown(rep: _Report) -> str:
    return "\n".join(line for section in SECTIONS for line in section(rep))


def _difference_section(where: dict) -> list[str]:
    ref = (
        "the monolithic reference"
        if where["reference"] == REFERENCE_KEY
        else f"the reference run {where['reference']}"
    )
    unit = f" {where['unit']}" if where["unit"] else ""
    lo, hi = where["window"]
    return [
        "## Where the largest difference is made",
        "",
        f"Of the runs in `signals.png`, {where['run_id']} differs most from {ref} in "
        f"{where['column']}: {format_value(where['value'])}{unit} at t = "
        f"{where['time']:.4g} s. `signals.png` zooms into {lo:.4g} .. {hi:.4g} s around it "
        f"(the difference on a log scale).",
    ]


def _write_figures(out: Path, rows, limits, config, metrics, signals, extras) -> list[Path]:
    figures = [
        _plot_errors(out / "error_vs_step.png", rows, metrics, config),
        _plot_work_precision(
            out / "work_precision.png", rows, metrics[0] if metrics else None, config
        ),
        _plot_stability_map(out / "stability_map.png", rows, limits, config),
    ]
    if signals:
        p = _plot_signals(out / "signals.png", signals, rows, config)
        if p is not None:
            figures.append(p)
    for extra in extras:
        figures += extra.figures(out, rows)
    return figures


def write_report(
    out_dir: Path,
    rows: list[dict],
    limits: list[StabilityLimit],
    config: dict,
    signals: dict[str, np.ndarray] | None = None,
    extras: Sequence[Tradeoff] = (),
) -> list[Path]:
    """Write the plots and ``report.md`` of a study into ``out_dir``.

    Parameters
    ----------
    out_dir : Path
        Study folder (created).
    rows : list of dict
        One per run, with at least :data:`REQUIRED_KEYS` (NaN/None where not applicable).
    limits : list of StabilityLimit
        Bisection results (``scheme`` and ``extrapolation`` set to place them on the map;
        ``theory`` to compare with).
    config : dict
        The resolved study configuration (``steps``, ``schemes``, ``extrapolation``, ``params``,
        ``stop_time``, ``reference``; optionally ``metrics.order_metric``, ``report.signals``,
        ``report.error_metric``, ``name``, ``system``).
    signals : dict, optional
        run_id -> recorded structured array (``time`` and ``instance.variable`` fields) of runs
        to overlay.
    extras : sequence, optional
        A study kind's own parts of the report (e.g. :class:`Tradeoff`): each has
        ``figures(out_dir, rows) -> list[Path]``, ``findings(rows)`` and ``sections(rows)``
        (Markdown lines), placed after the generic ones.

    Returns
    -------
    list of Path
        The written files, ``report.md`` last.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows, limits, config = list(rows or []), list(limits or []), dict(config or {})
    metrics = error_metrics(rows, config)
    figures = _write_figures(out, rows, limits, config, metrics, signals, extras)
    written = list(figures)
    if limits:
        path = out / "stability_limits.json"
        path.write_text(json.dumps([lim.as_dict() for lim in limits], indent=2) + "\n")
        written.append(path)
    path = out / "report.md"
    text = _markdown(_Report(out, rows, limits, config, metrics, figures, tuple(extras)))
    where = largest_difference(signals, rows, config) if signals else None
    if where:
        text = text.rstrip("\n") + "\n\n" + "\n".join(_difference_section(where)) + "\n"
    path.write_text(text)
    written.append(path)
    return written
