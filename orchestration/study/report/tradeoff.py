"""Trade-offs: two metrics of a parameter sweep against each other, one curve per step (a figure,
a table and findings); a study kind contributes them to the report (``extras``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from matplotlib.figure import Figure

from orchestration.study.report.common import (
    _finite,
    _h,
    _num,
    _stable,
    _table,
    format_value,
)
from orchestration.study.report.plots import _save


@dataclass(frozen=True)
class TradeoffAxis:
    """One metric of a :class:`Tradeoff`: the row key and how the report names it.

    Attributes
    ----------
    metric : str
        Row key.
    short : str
        Name in the table header ("force drop").
    text : str
        Name in the findings ("force drop in the defect").
    axis : str
        Axis label without the unit.
    unit : str
        The unit shown ("" for none).
    scale : float
        Factor from the row's value to ``unit`` (e.g. 1e3 from m to mm).
    """

    metric: str
    short: str
    text: str
    axis: str
    unit: str = ""
    scale: float = 1.0

    def shown(self, row: dict) -> float:
        return _num(row[self.metric]) * self.scale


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
    return axis.scale * (max(values) - min(values))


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
