"""The recording of a run: one row per communication point in a structured array, in memory or,
for large runs, streamed to an unnamed temporary file; checked against the available memory and
disk before the run starts."""

from __future__ import annotations

import os
import shutil
import tempfile
from typing import IO, Any

import numpy as np

from orchestration.cosim.session import RunStop
from orchestration.errors import InputError
from orchestration.system.model import ResolvedSystem

#: the result field's dtype of each FMI 2.0 type (a String field's width is set at the end)
FIELD_DTYPES = {"Real": "f8", "Integer": "i4", "Enumeration": "i4", "Boolean": "?", "String": "U"}


def value_types(resolved: ResolvedSystem, read_names: dict, columns: list[str]):
    """(all_real, real positions per instance (None: all Real), FMI type per column)."""
    infos = resolved.infos
    real_pos = {}
    for n in infos:
        types = [infos[n].variables[v].type for v in read_names[n]]
        real_pos[n] = (
            None
            if all(t == "Real" for t in types)
            else [j for j, t in enumerate(types) if t == "Real"]
        )
    col_types = ["Real"] + [
        infos[c.split(".", 1)[0]].variables[c.split(".", 1)[1]].type for c in columns[1:]
    ]
    return all(p is None for p in real_pos.values()), real_pos, col_types


def structured(rows, columns: list[str], col_types: list[str]) -> np.ndarray:
    """A structured array with a field of each column's type from ``rows`` (an object array or a
    list of rows of Python values); a String field is as wide as its longest value."""
    data = np.array(rows, dtype=object).reshape(len(rows), len(columns))
    fields = []
    for j, (c, t) in enumerate(zip(columns, col_types)):
        dt = FIELD_DTYPES[t]
        if dt == "U":
            dt = f"U{max([1] + [len(x) for x in data[:, j]])}"
        fields.append((c, dt))
    out = np.empty(len(rows), dtype=np.dtype(fields))
    for j, c in enumerate(columns):
        out[c] = data[:, j].tolist()
    return out


_structured = structured  # the name orchestration.output.tables imports


def rows_to_signals(rows: list, columns: list[str], col_types: list[str], all_real: bool):
    """The structured array of a list of rows (the adaptive run's recording)."""
    if all_real:
        data = np.array(rows, dtype=float).reshape(len(rows), len(columns))
        return np.ascontiguousarray(data).view(np.dtype([(c, "f8") for c in columns])).reshape(-1)
    return structured(rows, columns, col_types)


#: a recording larger than this is streamed to a temporary file in chunks of _CHUNK_ROWS rows;
#: its result is a read-only memory map of that file (memory stays bounded)
STREAM_BYTES = 512 * 1024**2


_CHUNK_ROWS = 16384


#: the longest String value a recording takes, in characters: a String field is as wide as its
#: longest value in every row (4 bytes a character), so one long value multiplies the result
MAX_STRING_CHARS = 65536


def check_string_lengths(vals: list, strings: list[int], columns: list[str], first: bool) -> None:
    """Refuse a String value of the row ``vals`` (at the positions ``strings``) longer than
    :data:`MAX_STRING_CHARS`: :class:`InputError` at the ``first`` row (before any step),
    :class:`RunStop` later (the rows so far are kept)."""
    for j in strings:
        if len(vals[j]) > MAX_STRING_CHARS:
            raise (InputError if first else RunStop)(
                f"String output '{columns[j]}' is {len(vals[j])} characters long at t = "
                f"{vals[0]!r} s, more than the {MAX_STRING_CHARS} a recording takes; leave it "
                f"out with --record 'instance.variable' patterns"
            )


