"""What ``run`` and ``adaptive`` share: the system, the announcement, and the run itself in a
locked run folder under signals and a timeout (:class:`orchestration.cosim.control.RunControl`),
with the results written whatever the end (finished, failed, interrupted, hung)."""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from orchestration.cli.common import check_positive, resume_collection, system_of
from orchestration.cli.results import write_results
from orchestration.cosim.control import RunControl
from orchestration.output.ownership import OutputFolder, precheck
from orchestration.output.progress import ProgressBar

if TYPE_CHECKING:
    from orchestration.output.tables import CsvStream

__all__ = ["unpack_ahead", "prepare", "announce", "all_units", "CosimRun", "report"]


def unpack_ahead(args: argparse.Namespace) -> None:
    """Start unpacking the paper FMUs of ``args`` (``--fmu-dir``, ``--fmi-version``; not those
    of a ``--system`` file) into the folders of their instances, each in a thread of its own,
    while the main thread imports the master, reads the model descriptions and takes the output
    folder (:func:`orchestration.fmi.unzip.offer`; the unpacking is mostly zlib and writes,
    which leave the interpreter to the main thread). An FMU missing now, or rebuilt or changed
    by the time it is instantiated, is unpacked then, as without."""
    if args.system:
        return
    from orchestration.fmi import unzip
    from orchestration.paper.fmus import FMU_NAMES, fmu_folder

    folder = fmu_folder(Path(args.fmu_dir), int(args.fmi_version or 2))
    for name in FMU_NAMES:
        path = folder / f"{name}.fmu"
        ident = unzip.identity(path)
        if ident is not None:
            job = _Unpacking(path, ident)
            unzip.offer(path, job.top, job.inner, ident, job.ready, job.thread.join)


class _Unpacking:
    """The FMU ``path`` (of :func:`orchestration.fmi.unzip.identity` ``ident``) being unpacked
    in a thread into a new folder (``top``, the FMU in ``inner``)."""

    def __init__(self, path: Path, ident: tuple[int, ...]) -> None:
        import threading

        from orchestration.fmi import unzip

        self.top, self.inner = unzip.new_folder()
        self.done = False
        self.thread = threading.Thread(
            target=self._unpack, args=(path, ident), name=f"unpack {path.name}", daemon=True
        )
        self.thread.start()

    def _unpack(self, path: Path, ident: tuple[int, ...]) -> None:
        from orchestration.fmi import unzip

        try:
            unzip.unpack(path, self.inner, str(path), ident)
            self.done = True
        except Exception:  # noqa: BLE001 - unpacked again when instantiated, its error then
            pass

    def ready(self) -> bool:
        """Whether the FMU was unpacked whole (waits for it)."""
        self.thread.join()
        return self.done


def prepare(args: argparse.Namespace, rates: dict[str, int] | None = None, kind: str = "run"):
    """Check the run's flags and its output folder (of ``kind``), build the system (``rates``:
    instance steps) and print what runs.

    Returns ``(resolved, scheme, order, title)``; bad input raises before anything is written.
    """
    from orchestration.cosim.plan import Scheme, algebraic_loop_warnings, check_order

    check_positive("--stop-time", args.stop_time)
    check_positive("--timeout", args.timeout)
    precheck(args.output, kind)
    system = system_of(args)
    for name, k in (rates or {}).items():
        system.instance(name).rate = k
    resolved = system.resolve()
    scheme = Scheme.parse(args.scheme)
    order = (
        check_order(resolved, [s.strip() for s in args.order.split(",")]) if args.order else None
    )
    for w in algebraic_loop_warnings(resolved, scheme, order):
        print(f"robocosim: warning: {w}", file=sys.stderr)
    title = (
        f"co-simulation of {args.system}" if args.system else f"co-simulation, preset {args.preset}"
    )
    return resolved, scheme, order, title


def all_units(resolved) -> dict[str, str]:
    """The unit of every variable of ``resolved`` that declares one, as the column it would be."""
    from orchestration.cosim.result import column_units

    columns = [f"{n}.{v}" for n, i in resolved.infos.items() for v in i.variables]
    return column_units(resolved, columns)


def announce(resolved, what: str) -> None:
    """The first lines of a run: instances, ``what`` (step and scheme), unconnected inputs."""
    print(f"co-simulation: {len(resolved.infos)} instances, {what}", flush=True)
    if resolved.start_inputs:
        print(
            f"note: unconnected inputs at their start values: {', '.join(resolved.start_inputs)}",
            flush=True,
        )


#: ``simulate(control, progress)``: the run, returning its CoSimResult
Simulate = Callable[[RunControl, Callable[[int, int], None] | None], object]


