"""The study report's ``report.md``: a sequence of sections (:data:`SECTIONS`), each a function of
one :class:`_Report`."""

from __future__ import annotations

import json
import math
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from orchestration.study.report.common import (
    Labels,
    _finite,
    _groups,
    _h,
    _key,
    _key_label,
    _num,
    _param_text,
    _stable,
    _step_of,
    _table,
    _varying_params,
    format_value,
    ranking_columns,
)
from orchestration.study.report.fits import fitted_orders
from orchestration.study.report.signals import REFERENCE_KEY
from orchestration.study.stability import StabilityLimit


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
    labels: Labels = field(init=False)

    def __post_init__(self):
        self.labels = Labels(self.config)
        self.varying = _varying_params(self.rows, self.config)
        self.metric = self.metrics[0] if self.metrics else None
        self.orders = fitted_orders(self.rows, self.metric, self.config) if self.metric else []

    @property
    def bad(self) -> list[dict]:
        return [r for r in self.rows if r.get("status") in ("diverged", "failed")]


def _order_finding(f: dict, metric: str, labels: Labels) -> str:
    unit = labels.unit(metric)
    unit = f" {unit}" if unit else ""
    if not math.isfinite(f["order"]):
        return (
            f"- {f['label']}: one stable step only (H = {_h(f['step_min'])}"
            f" s, {format_value(labels.shown(metric, f['error_at_min']))}{unit}); no order "
            f"can be fitted."
        )
    text = (
        f"- {f['label']}: {labels.what(metric)} falls with "
        f"order p = {f['order']:.2f} ({f['points']} steps, "
        f"{format_value(labels.shown(metric, f['error_at_max']))}{unit} at H = "
        f"{_h(f['step_max'])} s to "
        f"{format_value(labels.shown(metric, f['error_at_min']))}{unit} at H = "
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
    by: dict[str | None, list[dict]] = OrderedDict()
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
    out = [_order_finding(f, rep.metric, rep.labels) for f in rep.orders] if rep.metric else []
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
                    format_value(rep.labels.shown(m, f["error_at_min"])),
                    format_value(rep.labels.shown(m, f["error_at_max"])),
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
        f"Error measure: {rep.labels.label(rep.metric)} (least-squares fit of log e = log C + p log H "
        f"over the stable runs).",
        "",
    ]
    md += [f"Also plotted: {rep.labels.label(m)}." for m in rep.metrics[1:3]] + [""]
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
        for c in ranking_columns(rep.config)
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
    metric, labels = rep.metric, rep.labels
    if metric is None:
        return []
    picks = _picks(rep)
    cols, constant = _ranking_columns(rep, picks)
    header = (
        ["rank", "scheme", "k", "step [s]", "parameters", labels.label(metric)]
        + [labels.label(c) for c in cols]
        + ["doStep calls", "wall time [s]", "cache id"]
    )
    body = [
        [
            w,
            r.get("scheme"),
            format_value(r.get("extrapolation")),
            _step_of(r),
            _params_text(r, rep.varying),
            format_value(labels.shown(metric, r[metric])),
        ]
        + [format_value(labels.shown(c, r.get(c))) for c in cols]
        + [format_value(r.get("do_step_calls"), 9), format_value(r.get("wall_time_s"))]
        + [r.get("run_id")]
        for w, r in picks
    ]
    md = [f"## Best and worst runs (by {labels.label(metric)})", ""] + _table(header, body) + [""]
    stable_rows = [r for r in rep.rows if _stable(r)]
    for c in constant:
        md += [
            f"{labels.label(c)} is {format_value(labels.shown(c, stable_rows[0][c]))} in every "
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