class Recording:
    """The recorded rows: one preallocated array, or, for a large all-Real recording, a buffer of
    ``_CHUNK_ROWS`` rows written to an unnamed temporary file whenever it is full.

    String columns are sized by their values: at the first row (before the first step) and
    whenever a value is longer than before, the whole recording at those widths is checked
    against the memory (:meth:`_size_strings`)."""

    def __init__(
        self, n_rows: int, columns: list[str], col_types: list[str], all_real: bool
    ) -> None:
        self.columns, self.col_types, self.all_real = columns, col_types, all_real
        self.width = width = len(columns)
        self.stream = all_real and n_rows * width * 8 > STREAM_BYTES
        check_recording_fits(n_rows, width, all_real, on_disk=self.stream)
        self.n_rows = n_rows
        self.strings = [j for j, t in enumerate(col_types) if t == "String"]
        self.widths: list[int] | None = None  # of the String columns, from the values so far
        self.cap = _CHUNK_ROWS if self.stream else n_rows + 1  # + 1: never full in memory
        rows = _CHUNK_ROWS if self.stream else n_rows
        self.data = (
            np.full((rows, width), np.nan) if all_real else np.empty((rows, width), dtype=object)
        )
        self.file = tempfile.TemporaryFile(prefix="robocosim_rec_") if self.stream else None
        self.off = 0  # rows already in the file
        # the buffer as doubles, for rows copied from ctypes buffers (all Real; else None)
        self.flat: Any = (
            memoryview(self.data).cast("B").cast("d")  # type: ignore[arg-type]  # ndarray: a buffer
            if all_real
            else None
        )

    def put(self, r: int, vals: list) -> None:
        """Row ``r`` (counted from the start of the run)."""
        if self.strings:
            self._size_strings(r, vals)
        self.data[r - self.off] = vals
        if r + 1 - self.off == self.cap:
            self.flush(r + 1)

    def _size_strings(self, r: int, vals: list) -> None:
        """Refuse a String value longer than :data:`MAX_STRING_CHARS`, or String columns as wide
        as the longest values so far that would not fit in memory: :class:`InputError` at the
        first row (before any step), :class:`RunStop` later (the rows so far are kept)."""
        widths = [len(vals[j]) for j in self.strings]
        if self.widths is not None and all(w <= o for w, o in zip(widths, self.widths)):
            return
        check_string_lengths(vals, self.strings, self.columns, r == 0)
        before = self._row_bytes(self.widths) if self.widths is not None else 0
        self.widths = [max(w, o) for w, o in zip(widths, self.widths or widths)]
        j, w = max(zip(self.strings, widths), key=lambda jw: jw[1])
        where = f"String output '{self.columns[j]}' is {w} characters long at t = {vals[0]!r} s"
        advice = (
            f"{where}: leave it out with --record 'instance.variable' patterns, or keep every "
            f"K-th row with --decimation K"
        )
        now = self._row_bytes(self.widths)
        if r == 0:
            per_value = -(-now // self.width)
            check_recording_fits(self.n_rows, self.width, False, per_value=per_value, advice=advice)
            return
        # what is still to come: the rows not yet recorded, and every row's fields widened
        rest = (self.n_rows - r) * before + self.n_rows * (now - before)
        have = available_memory()
        if have is not None and rest > MEMORY_SHARE * have:
            raise RunStop(
                f"the rest of the recording needs {_bytes(rest)}, more than "
                f"{MEMORY_SHARE:.0%} of the {_bytes(have)} of memory available; {advice}"
            )

    def _row_bytes(self, widths: list[int]) -> int:
        """Bytes a row takes with String fields ``widths`` characters wide: a reference and a
        small object a value, each String 4 bytes a character in the result and its value as a
        Python str while recording."""
        return 16 * self.width + sum(5 * x + 49 for x in widths)

    def put_buffers(self, r: int, t: float, segments) -> None:
        """Row ``r`` at time ``t`` copied buffer to buffer: ``segments`` are (first column, end
        column, memoryview of doubles) (all Real only)."""
        base = (r - self.off) * self.width
        flat = self.flat
        flat[base] = t
        for a, b, view in segments:
            flat[base + a : base + b] = view
        if r + 1 - self.off == self.cap:
            self.flush(r + 1)

    def flush(self, rows: int) -> int:
        """Write the buffer's first ``rows - off`` rows to the file; return the new offset."""
        n = rows - self.off
        file = self._file()
        file.write(memoryview(self.data[:n]).cast("B"))  # type: ignore[arg-type]  # a buffer
        file.flush()  # on disk before the offset moves: partial() reads the file directly
        self.data[:n] = np.nan
        self.off = rows
        return rows

    def _file(self) -> IO[bytes]:
        """The file of a streamed recording."""
        if self.file is None:
            raise RuntimeError("the recording is in memory: it has no file")
        return self.file

    def _dtype(self) -> np.dtype:
        return np.dtype([(c, "f8") for c in self.columns])

    def signals(self, rows: int) -> np.ndarray:
        if not self.stream:
            if self.all_real:
                return np.ascontiguousarray(self.data[:rows]).view(self._dtype()).reshape(-1)
            return structured(self.data[:rows], self.columns, self.col_types)
        if rows > self.off:
            self.flush(rows)
        file = self._file()
        file.flush()
        if rows == 0:
            return np.empty(0, dtype=self._dtype())
        return np.memmap(file, dtype=self._dtype(), mode="r", shape=(rows,))

    def partial(self) -> np.ndarray:
        """The rows recorded so far (those with a time), while the run may still be going on."""
        times = self.data[:, 0]
        done = (
            ~np.isnan(times.astype(float))
            if self.all_real
            else np.array([v is not None for v in times], dtype=bool)
        )
        in_buffer = int(np.argmin(done)) if not done.all() else len(done)
        if not self.stream:
            return self.signals(in_buffer)
        file = self._file()
        head = np.fromfile(
            file.name if isinstance(file.name, str) else f"/proc/self/fd/{file.fileno()}",
            dtype=self._dtype(),
            count=self.off,
        )
        tail = np.ascontiguousarray(self.data[:in_buffer]).view(self._dtype()).reshape(-1)
        return np.concatenate([head, tail])


#: the share of the available memory a recording may take
MEMORY_SHARE = 0.8


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux: MemAvailable), None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


#: the way out of a recording that does not fit, for a co-simulation
RECORD_LESS = (
    "record less: --decimation K keeps every K-th row, "
    "--record 'instance.variable' patterns keep fewer columns"
)


def check_recording_fits(
    rows: int,
    columns: int,
    all_real: bool = True,
    on_disk: bool = False,
    per_value: int | None = None,
    advice: str = RECORD_LESS,
) -> None:
    """Refuse, before anything runs, a recording larger than :data:`MEMORY_SHARE` of the available
    memory (or, ``on_disk``, of the free space of the temporary folder), with one line naming its
    size and the way out (``advice``). ``per_value``: bytes a value costs (default 8 for floats,
    16 for a reference and a small object)."""
    if per_value is None:
        per_value = 8 if all_real else 16
    need = rows * columns * per_value
    if on_disk:
        have: int | None
        try:
            have, where = (
                shutil.disk_usage(tempfile.gettempdir()).free,
                f"free space in {tempfile.gettempdir()}",
            )
        except OSError:
            return
    else:
        have, where = available_memory(), "memory available"
    if have is not None and need > MEMORY_SHARE * have:
        raise InputError(
            f"the recording needs {_bytes(need)} ({rows} rows x {columns} columns), "
            f"more than {MEMORY_SHARE:.0%} of the {_bytes(have)} of {where}; {advice}"
        )


def _bytes(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} PB"
