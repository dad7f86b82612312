"""The files of a run: the results table, ``metadata.json``, the figures, the adaptive steps."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # NumPy is imported by the run itself, after its FMUs are unpacking ahead
    import numpy as np

__all__ = ["write_results", "write_trials"]


def write_results(
    signals: np.ndarray,
    out_dir: Path,
    metadata: dict,
    figures: bool = True,
    fmt: str = "csv",
    figure_format: str = "png",
    shown_as: Path | None = None,
    painters: list | None = None,
    stream=None,
    more_figures=None,
) -> list[Path]:
    """Write ``results.<fmt>`` (csv, npz or parquet), ``metadata.json`` and (optionally) the
    figures (``figure_format``: png, pdf or svg) into ``out_dir``; print their sizes, naming the
    folder ``shown_as`` (default ``out_dir``: a run writes into a new folder that then replaces
    the output folder). ``painters`` (from :func:`orchestration.paper.figures.start_painters`,
    started before the run) draw the figures; ``stream`` (a
    :class:`orchestration.output.tables.CsvStream` fed during the run) finishes ``results.csv``.
    Both are ended in any case; what they could not do is done here. ``more_figures(folder)``
    draws figures of the run's own (the reference's weights), counted with the others."""
    from orchestration.output.tables import write_table

    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        meta = out_dir / "metadata.json"
        metadata = dict(metadata, results_file=f"results.{fmt}")
        meta.write_text(json.dumps(metadata, indent=2, default=float) + "\n")
        tables: list[Path] = []

        units = metadata.get("units")

        def table() -> None:
            done = stream.finish(signals, out_dir / "results.csv", units) if stream else None
            tables.append(done or write_table(signals, out_dir, fmt, units))

        figs = (
            _figures(signals, out_dir, metadata, figure_format, table, painters) if figures else []
        )
        if not tables:
            table()
        if figs and more_figures is not None:
            figs += more_figures(out_dir / "figures")
    finally:
        for w in painters or ():
            w.close()
        if stream is not None:
            stream.close()
    written = [tables[0], meta]
    sizes = [f"{p.name} {_size(p.stat().st_size)}" for p in written]
    if figs:
        sizes.append(
            f"{len(figs)} figures ({figure_format}) {_size(sum(p.stat().st_size for p in figs))}"
        )
    print(f"outputs in {shown_as or out_dir}/: {', '.join(sizes)}", flush=True)
    return written + figs


def _figures(signals, out_dir: Path, metadata: dict, fmt: str, table, painters) -> list[Path]:
    """The figures of the paper's system, if ``signals`` has their columns; ``table()`` writes
    the results file meanwhile."""
    from orchestration.paper.figures import REQUIRED, caption_from_metadata, write_figures

    needed = [f for fields in REQUIRED.values() for f in fields]
    missing = sorted(set(needed) - set(signals.dtype.names), key=needed.index)
    if missing:  # the figures are the paper system's: say which of their signals are absent
        names = ", ".join(missing[:4]) + (f", ... ({len(missing)} in all)" if missing[4:] else "")
        print(f"note: no figures: they plot signals not recorded: {names}", flush=True)
    if len(signals) < 2 or missing:
        return []
    # the painters (or a child forked now) draw the figures while this process writes the table
    return write_figures(
        signals,
        out_dir / "figures",
        title=metadata.get("title", ""),
        caption=caption_from_metadata(metadata),
        fmt=fmt,
        processes=2,
        meanwhile=table,
        painters=painters,
    )


def _size(n: float) -> str:
    """Bytes in B, kB, MB or GB (powers of 1000)."""
    if n < 1000:
        return f"{n} B"
    for unit in ("kB", "MB", "GB"):
        n /= 1000
        if n < 1000 or unit == "GB":
            return f"{n:.1f} {unit}"
    raise AssertionError


def write_trials(path: Path, trials: list[dict]) -> Path:
    """The adaptive run's trials: start time, step, error estimate, accepted, reason."""
    import csv

    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "H", "error", "accepted", "reason"])
        for e in trials:
            w.writerow(
                [repr(e["t"]), repr(e["H"]), repr(e["error"]), int(e["accepted"]), e["reason"]]
            )
    return path