class CosimRun:
    """One co-simulation from the command line, into the folder ``args.output``.

    Parameters
    ----------
    args : argparse.Namespace
        The subcommand's flags (output, format, figures, timeout, progress).
    title : str
        The metadata's title.
    split : callable, optional
        ``split(metadata) -> [write(folder) -> Path, ...]``: takes parts out of the metadata
        (changing it) that go into files of their own (the adaptive run's trials).
    rows : int, optional
        The rows the run is expected to record (None: unknown, many). With ``--format csv``
        and rows enough for the file to be written while the run steps (two blocks or more),
        a :class:`orchestration.output.tables.CsvStream` is started; 0 never starts one.
    kind : str
        The output folder's kind in its marker (``run`` or ``adaptive``).
    """

    def __init__(
        self,
        args: argparse.Namespace,
        title: str,
        split=None,
        rows: int | None = 0,
        kind: str = "run",
    ) -> None:
        self.args, self.title, self.split, self.rows, self.kind = args, title, split, rows, kind
        self.out = Path(args.output)
        self.folder: OutputFolder | None = None
        self.painters: list = []  # processes that draw the figures, forked before the run
        # the CsvStream that writes results.csv while the run steps
        self.stream: CsvStream | None = None
        self.workers: list = []  # every helper process started (the stream's and the painters)
        self.units: dict[str, str] | None = None  # the columns' units, for the streamed header
        #: prints the run's first lines once its folder is taken (a refused folder: one line only)
        self.announcement: Callable[[], None] | None = None

    def run(self, simulate: Simulate, progress_format: str | None = None):
        """Run ``simulate`` and write its results.

        Returns ``(result, written, failed, control, writing)``: the CoSimResult (maybe
        partial), the files written, the CoSimError if the run failed, and the RunControls of
        the run and of the writing (for :func:`report`).
        """
        self._start_helpers()
        try:
            with OutputFolder(self.out, self.kind) as folder:  # checked and locked before any step
                self.folder = folder
                if self.announcement is not None:
                    self.announcement()
                try:
                    return self._run_in(folder, simulate, progress_format)
                finally:  # before an unfinished folder is removed
                    self._end_helpers()
        finally:  # the folder could not be taken
            self._end_helpers()

    def _run_in(self, folder: OutputFolder, simulate: Simulate, progress_format: str | None):
        from orchestration.errors import CoSimError

        if self.stream is not None and folder.path is not None:
            self.stream.start(folder.path / "results.csv", self.units)
        control = RunControl(timeout=self.args.timeout, on_hang=self._on_hang)
        control.check_output = self._check_room
        resume_collection()  # the FMUs' instantiation and the steps as without the pause
        try:
            with warnings.catch_warnings(record=True) as caught, control:
                warnings.simplefilter("always")
                with ProgressBar(show=self.args.progress, bar_format=progress_format) as bar:
                    result = simulate(control, self._progress(control, bar.callback))
            for w in caught:
                print(f"robocosim: warning: {w.message}", file=sys.stderr)
            failed = None
        except CoSimError as exc:
            result, failed = exc.result, exc
        # a signal while the results are written is answered once they are complete
        with RunControl(grace=math.inf, on_hang=self._abandon) as writing:
            written = self.finish(result, figures=True)
        return result, written, failed, control, writing

    def _check_room(self, rows: int, columns: int) -> None:
        """Refuse a run whose results file would not fit where it goes (before its first step)."""
        from orchestration.durable import check_free_space

        per_value = 25 if self.args.format == "csv" else 8  # a float as text and a comma
        check_free_space(self.out, rows * columns * per_value, f"the results ({rows} rows)")

    def _end_helpers(self) -> None:
        """End the helpers not handed to :func:`write_results` (the run raised, or hangs)."""
        for w in self._take_painters():
            w.close()
        if (stream := self._take_stream()) is not None:
            stream.close()

    def _start_helpers(self) -> None:
        """Fork, before the run, the processes that write its outputs while it steps: the CSV
        writer, fed the rows recorded so far, and the painters, which warm up matplotlib on the
        idle core and draw the figures when the results are there."""
        from orchestration.output.tables import STREAM_ROWS, CsvStream

        if self.args.format == "csv" and (self.rows is None or self.rows >= STREAM_ROWS):
            self.stream = CsvStream()
            self.workers += [self.stream.worker] if self.stream.worker else []
        if not self.args.no_figures:
            from orchestration.paper.figures import start_painters

            self.painters = start_painters()
            self.workers += self.painters

    def _progress(self, control: RunControl, bar: Callable[[int, int], None] | None):
        """The run's progress callback: the bar, and about a hundred times a run the rows
        recorded so far to the CSV writer (when the master offers them as a view)."""
        stream = self.stream
        if stream is None:
            return bar
        last = [0]

        def progress(done: int, total: int) -> None:
            if bar is not None:
                bar(done, total)
            if 100 * (done - last[0]) >= total and control.rows is not None:
                last[0] = done
                stream.poll(control.rows())

        return progress

    def _take_painters(self) -> list:
        painters, self.painters = self.painters, []
        return painters

    def _take_stream(self):
        stream, self.stream = self.stream, None
        return stream

    def finish(self, result, figures: bool) -> list[Path]:
        """Write ``result`` into the new folder and make it the output folder; the files as
        they are named there."""
        try:
            return self._finish(result, figures)
        except OSError as exc:  # a full disk, say: the message names the folder and the file
            raise RuntimeError(
                f"the results could not be written to {self.out}/: {exc.strerror or exc} "
                f"({self._shown(exc.filename)}); nothing was kept"
            ) from None

    def _shown(self, filename) -> str:
        """A file of the private folder as it is named in the output folder."""
        if not filename or self.folder is None or self.folder.path is None:
            return str(filename or "a file")
        try:
            return str(self.out / Path(filename).relative_to(self.folder.path))
        except ValueError:
            return str(filename)

    def _finish(self, result, figures: bool) -> list[Path]:
        args, folder = self.args, self.folder
        if folder is None or folder.path is None:
            raise RuntimeError(f"{self.out}: the run's output folder is not open")
        meta = dict(result.metadata, title=self.title)
        extra = self.split(meta) if self.split is not None else []
        written = write_results(
            result.signals,
            folder.path,
            meta,
            figures=figures and not args.no_figures,
            fmt=args.format,
            figure_format=args.figure_format,
            shown_as=self.out,
            painters=self._take_painters(),
            stream=self._take_stream(),
        )
        new = folder.path
        written += [write(new) for write in extra]
        folder.commit()
        return [self.out / p.relative_to(new) for p in written]

    def _on_hang(self, ctl: RunControl) -> None:  # the watchdog's thread: an FMU call hangs
        self._end_helpers()  # no figures, and the table written here
        partial = ctl.partial() if ctl.partial is not None else None
        if partial is not None:
            t = partial.signals["time"][-1] if len(partial.signals) else None
            partial.metadata["interrupted"] = {
                "reason": ctl.reason,
                "time_s": t,
                "signal": ctl.signum,
                "hung": True,
            }
            partial.metadata["error"] = f"{ctl.reason}; an FMU call did not return"
            try:
                self.finish(partial, figures=False)  # no plotting outside the main thread
            except RuntimeError as exc:  # the results kept elsewhere, or a full disk
                print(f"robocosim: {exc}", file=sys.stderr, flush=True)
        for d in ctl.unzip_dirs():
            shutil.rmtree(d, ignore_errors=True)
        if self.folder is not None:
            self.folder.release()
        print(
            f"robocosim: {ctl.reason}, but an FMU call did not return within "
            f"{ctl.grace:g} s: ended; kept {len(partial.signals) if partial else 0} rows "
            f"in {self.out}/",
            file=sys.stderr,
            flush=True,
        )

    def _abandon(self, ctl: RunControl) -> None:  # a second signal while the results are written
        for w in self.workers:  # nothing writes into the folder once it is removed
            w.kill()
        if self.folder is not None:
            self.folder.release()


def report(out: Path, result, failed, control: RunControl, writing: RunControl) -> int | None:
    """The lines on stderr of a run that was stopped or failed, and its exit status; None for a
    run that finished."""
    if control.reason is not None or writing.reason is not None:
        stop = control if control.reason is not None else writing
        rows = len(result.signals)
        when = (
            f" at t = {result.signals['time'][-1]:g} s"
            if rows and stop is control
            else " while the results were written (they are complete)"
        )
        print(f"robocosim: {stop.reason}{when}; kept {rows} rows in {out}/", file=sys.stderr)
        return stop.exit_status
    if failed is None:
        return None
    print(f"robocosim: run failed: {failed}", file=sys.stderr)
    if len(result.signals):
        print(
            f"kept {len(result.signals)} rows up to t = {result.signals['time'][-1]:g} s in {out}/",
            file=sys.stderr,
        )
    else:
        print(
            f"no rows were kept (the run failed before its first recorded point); "
            f"metadata in {out}/",
            file=sys.stderr,
        )
    return 1
