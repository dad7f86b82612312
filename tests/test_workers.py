"""Workers forked ahead of their work (orchestration.output.workers) and the CSV written while a
run steps (orchestration.output.tables.CsvStream): the work done, its failures reported, a worker
gone replaced by the caller, nothing left running."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from orchestration.output.tables import _CHUNK, CsvStream, write_csv
from orchestration.output.workers import Worker


def _write(path: str, text: str) -> None:
    Path(path).write_text(text)


def _collect(path: str, messages) -> None:
    Path(path).write_bytes(b"|".join(messages))


def _raise(text: str) -> None:
    raise ValueError(text)


def _sleep_a_little() -> None:
    time.sleep(0.3)


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


class _Alarm:
    """Fail, rather than hang, when the block takes longer than ``seconds``."""

    def __init__(self, seconds: int) -> None:
        self.seconds = seconds

    def __enter__(self):
        def fail(signum, frame):
            raise TimeoutError(f"still waiting after {self.seconds} s")

        self.old = signal.signal(signal.SIGALRM, fail)
        signal.alarm(self.seconds)

    def __exit__(self, *exc):
        signal.alarm(0)
        signal.signal(signal.SIGALRM, self.old)


def test_a_worker_does_its_job_and_is_reaped(tmp_path):
    w = Worker(_sleep_a_little)
    pid = w.pid
    assert w.submit(_write, str(tmp_path / "out.txt"), "done")
    assert w.wait() == ""
    assert (tmp_path / "out.txt").read_text() == "done"
    assert _gone(pid)


def test_a_job_that_raises_is_reported_with_its_text():
    w = Worker()
    assert w.submit(_raise, "cannot do this")
    assert w.wait() == "ValueError: cannot do this"


def test_a_killed_worker_is_reported_as_gone(tmp_path):
    w = Worker(_sleep_a_little)
    os.kill(w.pid, signal.SIGKILL)
    time.sleep(0.2)
    sent = w.submit(_write, str(tmp_path / "out.txt"), "done")
    assert w.wait() is None  # the caller does the job itself
    assert not sent or not (tmp_path / "out.txt").exists()


def test_a_worker_ignores_the_signals_the_run_answers(tmp_path):
    w = Worker(_sleep_a_little)
    time.sleep(0.1)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        os.kill(w.pid, sig)
    assert w.submit(_write, str(tmp_path / "out.txt"), "done")
    assert w.wait() == ""
    assert (tmp_path / "out.txt").read_text() == "done"


def test_an_unused_worker_is_ended_by_close():
    w = Worker(_sleep_a_little)
    pid = w.pid
    w.close()
    assert _gone(pid)
    w.close()  # twice is harmless


def test_a_streaming_job_ends_while_a_later_worker_lives(tmp_path):
    """A later worker must not hold the earlier one's pipe open (its job would never end)."""
    first = Worker()
    later = Worker(_sleep_a_little)
    try:
        assert first.submit(_collect, str(tmp_path / "msgs"), stream=True)
        assert first.send(b"a") and first.send(b"bc")
        with _Alarm(10):
            assert first.wait() == ""
        assert (tmp_path / "msgs").read_bytes() == b"a|bc"
    finally:
        later.close()


def test_a_worker_leaves_when_its_parent_dies():
    code = (
        "import os, time\n"
        "from orchestration.output.workers import Worker\n"
        "w = Worker(lambda: time.sleep(0.2))\n"
        "print(w.pid, flush=True)\n"
        "os._exit(0)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    pid = int(out.stdout.split()[0])
    deadline = time.monotonic() + 10
    while not _gone(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _gone(pid)


def _rows(n: int, width: int = 5, nan_at: int | None = None) -> np.ndarray:
    rng = np.random.default_rng(1)
    data = rng.standard_normal((n, width)) * 10.0 ** rng.integers(-8, 8, (n, width))
    data[:, 0] = np.arange(n) * 1e-3
    if nan_at is not None:
        data[nan_at, 2] = np.nan
    names = ["time"] + [f"x.v{i}" for i in range(1, width)]
    return np.ascontiguousarray(data).view([(c, "f8") for c in names]).reshape(-1)


def _stream(rows: np.ndarray, path: Path, polls: int = 7) -> Path | None:
    """Feed ``rows`` in as a run would (growing views), then finish."""
    s = CsvStream()
    s.start(path)
    for k in range(1, polls + 1):
        s.poll(rows[: len(rows) * k // polls])
    return s.finish(rows, path)


@pytest.mark.parametrize("nan_at", [None, 9000])
def test_the_streamed_csv_is_byte_for_byte_write_csv(tmp_path, nan_at):
    rows = _rows(3 * _CHUNK + 123, nan_at=nan_at)
    assert _stream(rows, tmp_path / "results.csv") == tmp_path / "results.csv"
    write_csv(rows, tmp_path / "direct.csv")
    assert (tmp_path / "results.csv").read_bytes() == (tmp_path / "direct.csv").read_bytes()


def test_rows_changed_after_they_were_sent_are_not_trusted(tmp_path):
    rows = _rows(3 * _CHUNK)
    s = CsvStream()
    s.start(tmp_path / "results.csv")
    s.poll(rows[: 2 * _CHUNK])
    final = rows.copy()
    final["x.v1"][5] += 1.0  # e.g. a row rewritten after a rollback
    assert s.finish(final, tmp_path / "results.csv") is None  # the caller writes the table


def test_a_killed_writer_leaves_the_table_to_the_caller(tmp_path):
    rows = _rows(3 * _CHUNK)
    s = CsvStream()
    s.start(tmp_path / "results.csv")
    s.poll(rows[:_CHUNK])
    os.kill(s.worker.pid, signal.SIGKILL)
    time.sleep(0.2)
    s.poll(rows[: 2 * _CHUNK])
    assert s.finish(rows, tmp_path / "results.csv") is None


def test_other_than_float_columns_are_not_streamed(tmp_path):
    rows = np.zeros(2 * _CHUNK, dtype=[("time", "f8"), ("x.n", "i4")])
    s = CsvStream()
    s.start(tmp_path / "results.csv")
    s.poll(rows)
    assert s.worker is None  # ended at once
    assert s.finish(rows, tmp_path / "results.csv") is None
