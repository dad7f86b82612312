"""Result files: ``results.csv`` (the default), ``results.npz`` (NumPy, always available) or
``results.parquet`` (needs pyarrow), and reading any of them back as the structured array they
were written from, bit for bit.

All-float CSVs (the common case) are written through orjson, which prints every double in the
shortest text that reads back as the same double; measured on the default 80 s run (80 001 rows x
52 columns) it takes a fifth of the time of ``np.savetxt(fmt="%.17g")`` and of a vectorised NumPy
formatter. Without orjson the same values go through Python's ``repr`` (exact too, slower).
"""

from __future__ import annotations

import json
import zlib
from pathlib import Path

import numpy as np

from orchestration.errors import FormatUnavailable

FORMATS = ("csv", "npz", "parquet")


_CHUNK = 8192  # rows per orjson call, and per block a CsvStream is sent

#: the fewest rows worth a CsvStream (fewer are written at the end in a few milliseconds)
STREAM_ROWS = 2 * _CHUNK


def _write_float_rows(f, data: np.ndarray) -> None:
    """A 2-D float64 array as CSV lines into the binary file ``f``, each value in its shortest
    round-trip text, block by block (no second copy of the whole text)."""
    try:
        import orjson
    except ImportError:
        orjson = None  # type: ignore[assignment]  # optional: the repr path below
    for i in range(0, len(data), _CHUNK):
        block = np.ascontiguousarray(data[i : i + _CHUNK])
        if orjson is None or not np.isfinite(block).all():
            # JSON has no nan/inf (orjson writes null): such blocks go through repr
            f.write("".join([",".join(map(repr, row)) + "\n" for row in block.tolist()]).encode())
            continue
        text = orjson.dumps(block, option=orjson.OPT_SERIALIZE_NUMPY)
        f.write(text[2:-2].replace(b"],[", b"\n"))
        f.write(b"\n")


def header(names, units: dict[str, str] | None = None) -> list[str]:
    """The CSV header of the columns ``names``: each name, with `` [unit]`` after it when
    ``units`` gives it one (``time [s]``, ``plant.F_n [N]``)."""
    units = units or {}
    return [f"{n} [{units[n]}]" if units.get(n) else n for n in names]


def _strip_unit(column: str) -> str:
    """A header's column name without its `` [unit]`` (a file without units: as it is)."""
    name, sep, unit = column.rpartition(" [")
    return name if sep and unit.endswith("]") and name else column


def _names(signals: np.ndarray) -> tuple[str, ...]:
    """The field names of the structured array ``signals``."""
    names = signals.dtype.names
    if names is None:
        raise TypeError("signals must be a structured array (one field per column)")
    return names


