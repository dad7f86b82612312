"""The study report's overlay of recorded signals (``signals.png``): the signals in their
display units, the difference to a reference on a log scale, and where it is largest."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from orchestration.study.report.common import _finite, run_name
from orchestration.study.report.plots import _save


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
