"""The observed order of convergence: the least-squares slope of log e against log H per
configuration, and the error metrics a report fits."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from orchestration.study.report.common import (
    _PREFERRED_ERRORS,
    _finite,
    _groups,
    _key_label,
    _num,
    _stable,
    _varying_params,
)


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
