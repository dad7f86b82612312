"""Metrics of one study run, from the signals the master recorded (every output, every point).

Only FMI-generic metrics, which know nothing about robots: the coupling defect
(:func:`coupling_defects`), the energy through power bonds (:func:`bond_energy`), the distance
from a reference run (:func:`reference_diffs`) and the observed order between neighbouring steps
(:func:`observed_orders`). A study kind's own metrics (the paper's tracking quality) are the
kind's (``StudyKind.metrics(signals, spec) -> dict``); the verdict on a run is
:func:`orchestration.study.stability.study_verdict`.

Every metric is computed on Real signals (float fields); signals of the other FMI types (Integer,
Boolean, String, Enumeration) are carried in the results but enter no metric and no verdict.

Reconstructing what a receiver was given. With one rate, decimation 1 and the initial exchange
(what the study runs), row n holds every output at t_n. Over step n (t_n -> t_{n+1}) a connected
input receives the source's value of row m(n) = n + 1 if the scheme is Gauss-Seidel and the source
is stepped before the receiver, else m(n) = n (Jacobi; or a Gauss-Seidel source stepped after),
and with extrapolation order k it follows the polynomial through rows m, m-1, ..., m-k (the master's
backward differences; order min(k, n) while the history is short). At the step's end that
polynomial is u_end = y_m (k = 0), 2 y_m - y_{m-1} (k = 1), 3 y_m - 3 y_{m-1} + y_{m-2} (k = 2),
its mean over the step u_mean = y_m, y_m + (y_m - y_{m-1})/2, y_m + (3 y_m - 4 y_{m-1} +
y_{m-2})/4 + (y_m - 2 y_{m-1} + y_{m-2})/6.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "reference_diffs",
    "coupling_defects",
    "bond_energy",
    "received_values",
    "observed_orders",
]

NAN = float("nan")


def _on_common_grid(t_a, a, t_b, b):
    """Both series at the points of the coarser one (the finer interpolated linearly), within
    the common time span."""
    if len(t_a) > len(t_b):
        t_a, a, t_b, b = t_b, b, t_a, a
        swap = True
    else:
        swap = False
    keep = (t_a >= t_b[0]) & (t_a <= t_b[-1])
    ta = t_a[keep]
    va = a[keep] if a.ndim == 1 else a[keep, :]
    if b.ndim == 1:
        vb = np.interp(ta, t_b, b)
    else:
        vb = np.column_stack([np.interp(ta, t_b, b[:, j]) for j in range(b.shape[1])])
    return (vb, va) if swap else (va, vb)


def reference_diffs(run: dict[str, np.ndarray], ref: dict[str, np.ndarray] | None, spec) -> dict:
    """Distance of a run from the reference, on the points of the coarser of the two (the finer
    interpolated linearly), over the whole run.

    Parameters
    ----------
    run, ref : dict
        ``time`` and the compared signals (ref None: everything NaN).

    Returns
    -------
    dict
        ``ref_max_force_diff``, ``ref_rms_force_diff`` (N: the largest over ``spec.force``),
        ``ref_max_position_diff``, ``ref_rms_position_diff`` (m: Euclidean distance over
        ``spec.position``), ``ref_max_output_diff`` (the largest over the compared signals) and
        ``ref_max_diff`` (dict: signal -> max |difference|); ``ref_max_force_diff_window`` and
        ``ref_max_position_diff_window``: the maxima for t in ``spec.window`` (NaN if no point
        of the coarser grid lies in it).
    """
    out = {
        "ref_max_force_diff": NAN,
        "ref_rms_force_diff": NAN,
        "ref_max_position_diff": NAN,
        "ref_rms_position_diff": NAN,
        "ref_max_output_diff": NAN,
        "ref_max_diff": {},
        "ref_max_force_diff_window": NAN,
        "ref_max_position_diff_window": NAN,
    }
    if ref is None or len(run["time"]) < 2:
        return out
    inside = _in_window(run, ref, getattr(spec, "window", None))
    compared = _compared(run, ref)
    per = {s: _max_difference(run, ref, s) for s in compared}
    out["ref_max_diff"] = per
    if per:
        out["ref_max_output_diff"] = max(per.values())
    forces = [s for s in spec.force if s in compared]
    if forces:
        d = np.abs(_difference(run, ref, forces))
        out["ref_max_force_diff"] = float(np.max(d))
        out["ref_rms_force_diff"] = float(np.max(np.sqrt(np.mean(d**2, axis=0))))
        out["ref_max_force_diff_window"] = float(np.max(d[inside])) if inside.any() else NAN
    pos = [s for s in spec.position if s in compared]
    if pos:
        d = np.sqrt(np.sum(_difference(run, ref, pos) ** 2, axis=1))
        out["ref_max_position_diff"] = float(np.max(d))
        out["ref_rms_position_diff"] = float(np.sqrt(np.mean(d**2)))
        out["ref_max_position_diff_window"] = float(np.max(d[inside])) if inside.any() else NAN
    return out


def _in_window(run: dict, ref: dict, window) -> np.ndarray:
    """Which points of the common grid (:func:`_on_common_grid`) lie in ``window`` ([t0] or
    [t0, t1], s; None: none)."""
    t, _ = _on_common_grid(run["time"], run["time"], ref["time"], ref["time"])
    if not window:
        return np.zeros(len(t), dtype=bool)
    return (t >= window[0]) & (t <= (window[1] if len(window) > 1 else math.inf))


def _compared(run: dict, ref: dict) -> list[str]:
    """The Real signals of the run that the reference has too."""
    return [s for s in run if s != "time" and s in ref and run[s].dtype.kind == "f"]


def _max_difference(run: dict, ref: dict, name: str) -> float:
    """max |run - ref| of one signal on the coarser grid (NaN if the runs do not overlap)."""
    a, b = _on_common_grid(run["time"], run[name], ref["time"], ref[name])
    return float(np.max(np.abs(a - b))) if len(a) else NAN


def _difference(run: dict, ref: dict, names: list[str]) -> np.ndarray:
    """run - ref of the signals ``names`` on the coarser grid, one column each."""
    a, b = _on_common_grid(
        run["time"],
        np.column_stack([run[s] for s in names]),
        ref["time"],
        np.column_stack([ref[s] for s in names]),
    )
    return a - b


def received_values(y: np.ndarray, order: int, ahead: bool) -> tuple[np.ndarray, np.ndarray]:
    """What a receiver was given over each step, from the source's recorded values ``y`` (rows
    0..N): the input at the step's end and its mean over the step (module docstring).

    Parameters
    ----------
    y : array, shape (N + 1,)
    order : int
        Extrapolation order of the connection (0, 1, 2).
    ahead : bool
        The source is stepped before the receiver (Gauss-Seidel): m(n) = n + 1, else n.

    Returns
    -------
    (u_end, u_mean) : arrays, shape (N,)
    """
    N = len(y) - 1
    n = np.arange(N)
    m = n + 1 if ahead else n
    y0 = y[m]
    k = np.minimum(order, n)  # transfers so far: n + 1
    y1 = y[np.maximum(m - 1, 0)]
    y2 = y[np.maximum(m - 2, 0)]
    u_end = np.where(k == 0, y0, np.where(k == 1, 2 * y0 - y1, 3 * y0 - 3 * y1 + y2))
    lin = y0 + (y0 - y1) / 2
    quad = y0 + (3 * y0 - 4 * y1 + y2) / 4 + (y0 - 2 * y1 + y2) / 6
    u_mean = np.where(k == 0, y0, np.where(k == 1, lin, quad))
    return u_end, u_mean


def _ahead(meta: dict, source: str, target: str) -> bool:
    if meta["scheme"] != "gauss-seidel":
        return False
    seq = meta["order"]
    return source != target and seq.index(source) < seq.index(target)


def _single_rate(meta: dict) -> bool:
    return all(k == 1 for k in meta["rates"].values()) and meta["decimation"] == 1


def coupling_defects(
    signals: np.ndarray, meta: dict, connections: list[tuple[str, str, str, str]]
) -> dict[str, float]:
    """Per connection ``"src -> dst"``: max over the steps of |u_end(n) - y(t_{n+1})|, the jump
    between the (held or extrapolated) input the receiver had at the end of a step and the
    source's actual value there (rollback-free connection defect, docs/cosimulation.md 3.1).
    Units: the signal's. Empty if the run is multirate or decimated."""
    if not _single_rate(meta) or len(signals) < 2:
        return {}
    out = {}
    for si, sv, ti, tv in connections:
        y = signals[f"{si}.{sv}"]
        if y.dtype.kind != "f":
            continue  # not a Real connection
        k = int(meta["extrapolation"].get(f"{ti}.{tv}", 0))
        u_end, _ = received_values(y, k, _ahead(meta, si, ti))
        with np.errstate(invalid="ignore"):
            d = np.abs(u_end - y[1:])
        out[f"{si}.{sv} -> {ti}.{tv}"] = float(np.max(d)) if np.all(np.isfinite(d)) else NAN
    return out


