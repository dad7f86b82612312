"""Study kinds: what a study needs to know about a system that FMI does not tell.

The study engine knows FMUs, connections and signals, not robots. A system described by a file
(TOML, JSON, SSP) needs nothing more: its runs are compared with the finest step of the same
scheme and order, and they have only FMI-generic metrics. A *kind* is a system that comes with
more: the code that builds it (and its FMUs), a reference solution of its own (e.g. the paper's
monolithic model), default metric signals and verdict bounds, and metrics of its own domain. The
command line (the top layer) passes the paper's kind in (``orchestration.paper.study:KIND``); the
engine and its worker processes address a kind by that dotted path (:func:`load_kind`), so a task
sent to a fresh interpreter or a Dask worker carries a string, not code.
"""

from __future__ import annotations

from importlib import import_module
from pathlib import Path
from typing import Any, Callable, Mapping, Protocol, runtime_checkable

import numpy as np

from orchestration.errors import UsageError

__all__ = ["StudyKind", "ReferenceRun", "load_kind", "kind_ref"]


class ReferenceRun(Protocol):
    """What :meth:`StudyKind.reference` returns: ``signals`` (structured array with ``time``
    and the compared outputs) and ``info`` (a JSON-ready dict written into ``study.json``)."""

    signals: np.ndarray
    info: dict


@runtime_checkable
class StudyKind(Protocol):
    """A system with code of its own (see the module docstring).

    Attributes
    ----------
    name : str
        The kind's name; also the ``kind`` of its :class:`~orchestration.study.config.MetricSpec`
        (the kind's :meth:`metrics` run only while the metric spec names it).
    ref : str
        ``"package.module:ATTRIBUTE"`` of this object, imported by worker processes.
    metric_defaults : mapping
        The fields of its :class:`~orchestration.study.config.MetricSpec` (``metrics.*`` keys
        of a study file override them).
    verdict_defaults : mapping
        Fields of its :class:`~orchestration.study.config.VerdictSpec` (e.g. bounds).
    default_reference : str
        "monolithic" (the kind has a :meth:`reference` solution) or "finest".
    row_columns : tuple, optional
        The columns of its own :meth:`metrics` in a row, as ``(after, names)`` pairs: ``names``
        follow the generic column ``after`` in ``runs.csv`` (NaN where a run has no value).
    report_extras : tuple, optional
        Sections of its own for the study report (e.g. a
        :class:`~orchestration.study.report.Tradeoff`), passed to ``write_report(extras=...)``.
    metric_labels : mapping, optional
        ``metric -> (what, unit, factor)``: how the report names a metric of its rows and shows
        its value (times factor, in unit), over the generic
        :data:`~orchestration.study.report.METRIC_LABELS`.
    ranking_columns : tuple of str or None
        The columns of the report's best/worst table besides the ranking metric (that is
        ``metrics.order_metric``), instead of the generic
        :data:`~orchestration.study.report.RANKING_COLUMNS` (None: the generic ones).
    report_signals : tuple of str, optional
        The signals the report overlays, those of them that were recorded (without any, the
        first two recorded columns).
    signal_units : mapping, optional
        ``column -> (unit, factor)``: how the report shows a signal, over the unit its FMU
        declares (e.g. positions in mm, factor 1e3).

    The attributes are read-only (a frozen dataclass is a kind).
    """

    @property
    def name(self) -> str: ...
    @property
    def ref(self) -> str: ...
    @property
    def metric_defaults(self) -> Mapping[str, Any]: ...
    @property
    def verdict_defaults(self) -> Mapping[str, Any]: ...
    @property
    def default_reference(self) -> str: ...
    @property
    def ranking_columns(self) -> tuple[str, ...] | None: ...

    def ensure_fmus(self, fmu_dir: Path, note: Callable[[str], None]) -> None:
        """Build the kind's FMUs into ``fmu_dir`` if missing or stale (``note``: one line
        before building)."""

    def build_system(self, params: Mapping[str, Any], fmu_dir: Path, preset: str):
        """The :class:`~orchestration.system.model.System` of one parameter combination."""

    def reference_fingerprint(self) -> dict[str, str]:
        """Fingerprints of the code behind :meth:`reference` (part of its run ids, so that a
        changed model is run again rather than read from the cache)."""

    def reference(
        self, params: Mapping[str, Any], preset: str, stop_time: float, interval: float, rtol: float
    ) -> ReferenceRun:
        """The reference solution of one parameter combination (raises if it fails)."""

    def metrics(self, signals: np.ndarray, spec) -> dict[str, float]:
        """The kind's own metrics of a stable run (the tracking columns of a row)."""


def kind_ref(kind: "StudyKind | str | None") -> str | None:
    """The dotted path of ``kind`` (itself if a string)."""
    return kind if kind is None or isinstance(kind, str) else kind.ref


def load_kind(kind: "StudyKind | str | None") -> StudyKind | None:
    """The kind object of ``kind``: itself, or imported from ``"module:ATTRIBUTE"``; a path that
    does not name one is a usage error naming it."""
    if kind is None or not isinstance(kind, str):
        if kind is not None and not isinstance(kind, StudyKind):
            raise UsageError(f"study kind {kind!r} is not a StudyKind")
        return kind
    module, sep, attr = kind.partition(":")
    try:
        if not sep or not attr:
            raise ValueError("give it as package.module:ATTRIBUTE")
        obj = getattr(import_module(module), attr)
    except (ImportError, AttributeError, ValueError) as exc:
        raise UsageError(f"study kind '{kind}' cannot be loaded: {exc}") from None
    if not isinstance(obj, StudyKind):
        raise UsageError(f"study kind '{kind}' is not a StudyKind")
    return obj
