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
slope of a line and says so. Metrics are named and shown as :class:`Labels` says: the generic
:data:`METRIC_LABELS` with a study kind's (``config["report"]["metrics"]``, e.g. the paper's
positions in mm) over them; the best/worst table's columns are :data:`RANKING_COLUMNS` or the
kind's (``config["report"]["ranking"]``). A column
of the best/worst table with one value in every stable run is left out with a note. The
Markdown is a sequence of sections (:data:`SECTIONS`), each a function of one :class:`_Report`;
a kind's extras add findings and sections after the generic ones.

The parts by job: :mod:`.common` (labels, units, numbers as text, grouping), :mod:`.fits` (the
observed order), :mod:`.plots` (error, work-precision, stability map), :mod:`.signals` (the
overlay), :mod:`.tradeoff` and :mod:`.markdown`; this module writes them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import numpy as np

from orchestration.study.report.common import (
    METRIC_LABELS,
    RANKING_COLUMNS,
    REQUIRED_KEYS,
    Labels,
    format_value,
    run_name,
)
from orchestration.study.report.fits import error_metrics, fit_order, fitted_orders
from orchestration.study.report.markdown import SECTIONS, _difference_section, _markdown, _Report
from orchestration.study.report.plots import (
    _plot_errors,
    _plot_stability_map,
    _plot_work_precision,
    plain_log_ticks,
)
from orchestration.study.report.signals import _plot_signals, largest_difference, signals_figure
from orchestration.study.report.tradeoff import Tradeoff, TradeoffAxis
from orchestration.study.stability import StabilityLimit

__all__ = [
    "write_report",
    "fit_order",
    "fitted_orders",
    "error_metrics",
    "format_value",
    "largest_difference",
    "signals_figure",
    "plain_log_ticks",
    "run_name",
    "Tradeoff",
    "TradeoffAxis",
    "SECTIONS",
    "REQUIRED_KEYS",
    "METRIC_LABELS",
    "RANKING_COLUMNS",
    "Labels",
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