def bond_energy(
    signals: np.ndarray, meta: dict, connections: list[tuple[str, str, str, str]], bonds: list[dict]
) -> tuple[float, float]:
    """Energy through the power bonds, J, seen from the receiver and from the source.

    For a bond (effort input e of the receiver, fed by source output y; the receiver's flow f,
    displacement x = integral of f):

    * receiver: E_r = sum_n u_mean(n) (x_{n+1} - x_n), the work of the effort the receiver was
      actually given (held or extrapolated) over the displacement it made;
    * source: E_s = sum_n (y_n + y_{n+1})/2 (x_{n+1} - x_n), the work of the source's own
      (continuous, trapezoidal) effort over the same displacement.

    Without a displacement output, x_{n+1} - x_n = (f_n + f_{n+1})/2 (t_{n+1} - t_n). E_r - E_s is
    the energy residual the coupling creates (docs/cosimulation.md 3.2). Summed over bonds; NaN if
    there are none or the run is multirate or decimated.
    """
    if not bonds or not _single_rate(meta) or len(signals) < 2:
        return NAN, NAN
    src_of = {f"{ti}.{tv}": (si, sv) for si, sv, ti, tv in connections}
    t = signals["time"]
    e_r = e_s = 0.0
    for bond in bonds:
        si, sv = src_of[bond["effort"]]
        ti, tv = bond["effort"].split(".", 1)
        y = signals[f"{si}.{sv}"]
        if bond.get("displacement"):
            dx = np.diff(signals[bond["displacement"]])
        else:
            f = signals[bond["flow"]]
            dx = (f[1:] + f[:-1]) / 2 * np.diff(t)
        k = int(meta["extrapolation"].get(bond["effort"], 0))
        _, u_mean = received_values(y, k, _ahead(meta, si, ti))
        e_r += float(np.sum(u_mean * dx))
        e_s += float(np.sum((y[1:] + y[:-1]) / 2 * dx))
    return e_r, e_s


def _order_between(r: dict, fine: dict, metric: str) -> float:
    """log(e/e_fine)/log(H/H_fine), NaN unless both are stable with finite positive errors."""
    e, ef = r.get(metric, NAN), fine.get(metric, NAN)
    if not (r["status"] == fine["status"] == "stable" and r["step"] > fine["step"]):
        return NAN
    if e is None or ef is None or not (math.isfinite(e) and math.isfinite(ef)):
        return NAN
    if not (e > 0 and ef > 0):
        return NAN
    return math.log(e / ef) / math.log(r["step"] / fine["step"])


def observed_orders(rows: list[dict], metric: str) -> None:
    """Set ``observed_order`` of each row: p = log(e(H)/e(H'))/log(H/H') with H' the next finer
    step of the same scheme, extrapolation and parameters and e the row field ``metric``; NaN for
    the finest step or where an error is missing, zero or not finite."""
    import json

    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        key = (r["scheme"], r["extrapolation"], json.dumps(r["params"], sort_keys=True))
        groups.setdefault(key, []).append(r)
    for group in groups.values():
        group.sort(key=lambda r: r["step"])
        group[0]["observed_order"] = NAN
        for fine, r in zip(group, group[1:]):
            r["observed_order"] = _order_between(r, fine, metric)
