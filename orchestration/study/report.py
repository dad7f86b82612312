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
* ``signals.png``: recorded signals of selected runs overlaid (if ``signals`` are passed), in SI
  units (positions and deviations in mm); with a reference among them, the difference to it on a
  log scale, whole run and zoomed into the window of the largest difference, which ``report.md``
  states with its time;
* ``tradeoff.png``: for a sweep of ``controller.w_delta``, the force drop in the defect against
  the path deviation there, one curve per step size (if the rows carry
  ``force_drop_in_defect`` and ``mean_delta_in_defect``);
* ``stability_limits.json`` (if there are limits) and ``report.md``.

Rows may hold NaN or None for metrics that do not apply; failed and diverged runs are left out of
fits and error plots and listed with their reasons; one step, one scheme or no stable run at all
still give a report. The fitted order is the least-squares slope of log e against log H over the
stable runs of a configuration with a finite, positive error; one through 2 points only is the
slope of a line and says so. Positions and deviations are shown in mm (the rows hold m). A column
of the best/worst table with one value in every stable run is left out with a note.
"""

from __future__ import annotations

import json
import math
from collections import OrderedDict
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from orchestration.study.stability import StabilityLimit

__all__ = [
    "write_report",
    "fit_order",
    "fitted_orders",
    "error_metrics",
    "format_value",
    "largest_difference",
    "signals_figure",
    "REQUIRED_KEYS",
    "METRIC_LABELS",
    "METRIC_SCALE",
]

#: keys every row has (NaN or None where they do not apply)
REQUIRED_KEYS = (
    "run_id",
    "scheme",
    "step",
    "step_exact",
    "extrapolation",
    "params",
    "status",
    "reason",
    "fail_time",
    "max_force_error",
    "rms_force_error",
    "max_path_error",
    "max_delta",
    "ref_max_force_diff",
    "ref_rms_force_diff",
    "ref_max_position_diff",
    "ref_rms_position_diff",
    "final_W_tau_norm",
    "final_W_n_norm",
    "observed_order",
    "coupling_defect_max",
    "coupling_energy",
    "do_step_calls",
    "wall_time_s",
    "real_time_factor",
)

#: metric -> (what, unit shown); the rows hold SI values, shown times :data:`METRIC_SCALE`
METRIC_LABELS: dict[str, tuple[str, str]] = {
    "ref_max_force_diff": ("max |F_n - F_n,ref|", "N"),
    "ref_rms_force_diff": ("RMS of F_n - F_n,ref", "N"),
    "ref_max_position_diff": ("max |p - p_ref|", "mm"),
    "ref_rms_position_diff": ("RMS of p - p_ref", "mm"),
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
_W_DELTA = "controller.w_delta"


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


def error_metrics(rows: list[dict], config: dict | None = None) -> list[str]:
    """The error metrics to plot, best first: the configured ``metrics.order_metric`` (or
    ``report.error_metric``), then the reference differences (``ref_*`` keys) that have a finite,
    positive value in some stable run."""
    config = config or {}
    wanted = [
        (config.get("report") or {}).get("error_metric"),
        (config.get("metrics") or {}).get("order_metric"),
    ]
    keys: list[str] = [w for w in wanted if w]
    keys += [k for k in _PREFERRED_ERRORS if k not in keys]
    for r in rows:
        keys += [k for k in r if k.startswith("ref_") and k not in keys]
    ok = []
    for k in keys:
        if any(_stable(r) and _finite(r.get(k)) and _num(r.get(k)) > 0 for r in rows):
            ok.append(k)
    return ok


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
        good = [
            r
            for r in rs
            if _stable(r)
            and _finite(r.get(metric))
            and _num(r.get(metric)) > 0
            and _finite(r.get("step"))
        ]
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


def _plot_errors(path: Path, rows: list[dict], metrics: list[str], config: dict) -> Path:
    panels = metrics[:2] or [None]
    fig = Figure(figsize=(6.4 * len(panels), 4.8), layout="constrained")
    for j, metric in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), j + 1)
        if metric is None:
            _no_data(ax, "no stable run with a finite error against the reference")
            continue
        fits = {f["key"]: f for f in fitted_orders(rows, metric, config)}
        varying = _varying_params(rows, config)
        for i, (key, rs) in enumerate(_groups(rows, varying).items()):
            if key not in fits:
                continue
            good = [r for r in rs if _stable(r) and _finite(r.get(metric)) and _num(r[metric]) > 0]
            h = np.array([_num(r["step"]) for r in good])
            e = np.array([_shown(metric, r[metric]) for r in good])
            f = fits[key]
            color = f"C{i % 10}"
            label = (
                f"{f['label']}: p = {f['order']:.2f}"
                if math.isfinite(f["order"])
                else f"{f['label']}: one step"
            )
            if f["points"] == 2:
                label += " (2 points, no fit)"
            ax.loglog(h, e, "o-", color=color, label=label)
            if math.isfinite(f["order"]):
                hh = np.geomspace(h.min(), h.max(), 20)
                ax.loglog(
                    hh, _shown(metric, f["constant"]) * hh ** f["order"], "--", color=color, lw=0.8
                )
        ax.set_xlabel("communication step H [s]")
        ax.set_ylabel(_label_of(metric))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize="small")
        ax.set_title(
            f"{METRIC_LABELS.get(metric, (metric, ''))[0]} against H (dashed: fit)",
            fontsize="medium",
        )
    return _save(fig, path)


def _plot_work_precision(path: Path, rows: list[dict], metric: str | None, config: dict) -> Path:
    fig = Figure(figsize=(12.8, 4.8), layout="constrained")
    costs = (("do_step_calls", "doStep calls (all instances)"), ("wall_time_s", "wall time [s]"))
    varying = _varying_params(rows, config)
    for j, (cost, xlabel) in enumerate(costs):
        ax = fig.add_subplot(1, 2, j + 1)
        if metric is None:
            _no_data(ax, "no stable run with a finite error against the reference")
            continue
        drawn = False
        for i, (key, rs) in enumerate(_groups(rows, varying).items()):
            good = [
                r
                for r in rs
                if _stable(r)
                and _finite(r.get(metric))
                and _num(r[metric]) > 0
                and _finite(r.get(cost))
                and _num(r[cost]) > 0
            ]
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
        if not drawn:
            _no_data(ax, f"no run with both an error and {cost}")
            continue
        ax.set_xlabel(xlabel)
        ax.set_ylabel(_label_of(metric))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize="small")
    fig.suptitle("work-precision: error against cost (lower left is better)")
    return _save(fig, path)


def _limit_key(lim: StabilityLimit) -> tuple | None:
    if lim.scheme is None:
        return None
    return (str(lim.scheme), int(lim.extrapolation) if lim.extrapolation is not None else -1)


def _plot_stability_map(
    path: Path, rows: list[dict], limits: list[StabilityLimit], config: dict
) -> Path:
    varying = _varying_params(rows, config)
    groups = _groups(rows, varying)
    columns: list[tuple[str, list[dict], list[StabilityLimit]]] = []
    used: set[int] = set()
    for key, rs in groups.items():
        # a limit goes to the first column of its scheme and order whose swept parameters agree
        # with the limit's own (a limit without parameters: the first column of its kind)
        cells = dict(key[2])
        mine = [
            lim
            for lim in limits
            if id(lim) not in used
            and _limit_key(lim) == key[:2]
            and all(
                cells.get(n, _hashable(v)) == _hashable(v) for n, v in (lim.params or {}).items()
            )
        ]
        used.update(id(lim) for lim in mine)
        columns.append((_key_label(key), rs, mine))
    for lim in limits:
        if id(lim) not in used:
            columns.append((lim.label or "limit", [], [lim]))
    fig = Figure(figsize=(max(6.4, 1.6 * len(columns) + 4.0), 5.2), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    if not columns:
        _no_data(ax, "no runs")
        return _save(fig, path)
    for x, (_, rs, lims) in enumerate(columns):
        for status, (marker, color) in _STATUS_STYLE.items():
            hs = [
                _num(r["step"]) for r in rs if r.get("status") == status and _finite(r.get("step"))
            ]
            if hs:
                ax.scatter([x] * len(hs), hs, marker=marker, color=color, s=40, zorder=3)
        for lim in lims:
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
            if lim.theory is not None and math.isfinite(lim.theory) and lim.theory > 0:
                ax.plot([x - 0.4, x + 0.26], [lim.theory] * 2, "--", color="tab:blue", lw=1.2)
    ax.set_yscale("log")
    ax.set_xticks(
        range(len(columns)), [c[0] for c in columns], rotation=20, ha="right", fontsize="small"
    )
    ax.set_xlim(-0.6, len(columns) - 0.4)
    ax.set_ylabel("communication step H [s]")
    ax.grid(True, axis="y", which="both", alpha=0.3)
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
            Line2D([], [], color="tab:blue", ls="--", label="theory"),
        ]
    ax.legend(handles=handles, fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("stability map: runs by step and configuration", fontsize="medium")
    return _save(fig, path)


def _signal_columns(signals: dict, config: dict) -> list[str]:
    wanted = (config.get("report") or {}).get("signals")
    arrays = [a for a in signals.values() if a is not None and getattr(a.dtype, "names", None)]
    if not arrays:
        return []
    common = [
        n
        for n in arrays[0].dtype.names
        if n != "time"
        and all(n in a.dtype.names for a in arrays)
        and arrays[0].dtype[n].kind in "fiub"
    ]  # strings are not plotted
    if wanted:
        return [n for n in wanted if n in common][:3]
    for preferred in (["plant.F_n", "controller.delta"], ["mass.x", "mass.v"]):
        hit = [n for n in preferred if n in common]
        if hit:
            return hit
    return common[:2]


#: signal -> (unit shown, scale from SI); positions and deviations in mm
_SIGNAL_UNITS = {
    "plant.F_n": ("N", 1.0),
    "controller.F_d": ("N", 1.0),
    "controller.e_F": ("N", 1.0),
    "controller.delta": ("mm", 1e3),
    "plant.x_D": ("mm", 1e3),
    "plant.y_D": ("mm", 1e3),
    "plant.z_D": ("mm", 1e3),
    "plant.penetration": ("mm", 1e3),
    "controller.e_x": ("mm", 1e3),
    "controller.e_y": ("mm", 1e3),
    "mass.x": ("m", 1.0),
    "mass.v": ("m/s", 1.0),
}
REFERENCE_KEY = "monolithic reference"


def _unit(column: str) -> tuple[str, float]:
    return _SIGNAL_UNITS.get(column, ("", 1.0))


def _axis_label(column: str, prefix: str = "") -> str:
    unit = _unit(column)[0]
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


def largest_difference(signals: dict, rows: list[dict], config: dict) -> dict | None:
    """Where the runs differ most from the reference, per plotted signal: for the first signal
    column, the run, the time and the value (in the shown unit) of the largest |y - y_ref|
    (the reference interpolated onto the run's times), and the window around it that the
    signals figure zooms into. None without a reference or other runs."""
    cols = _signal_columns(signals, config)
    ref_id, ref = _reference_of(signals, rows)
    if not cols or ref is None:
        return None
    c = cols[0]
    unit, scale = _unit(c)
    best = None
    for run_id, sig in signals.items():
        if run_id == ref_id or sig is None or len(sig) < 2:
            continue
        t = np.asarray(sig["time"], dtype=float)
        d = np.abs(
            np.asarray(sig[c], dtype=float)
            - np.interp(t, np.asarray(ref["time"], float), np.asarray(ref[c], float))
        )
        if not np.isfinite(d).any():
            continue
        i = int(np.nanargmax(d))
        if best is None or d[i] > best["value"]:
            best = {"column": c, "run_id": run_id, "time": float(t[i]), "value": float(d[i])}
    if best is None or not best["value"] > 0:
        return None  # no run differs from the reference anywhere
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


def _run_label(run_id: str, r: dict) -> str:
    if run_id == REFERENCE_KEY:
        return "monolithic reference (solve_ivp)"
    label = f"{run_id}: {r.get('scheme', '?')}, H = {format_value(r.get('step'), 4)} s"
    if _finite(r.get("extrapolation")):
        label += f", k = {int(_num(r['extrapolation']))}"
    if r.get("status") and r.get("status") != "stable":
        label += f" ({r['status']})"
    return label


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
    stable_range = {c: [math.inf, -math.inf] for c in cols}
    for run_id, sig in signals.items():
        if (
            sig is not None
            and len(sig)
            and (run_id == ref_id or by_id.get(run_id, {}).get("status") == "stable")
        ):
            for c in cols:
                y = np.asarray(sig[c], dtype=float) * _unit(c)[1]
                y = y[np.isfinite(y)]
                if len(y):
                    stable_range[c] = [
                        min(stable_range[c][0], y.min()),
                        max(stable_range[c][1], y.max()),
                    ]
    for i, (run_id, sig) in enumerate(signals.items()):
        if sig is None or not len(sig):
            continue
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
            scale = _unit(c)[1]
            y = np.asarray(sig[c], dtype=float) * scale
            row_axes[0].plot(t, y, label=label, **style)
            if where and not is_ref:
                d = np.abs(
                    y
                    - np.interp(
                        t, np.asarray(ref["time"], float), np.asarray(ref[c], float) * scale
                    )
                )
                d = np.where(d > 0, d, np.nan)  # exact agreement has no logarithm
                for ax in row_axes[1:]:
                    ax.plot(t, d, lw=0.9, color=style["color"], label=label)
    for row_axes, c in zip(grid, cols):
        ax = row_axes[0]
        ax.set_ylabel(_axis_label(c))
        ax.grid(True, alpha=0.3)
        lo, hi = stable_range[c]
        y0, y1 = ax.get_ylim()
        if math.isfinite(lo) and hi > lo and (y1 - y0) > 3 * (hi - lo):
            pad = 0.15 * (hi - lo)
            ax.set_ylim(lo - pad, hi + pad)  # a diverged run would hide the stable ones
            ax.set_title("y range of the stable runs (diverged runs clipped)", fontsize="small")
        if where:
            unit = _unit(c)[0]
            for ax in row_axes[1:]:
                ax.set_yscale("log")
                ax.set_ylabel(f"|{c} - reference|" + (f" [{unit}]" if unit else ""))
                ax.grid(True, which="both", alpha=0.3)
            row_axes[2].set_xlim(*where["window"])
            _autoscale_visible_log(row_axes[2])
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


def _tradeoff_rows(rows: list[dict]) -> list[dict]:
    return [
        r
        for r in rows
        if _stable(r)
        and _W_DELTA in (r.get("params") or {})
        and _finite(r.get("force_drop_in_defect"))
        and _finite(r.get("mean_delta_in_defect"))
    ]


def _plot_tradeoff(path: Path, rows: list[dict]) -> Path:
    fig = Figure(figsize=(7.5, 5.2), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    curves: dict[tuple, list[dict]] = {}
    for r in _tradeoff_rows(rows):
        k = r.get("extrapolation")
        curves.setdefault(
            (_num(r["step"]), str(r.get("scheme")), int(_num(k)) if _finite(k) else -1), []
        ).append(r)
    for i, (key, rs) in enumerate(sorted(curves.items())):
        rs.sort(key=lambda r: _num(r["params"][_W_DELTA]))
        x = [1e3 * _num(r["mean_delta_in_defect"]) for r in rs]
        y = [_num(r["force_drop_in_defect"]) for r in rs]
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
                    f"w_delta={format_value(r['params'][_W_DELTA], 4)}",
                    (xi, yi),
                    textcoords="offset points",
                    xytext=(5, 5),
                    fontsize="x-small",
                )
    ax.set_xlabel("mean path deviation delta in the defect [mm]")
    ax.set_ylabel("force drop F_d - F_n in the defect [N]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title("cooperation gain: force against path in the defect", fontsize="medium")
    return _save(fig, path)


# ------------------------------------------------------------------------------ Markdown


def _params_text(row: dict, varying: list[str]) -> str:
    p = row.get("params") or {}
    return ", ".join(f"{n}={_param_text(p.get(n))}" for n in varying if n in p) or "-"


def _summary(rows: list[dict], config: dict, varying: list[str]) -> list[str]:
    n = len(rows)
    counts = {
        s: sum(1 for r in rows if r.get("status") == s) for s in ("stable", "diverged", "failed")
    }
    steps = sorted({_num(r.get("step")) for r in rows if _finite(r.get("step"))})
    schemes = list(OrderedDict.fromkeys(str(r.get("scheme")) for r in rows))
    ks = sorted({int(_num(r["extrapolation"])) for r in rows if _finite(r.get("extrapolation"))})
    lines = [
        f"{n} runs: {counts['stable']} stable, {counts['diverged']} diverged, "
        f"{counts['failed']} failed."
    ]
    if steps:
        lines.append(
            f"Steps: {format_value(steps[0], 4)} .. {format_value(steps[-1], 4)} s "
            f"({len(steps)} values); schemes: {', '.join(schemes)}; extrapolation "
            f"orders: {', '.join(map(str, ks)) or 'n/a'}."
        )
    if varying:

        def order(text: str):  # numbers by value (0, 5000, 10000), anything else after them
            x = _num(json.loads(text)) if text not in ("null", "") else math.nan
            return (0, x, text) if math.isfinite(x) else (1, 0.0, text)

        vals = {
            v: sorted(
                {json.dumps((r.get("params") or {}).get(v), default=str) for r in rows}, key=order
            )
            for v in varying
        }
        lines.append(
            "Swept parameters: "
            + "; ".join(f"{v} = {', '.join(vs)}" for v, vs in vals.items())
            + "."
        )
    extra = []
    for key, what in (
        ("stop_time", "stop time {} s"),
        ("reference", "reference: {}"),
        ("system", "system: {}"),
    ):
        if config.get(key) not in (None, ""):
            extra.append(what.format(config[key]))
    if extra:
        text = "; ".join(extra)
        lines.append(text[0].upper() + text[1:] + ".")
    return [" ".join(lines)]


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


def _findings(rows, limits, orders, metric, varying, tradeoff) -> list[str]:
    out = []
    for f in orders:
        unit = METRIC_LABELS.get(metric, (metric, ""))[1]
        unit = f" {unit}" if unit else ""
        if math.isfinite(f["order"]):
            text = (
                f"- {f['label']}: {METRIC_LABELS.get(metric, (metric,))[0]} falls with "
                f"order p = {f['order']:.2f} ({f['points']} steps, "
                f"{format_value(_shown(metric, f['error_at_max']))}{unit} at H = "
                f"{format_value(f['step_max'], 4)} s to "
                f"{format_value(_shown(metric, f['error_at_min']))}{unit} at H = "
                f"{format_value(f['step_min'], 4)} s)"
            )
            if f["points"] == 2:
                text += (
                    "; through 2 points only, the slope of a line, not a fit: a third step "
                    "would check it"
                )
            out.append(text + ".")
        else:
            out.append(
                f"- {f['label']}: one stable step only (H = {format_value(f['step_min'], 4)}"
                f" s, {format_value(_shown(metric, f['error_at_min']))}{unit}); no order "
                f"can be fitted."
            )
    for lim in limits:
        a, b = lim.bracket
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
            out.append(
                f"- {lim.label}: stable up to the largest step tried, {format_value(a, 5)} s."
            )
        elif b is not None:
            out.append(
                f"- {lim.label}: unstable down to the smallest step tried, {format_value(b, 5)} s."
            )
        if not lim.monotone:
            out.append(f"  - non-monotone: {lim.note}")
    bad = [r for r in rows if r.get("status") in ("diverged", "failed")]
    if bad:
        by = OrderedDict()
        for r in bad:
            by.setdefault(r.get("status"), []).append(r)
        for status, rs in by.items():
            smallest = min(
                (_num(r.get("step")) for r in rs if _finite(r.get("step"))), default=math.nan
            )
            out.append(
                f"- {len(rs)} run(s) {status}; the smallest such step is "
                f"{format_value(smallest, 4)} s (see the table below)."
            )
    if tradeoff:
        lo = min(tradeoff, key=lambda r: _num(r["params"][_W_DELTA]))
        hi = max(tradeoff, key=lambda r: _num(r["params"][_W_DELTA]))
        out.append(
            f"- Cooperation gain: from w_delta = {format_value(lo['params'][_W_DELTA], 4)} "
            f"to {format_value(hi['params'][_W_DELTA], 4)} N/m the force drop in the defect "
            f"goes from {format_value(lo['force_drop_in_defect'])} to "
            f"{format_value(hi['force_drop_in_defect'])} N and the mean deviation from "
            f"{format_value(1e3 * _num(lo['mean_delta_in_defect']))} to "
            f"{format_value(1e3 * _num(hi['mean_delta_in_defect']))} mm "
            f"(H = {format_value(lo['step'], 4)} s, {lo.get('scheme')})."
        )
        by_w: dict[float, list[dict]] = {}
        for r in tradeoff:
            by_w.setdefault(_num(r["params"][_W_DELTA]), []).append(r)
        spread = [
            (
                max(_num(r["force_drop_in_defect"]) for r in rs)
                - min(_num(r["force_drop_in_defect"]) for r in rs),
                1e3
                * (
                    max(_num(r["mean_delta_in_defect"]) for r in rs)
                    - min(_num(r["mean_delta_in_defect"]) for r in rs)
                ),
            )
            for rs in by_w.values()
            if len({_num(r["step"]) for r in rs}) > 1
        ]
        if spread:
            steps_ = sorted({_num(r["step"]) for r in tradeoff})
            out.append(
                f"- Step-size dependence of the trade-off: over H = "
                f"{format_value(steps_[0], 4)} .. {format_value(steps_[-1], 4)} s the force "
                f"drop at one w_delta varies by at most "
                f"{format_value(max(f for f, _ in spread))} N and the mean deviation by at "
                f"most {format_value(max(d for _, d in spread))} mm."
            )
    return out or ["- No stable run and no stability limit: nothing to state."]


def _markdown(
    out_dir: Path,
    rows: list[dict],
    limits: list[StabilityLimit],
    config: dict,
    metrics: list[str],
    figures: list[Path],
) -> str:
    varying = _varying_params(rows, config)
    metric = metrics[0] if metrics else None
    orders = fitted_orders(rows, metric, config) if metric else []
    tradeoff = _tradeoff_rows(rows)
    title = config.get("name") or config.get("system") or out_dir.name
    md = [f"# Step-size study: {title}", ""]
    md += _summary(rows, config, varying) + [""]
    md += ["## Findings", ""]
    md += _findings(rows, limits, orders, metric, varying, tradeoff) + [""]

    md += ["## Convergence", ""]
    if metric is None:
        md += ["No stable run has a finite error against the reference, so no order is fitted.", ""]
    else:
        md += [
            f"Error measure: {_label_of(metric)} (least-squares fit of log e = log C + p log H "
            f"over the stable runs).",
            "",
        ]
        for m in metrics[1:3]:
            md += [f"Also plotted: {_label_of(m)}."]
        md += [""]
        body = []
        for m in metrics[:3]:
            for f in fitted_orders(rows, m, config):
                body.append(
                    [
                        f["label"],
                        m,
                        f"{format_value(f['step_min'], 4)} .. {format_value(f['step_max'], 4)}",
                        f["points"],
                        "n/a"
                        if not math.isfinite(f["order"])
                        else f"{f['order']:.2f}"
                        + (" (2 points, no fit)" if f["points"] == 2 else ""),
                        format_value(_shown(m, f["error_at_min"])),
                        format_value(_shown(m, f["error_at_max"])),
                    ]
                )
        md += _table(
            [
                "configuration",
                "metric",
                "steps [s]",
                "points",
                "order p",
                "error at smallest step",
                "error at largest step",
            ],
            body,
        ) + [""]
        # observed orders between neighbouring steps, as the rows give them
        obs = [r for r in rows if _stable(r) and _finite(r.get("observed_order"))]
        if obs:
            md += ["Observed order between neighbouring steps (per run, from the rows):", ""]
            md += _table(
                ["configuration", "step [s]", "observed order"],
                [
                    [
                        _key_label(_key(r, varying)),
                        format_value(r["step"], 4),
                        f"{_num(r['observed_order']):.2f}",
                    ]
                    for r in obs
                ],
            ) + [""]

        md += [f"## Best and worst runs (by {_label_of(metric)})", ""]
        ranked = sorted(
            (r for r in rows if _stable(r) and _finite(r.get(metric))),
            key=lambda r: _num(r[metric]),
        )
        picks = [("best", r) for r in ranked[:3]]
        picks += [("worst", r) for r in ranked[::-1][:3] if r not in ranked[:3]]
        cols = [
            c
            for c in ("ref_max_force_diff", "ref_max_position_diff", "max_force_error", "max_delta")
            if c != metric and any(_finite(r.get(c)) for _, r in picks)
        ]
        # a column with one value in every stable run says nothing about the step: a note
        stable_rows = [r for r in rows if _stable(r)]
        constant = [
            c
            for c in cols
            if len(stable_rows) > 1
            and len({_num(r.get(c)) for r in stable_rows}) == 1
            and _finite(stable_rows[0].get(c))
        ]
        cols = [c for c in cols if c not in constant]
        md += _table(
            ["rank", "run", "scheme", "k", "step [s]", "parameters", _label_of(metric)]
            + [_label_of(c) for c in cols]
            + ["doStep calls", "wall time [s]"],
            [
                [
                    w,
                    r.get("run_id"),
                    r.get("scheme"),
                    format_value(r.get("extrapolation")),
                    r.get("step_exact") or format_value(r.get("step"), 4),
                    _params_text(r, varying),
                    format_value(_shown(metric, r[metric])),
                ]
                + [format_value(_shown(c, r.get(c))) for c in cols]
                + [format_value(r.get("do_step_calls"), 9), format_value(r.get("wall_time_s"))]
                for w, r in picks
            ],
        ) + [""]
        for c in constant:
            md += [
                f"{_label_of(c)} is {format_value(_shown(c, stable_rows[0][c]))} in every "
                f"stable run, so the table leaves it out: it does not change with the step "
                f"(for the paper system it is set by the start-up transient).",
                "",
            ]

    md += ["## Stability limits", ""]
    if limits:
        md += [
            "Bisection over the step counts N = (T - t0)/H (every tried step fits the stop "
            "time); estimate = midpoint of the bracket.",
            "",
        ]
        md += _limits_section(limits) + [""]
    else:
        md += ["No bisection was run.", ""]

    bad = [r for r in rows if r.get("status") in ("diverged", "failed")]
    md += ["## Diverged and failed runs", ""]
    if bad:
        md += _table(
            ["run", "scheme", "k", "step [s]", "parameters", "status", "time [s]", "reason"],
            [
                [
                    r.get("run_id"),
                    r.get("scheme"),
                    format_value(r.get("extrapolation")),
                    r.get("step_exact") or format_value(r.get("step"), 4),
                    _params_text(r, varying),
                    r.get("status"),
                    format_value(r.get("fail_time"), 5),
                    r.get("reason") or "",
                ]
                for r in bad
            ],
        ) + [""]
    else:
        md += ["None: every run finished within its bounds.", ""]

    if tradeoff:
        md += ["## Cooperation gain (w_delta) in the defect", ""]
        md += _table(
            ["w_delta [N/m]", "step [s]", "scheme", "k", "force drop [N]", "mean delta [mm]"],
            [
                [
                    format_value(r["params"][_W_DELTA], 5),
                    format_value(r["step"], 4),
                    r.get("scheme"),
                    format_value(r.get("extrapolation")),
                    format_value(r["force_drop_in_defect"], 4),
                    format_value(1e3 * _num(r["mean_delta_in_defect"]), 4),
                ]
                for r in sorted(
                    tradeoff, key=lambda r: (_num(r["step"]), _num(r["params"][_W_DELTA]))
                )
            ],
        )
        md += [""]
    elif any(_W_DELTA in (r.get("params") or {}) for r in rows):
        md += [
            "## Cooperation gain (w_delta)",
            "",
            "No stable run of the w_delta sweep has force_drop_in_defect and "
            "mean_delta_in_defect: no trade-off curve.",
            "",
        ]

    md += ["## Cost", ""]
    body = []
    for key, rs in _groups(rows, varying).items():
        calls = [_num(r.get("do_step_calls")) for r in rs if _finite(r.get("do_step_calls"))]
        wall = [_num(r.get("wall_time_s")) for r in rs if _finite(r.get("wall_time_s"))]
        rtf = [_num(r.get("real_time_factor")) for r in rs if _finite(r.get("real_time_factor"))]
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
    md += _table(
        [
            "configuration",
            "runs",
            "doStep calls",
            "wall time, total [s]",
            "real-time factor, median",
        ],
        body,
    ) + [""]

    md += ["## Figures", ""]
    md += [f"![{p.stem}]({p.name})" for p in figures] + [""]
    return "\n".join(md)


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


def write_report(
    out_dir: Path,
    rows: list[dict],
    limits: list[StabilityLimit],
    config: dict,
    signals: dict[str, np.ndarray] | None = None,
) -> list[Path]:
    """Write the plots and ``report.md`` of a study into ``out_dir``.

    Parameters
    ----------
    out_dir : Path
        Study folder (created).
    rows : list of dict
        One per run, with at least :data:`REQUIRED_KEYS` (NaN/None where not applicable);
        optional ``force_drop_in_defect`` (N) and ``mean_delta_in_defect`` (m) for the w_delta
        trade-off.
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

    Returns
    -------
    list of Path
        The written files, ``report.md`` last.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = list(rows or [])
    limits = list(limits or [])
    config = dict(config or {})
    metrics = error_metrics(rows, config)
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
    if _tradeoff_rows(rows):
        figures.append(_plot_tradeoff(out / "tradeoff.png", rows))
    written = list(figures)
    if limits:
        path = out / "stability_limits.json"
        path.write_text(json.dumps([lim.as_dict() for lim in limits], indent=2) + "\n")
        written.append(path)
    path = out / "report.md"
    text = _markdown(out, rows, limits, config, metrics, figures)
    where = largest_difference(signals, rows, config) if signals else None
    if where:
        text = text.rstrip("\n") + "\n\n" + "\n".join(_difference_section(where)) + "\n"
    path.write_text(text)
    written.append(path)
    return written
