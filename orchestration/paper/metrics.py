"""Tracking-quality numbers of a run of the paper scenario (from its recorded signals)."""

from __future__ import annotations

import numpy as np

__all__ = ["SETTLE_TIME_S", "scenario_metrics", "format_metrics"]

SETTLE_TIME_S = 3.0  # the start-up transient: metrics "after settling" cover t >= this


def scenario_metrics(signals: np.ndarray, settle_time: float = SETTLE_TIME_S) -> dict[str, float]:
    """Metrics of a result array with ``plant.*`` and ``controller.*`` columns.

    Regions, from the true surface height under the tool ``plant.z_s``:

    * off the defect: z_s equals its maximum (the nominal plane), t >= ``settle_time``;
    * in the defect: z_s at least 90 % of the way down to its minimum.

    Returns
    -------
    dict
        ``max_abs_force_error_off_defect`` (N), ``rms_force_error_off_defect`` (N),
        ``mean_force_in_defect`` (N), ``force_drop_in_defect`` (N, mean F_d - F_n there),
        ``mean_delta_in_defect`` (m), ``max_abs_delta_off_defect`` (m),
        ``max_tangential_error`` (m, t >= settle_time), ``max_W_tau_norm``, ``max_W_n_norm``,
        ``max_abs_force_error`` (N, t >= settle_time), ``defect_time_s`` (s spent in the defect).
    """
    t = signals["time"]
    zs = signals["plant.z_s"]
    fn = signals["plant.F_n"]
    fd = signals["controller.F_d"]
    ef = fd - fn
    delta = signals["controller.delta"]
    settled = t >= settle_time
    top, bottom = np.nanmax(zs), np.nanmin(zs)
    depth = top - bottom
    off = settled & (zs >= top - 1e-12)
    inside = (zs <= top - 0.9 * depth) if depth > 0 else np.zeros_like(settled)
    et = np.hypot(signals["controller.e_x"], signals["controller.e_y"])

    def stat(fun, x, mask):
        return float(fun(x[mask])) if np.any(mask) else float("nan")

    dt = np.diff(t, prepend=t[0])
    return {
        "max_abs_force_error_off_defect": stat(np.max, np.abs(ef), off),
        "rms_force_error_off_defect": float(np.sqrt(np.mean(ef[off] ** 2)))
        if off.any()
        else np.nan,
        "mean_force_in_defect": stat(np.mean, fn, inside),
        "force_drop_in_defect": stat(np.mean, ef, inside),
        "mean_delta_in_defect": stat(np.mean, delta, inside),
        "max_abs_delta_off_defect": stat(np.max, np.abs(delta), off),
        "max_tangential_error": stat(np.max, et, settled),
        "max_abs_force_error": stat(np.max, np.abs(ef), settled),
        "max_W_tau_norm": float(np.nanmax(signals["controller.W_tau_norm"])),
        "max_W_n_norm": float(np.nanmax(signals["controller.W_n_norm"])),
        "defect_time_s": float(np.sum(dt[inside])),
    }


# printed unit, scale from the metric's SI value, and the window the metric covers
_SHOWN = {
    "max_abs_force_error_off_defect": ("N", 1.0, "off the defect, t >= {T:g} s"),
    "rms_force_error_off_defect": ("N", 1.0, "off the defect, t >= {T:g} s"),
    "mean_force_in_defect": ("N", 1.0, "in the defect: z_s at least 90 % of the way down"),
    "force_drop_in_defect": ("N", 1.0, "mean F_d - F_n in the defect"),
    "mean_delta_in_defect": ("mm", 1e3, "in the defect"),
    "max_abs_delta_off_defect": ("mm", 1e3, "off the defect, t >= {T:g} s"),
    "max_tangential_error": ("mm", 1e3, "t >= {T:g} s"),
    "max_abs_force_error": (
        "N",
        1.0,
        "t >= {T:g} s: after the start-up transient, whose contact peak it leaves out",
    ),
    "max_W_tau_norm": ("", 1.0, "whole run"),
    "max_W_n_norm": ("", 1.0, "whole run"),
    "defect_time_s": (
        "s",
        1.0,
        "time in the defect window above, shorter than the tool's "
        "whole passage over the depression",
    ),
}


def format_metrics(m: dict[str, float], settle_time: float = SETTLE_TIME_S) -> str:
    """One line per metric: name, value in the unit it is printed in (forces N, deviations and
    errors mm, times s) and the window it covers."""
    lines = []
    for k, v in m.items():
        unit, scale, window = _SHOWN.get(k, ("", 1.0, ""))
        note = f"  ({window.format(T=settle_time)})" if window else ""
        lines.append(f"  {k:34s} {v * scale:12.6g} {unit:2s}{note}")
    return "\n".join(lines)
