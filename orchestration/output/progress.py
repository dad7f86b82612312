"""The one progress bar of the project (tqdm): of a co-simulation's steps, and of a study's runs.

It draws on ``stream`` (default sys.stderr), and only when that is a terminal unless asked
(``show=True``; the command line's ``--progress``); ``show=False`` never draws. A bar that does not
draw costs nothing: tqdm is not even imported, and :attr:`ProgressBar.callback` is None, so that the
master skips its calls.
"""

from __future__ import annotations

import sys
from functools import cache
from typing import Callable, TextIO

__all__ = ["ProgressBar", "draws"]


@cache
def _bar_class():
    from tqdm import tqdm

    class Bar(tqdm):
        # no monitor thread: runs are watched by RunControl's watchdog and forked into workers;
        # the bar is refreshed by its own updates (at most every ``mininterval`` seconds)
        monitor_interval = 0

    return Bar


def draws(stream: TextIO | None = None, show: bool | None = None) -> bool:
    """Whether a bar on ``stream`` (default sys.stderr) is drawn: ``show``, or if None, whether
    the stream is a terminal."""
    if show is not None:
        return bool(show)
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return bool(isatty is not None and isatty())


class ProgressBar:
    """A progress bar (use ``with``, or call :meth:`close`).

    Parameters
    ----------
    total : int
        Units expected (a co-simulation's master sets its own total in :meth:`__call__`; more
        can be added with :meth:`add`).
    unit : str
        What is counted, e.g. "steps" or "runs".
    stream : file, optional
        Where to draw (default sys.stderr).
    show : bool, optional
        Draw (True), do not (False), or only on a terminal (None, the default).
    bar_format : str, optional
        tqdm's ``bar_format`` (default: tqdm's, with the rate in ``unit``/s).
    """

    def __init__(
        self,
        total: int = 0,
        unit: str = "steps",
        stream: TextIO | None = None,
        show: bool | None = None,
        bar_format: str | None = None,
    ) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.enabled = draws(self.stream, show)
        self.bar = None
        if self.enabled:
            self.bar = _bar_class()(
                total=total,
                unit=f" {unit}",
                file=self.stream,
                bar_format=bar_format,
                dynamic_ncols=True,
                mininterval=0.1,
                leave=True,
            )

    @property
    def callback(self) -> Callable[[int, int], None] | None:
        """The master's ``progress(done, total)`` argument: this bar, or None if it does not
        draw."""
        return self if self.enabled else None

    def __call__(self, done: int, total: int) -> None:
        """``done`` of ``total`` units are done (the master's progress callback)."""
        if self.bar is None:
            return
        if self.bar.total != total:
            self.bar.total = total
        self.bar.update(done - self.bar.n)

    def add(self, n: int) -> None:
        """``n`` more units are expected."""
        if self.bar is not None:
            self.bar.total += n
            self.bar.refresh()

    def advance(self, n: int = 1, postfix: str | None = None) -> None:
        """``n`` units are done; ``postfix`` replaces the text after the bar."""
        if self.bar is None:
            return
        if postfix is not None:
            self.bar.set_postfix_str(postfix, refresh=False)
        self.bar.update(n)
        if self.bar.n >= self.bar.total:
            self.bar.refresh()  # the last state, whatever the refresh interval

    def close(self) -> None:
        """Draw the last state and end the line (once)."""
        if self.bar is not None:
            self.bar.close()

    def __enter__(self) -> "ProgressBar":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