def write_csv(signals: np.ndarray, path: Path, units: dict[str, str] | None = None) -> Path:
    """``signals`` as CSV, each column in its field's type: floats in their shortest round-trip
    digits (``repr``'s), integers as integers, booleans as 0/1, strings quoted (the csv module's
    quoting, so commas and quotes inside survive); a header line of the field names, each with
    its unit from ``units`` (:func:`header`)."""
    names = _names(signals)
    if all(signals.dtype[n].kind == "f" for n in names):
        data = (
            np.column_stack([signals[n].astype(np.float64) for n in names])
            if len(signals)
            else np.empty((0, len(names)))
        )
        with open(path, "wb") as f:
            f.write((",".join(header(names, units)) + "\n").encode())
            _write_float_rows(f, data)
        return path
    import csv

    columns = [
        signals[n].astype(np.uint8) if signals.dtype[n].kind == "b" else signals[n] for n in names
    ]
    with open(path, "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerow(header(names, units))
        # QUOTE_NONNUMERIC quotes exactly the str values; tolist() gives Python float/int/str
        csv.writer(f, quoting=csv.QUOTE_NONNUMERIC, lineterminator="\n").writerows(
            zip(*[c.tolist() for c in columns])
        )
    return path


def _csv_from_blocks(path: str, columns: list[str], blocks) -> None:
    """The worker's side of :class:`CsvStream`: the header ``columns``, then each block of rows
    (float64 bytes, ``len(columns)`` a row) as :func:`write_csv` writes it."""
    with open(path, "wb") as f:
        f.write((",".join(columns) + "\n").encode())
        for block in blocks:
            _write_float_rows(f, np.frombuffer(block, dtype=np.float64).reshape(-1, len(columns)))


class CsvStream:
    """``results.csv`` written while the run steps: a worker process (forked now, Linux only)
    is fed the rows recorded so far in blocks of ``_CHUNK`` rows, so the file is nearly complete
    when the run ends. The file is byte for byte what :func:`write_csv` writes; only all-float
    results are streamed. :meth:`finish` checks the rows sent against the final result (a
    checksum per block) and returns None when it cannot stand for it (rows changed, the worker
    gone or failed, other columns): the caller then writes the table itself."""

    def __init__(self) -> None:
        from orchestration.output.workers import Worker, forking

        self.worker = Worker() if forking() else None
        self.sent = 0  # rows sent
        self.names: tuple[str, ...] | None = None  # their columns
        self.sums: list[int] = []  # a checksum of each block sent
        self.path: Path | None = None
        self.units: dict[str, str] | None = None  # of the header's columns

    def start(self, path: Path, units: dict[str, str] | None = None) -> None:
        """Write into ``path`` (the run's new folder exists), the columns' ``units`` in the
        header (a column not in it: none)."""
        self.path, self.units = path, units

    def poll(self, rows: np.ndarray) -> None:
        """Send the complete blocks of ``rows`` (the rows recorded so far) not sent yet."""
        if self.worker is None or self.path is None or len(rows) - self.sent < _CHUNK:
            return
        if self.sent == 0:
            self.names = rows.dtype.names
            job = (_csv_from_blocks, str(self.path), header(self.names or (), self.units))
            if not _all_f8(rows) or not self.worker.submit(*job, stream=True):
                self.close()
                return
        while len(rows) - self.sent >= _CHUNK:
            if not self._send(rows[self.sent : self.sent + _CHUNK]):
                self.close()
                return

    def _send(self, block: np.ndarray) -> bool:
        data = block.tobytes()
        self.sums.append(zlib.crc32(data))
        self.sent += len(block)
        return self.worker is not None and self.worker.send(data)

    def finish(
        self, signals: np.ndarray, path: Path, units: dict[str, str] | None = None
    ) -> Path | None:
        """Send the rest of ``signals`` (the final result), wait for the file; ``path`` if it
        is complete, else None (nothing streamed, or it, or its header of ``units``, does not
        match)."""
        if self.worker is None or self.sent == 0 or path != self.path:
            self.close()
            return None
        names = _names(signals)
        if header(names, units) != header(names, self.units):
            self.close()
            return None
        ok = signals.dtype.names == self.names and _all_f8(signals) and len(signals) >= self.sent
        ok = ok and all(
            zlib.crc32(signals[i * _CHUNK : (i + 1) * _CHUNK].tobytes()) == crc
            for i, crc in enumerate(self.sums)
        )
        if not ok:
            self.close()
            return None
        rest = signals[self.sent :]
        sent = not len(rest) or self.worker.send(rest.tobytes())
        report = self.worker.wait()
        self.worker = None
        return path if sent and report == "" else None

    def close(self) -> None:
        """End the worker without using its file (the caller writes the table)."""
        if self.worker is not None:
            self.worker.close()
            self.worker = None


def _all_f8(rows: np.ndarray) -> bool:
    """Whether ``rows`` are packed float64 fields in order (their bytes are the CSV's values)."""
    dt = rows.dtype
    return (
        dt.names is not None
        and dt.fields is not None
        and rows.flags.c_contiguous
        and [(dt.fields[n][0], dt.fields[n][1]) for n in dt.names]
        == [(np.dtype(np.float64), 8 * i) for i in range(len(dt.names))]
        and dt.itemsize == 8 * len(dt.names)
    )


def _require_pyarrow():
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        raise FormatUnavailable(
            "--format parquet needs the package 'pyarrow' (pip install "
            "pyarrow), or use --format npz"
        ) from None
    return pyarrow


def check_format(fmt: str) -> None:
    """Raise :class:`FormatUnavailable` now (before a run) if ``fmt`` cannot be written."""
    if fmt not in FORMATS:
        raise FormatUnavailable(f"unknown output format {fmt!r} (csv, npz or parquet)")
    if fmt == "parquet":
        _require_pyarrow()


def write_table(
    signals: np.ndarray, out_dir: Path, fmt: str = "csv", units: dict[str, str] | None = None
) -> Path:
    """``signals`` into ``out_dir`` as ``results.<fmt>``: ``csv`` (the ``units`` in its header),
    ``npz`` (one array per column, named as the column; strings as NumPy unicode) or
    ``parquet`` (one column each); the units of npz and parquet are in ``metadata.json``."""
    check_format(fmt)
    path = out_dir / f"results.{fmt}"
    for other in FORMATS:  # a previous run's results in another format would be read instead
        if other != fmt:
            (out_dir / f"results.{other}").unlink(missing_ok=True)
    if fmt == "csv":
        return write_csv(signals, path, units)
    if fmt == "npz":
        with open(path, "wb") as f:  # np.savez would append .npz to a str name
            np.savez(f, **{n: signals[n] for n in _names(signals)})  # type: ignore[arg-type]
        return path
    pa = _require_pyarrow()
    table = pa.table(
        {
            n: signals[n] if signals.dtype[n].kind != "O" else signals[n].tolist()
            for n in _names(signals)
        }
    )
    import pyarrow.parquet as pq

    pq.write_table(table, path)
    return path


def results_file(out_dir: Path) -> Path:
    """The results file of ``out_dir``: ``results.csv``, ``.npz`` or ``.parquet``."""
    for fmt in FORMATS:
        path = Path(out_dir) / f"results.{fmt}"
        if path.is_file():
            return path
    raise FileNotFoundError(f"no results.csv, results.npz or results.parquet in {out_dir}")


def read_results(out_dir: Path) -> np.ndarray:
    """The results of the run folder ``out_dir`` (whichever of ``results.csv``, ``.npz``,
    ``.parquet`` is there), or of the results file ``out_dir`` itself, back as the structured
    array they were written from, each field of the type ``metadata.json`` (beside the file)
    records for its column (all float64 without that record)."""
    from orchestration.cosim.recorder import FIELD_DTYPES

    path, meta = _results_and_metadata(Path(out_dir))
    kinds = meta.get("column_types") or {}
    if path.suffix == ".npz":
        with np.load(path) as z:
            columns = {n: z[n] for n in z.files}
        names = list(columns)
    elif path.suffix == ".parquet":
        import pyarrow.parquet as pq

        table = pq.read_table(path)
        names = table.column_names
        columns = {n: table.column(n).to_numpy(zero_copy_only=False) for n in names}
    else:
        return _read_csv(path, kinds)
    types = [kinds.get(n, "Real") for n in names]
    assert set(types) <= set(FIELD_DTYPES)
    arrays = [
        np.asarray(columns[n]).astype(str)
        if t == "String"
        else np.asarray(columns[n]).astype(FIELD_DTYPES[t])
        for n, t in zip(names, types)
    ]
    out = np.empty(
        len(arrays[0]) if arrays else 0,
        dtype=np.dtype([(n, a.dtype) for n, a in zip(names, arrays)]),
    )
    for n, a in zip(names, arrays):
        out[n] = a
    return out


def _results_and_metadata(given: Path) -> tuple[Path, dict]:
    """The results file of the folder or file ``given``, and the metadata beside it ({} if
    there is none)."""
    out_dir = given.parent if given.is_file() else given
    meta_path = out_dir / "metadata.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    if given.is_file():
        return given, meta
    if "results_file" in meta:
        return out_dir / meta["results_file"], meta
    return results_file(out_dir), meta


def _read_csv(path: Path, kinds: dict) -> np.ndarray:
    import csv

    from orchestration.cosim.recorder import FIELD_DTYPES, _structured
    from orchestration.fmi.types import PYTHON as parse

    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    names, rows = [_strip_unit(c) for c in rows[0]], rows[1:]
    types = [kinds.get(n, "Real") for n in names]
    assert set(types) <= set(FIELD_DTYPES)
    return _structured([[parse[t](x) for t, x in zip(types, r)] for r in rows], names, types)
