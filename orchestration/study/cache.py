"""The study's resumable cache of finished runs (:class:`Cache`): ``<run_id>.json`` and its
``.npz``, each entry with the SHA-256 of its content; damaged, edited or older entries are
run again after one note."""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import sys
from fractions import Fraction
from pathlib import Path
from typing import Callable

import numpy as np

#: the layout of a cache entry (entries of another are run again): 2 carries a checksum of its
#: content; 3 rows without the columns of a study kind whose metrics do not apply
CACHE_FORMAT = 3


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, Fraction):
        return str(x)
    if isinstance(x, Path):
        return str(x)
    return x


def _no_nan(x):
    """NaN and inf -> None, for standard JSON."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _no_nan(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_no_nan(v) for v in x]
    return x


class _OldEntry(Exception):
    """A cache entry of an earlier format (its format as args[0]: None without a checksum)."""


class _Mismatch(Exception):
    """A cache entry whose content does not match its checksum (edited or damaged)."""


def _checksum(body: dict) -> str:
    """SHA-256 of a cache entry's content (everything but the checksum), as canonical JSON."""
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _read_entry(j: Path, z: Path) -> tuple[dict, dict]:
    """(result, arrays) of a cache entry; raises _OldEntry for an entry of an earlier format,
    _Mismatch (with the entry's task) if its JSON or ``.npz`` does not match its checksum, and
    another exception if it is unreadable."""
    data = json.loads(j.read_text())
    if not isinstance(data, dict) or data.get("format") != CACHE_FORMAT:
        raise _OldEntry(data.get("format") if isinstance(data, dict) else None)
    body = {k: v for k, v in data.items() if k != "checksum"}
    raw = z.read_bytes() if data["npz"] else b""
    if data.get("checksum") != _checksum(body) or (
        data["npz"] and hashlib.sha256(raw).hexdigest() != data.get("npz_sha256")
    ):
        raise _Mismatch(data.get("task"))
    result = data["result"]
    if not isinstance(result, dict) or not isinstance(result.get("row", {}), (dict, type(None))):
        raise ValueError("no result object")
    arrays = {}
    if data["npz"]:
        with np.load(io.BytesIO(raw), allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    return result, arrays


def _task_label(task) -> str:
    """The run a cache entry's task describes, for a note."""
    if not isinstance(task, dict):
        return "an unknown run"
    params = task.get("params") or {}
    tail = f", {_params_label(params)}" if isinstance(params, dict) and params else ""
    if task.get("kind") == "monolithic":
        return f"the monolithic reference{tail}"
    return f"{task.get('scheme')}, k = {task.get('extrapolation')}, H = {task.get('step')} s{tail}"


class Cache:
    """Finished runs in ``folder``: ``<run_id>.json`` (row) and ``<run_id>.npz`` (signals).

    ``note`` receives a one-line message when an entry is damaged or does not match its checksum
    (the entry is then removed and the run counts as not cached), and one for all entries of an
    earlier format (run again)."""

    def __init__(self, folder: Path, note: Callable[[str], None] | None = None) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.note = note or (lambda text: print(text, file=sys.stderr, flush=True))
        self._old_noted = False

    def get(self, run_id: str, need_compare: bool = False) -> dict | None:
        """The cached result of ``run_id`` with its ``plot`` and ``compare`` signals, or None
        (not cached, damaged, edited, of an earlier format, or without the compared signals
        ``need_compare`` asks for)."""
        entry = self._load(run_id)
        if entry is None:
            return None
        result, arrays = entry
        plot = {k[5:]: v for k, v in arrays.items() if k.startswith("plot:")}
        compare = {k[8:]: v for k, v in arrays.items() if k.startswith("compare:")} or None
        if need_compare and compare is None and _status(result) == "stable":
            return None
        return dict(result, plot=plot, compare=compare)

    def _load(self, run_id: str) -> tuple[dict, dict] | None:
        """(result, arrays) of the entry ``run_id``, or None: missing, or after the note of an
        entry of an earlier format, or of a damaged or edited one (then removed)."""
        j, z = self.folder / f"{run_id}.json", self.folder / f"{run_id}.npz"
        if not j.exists():
            return None
        try:
            return _read_entry(j, z)
        except _OldEntry as exc:
            if not self._old_noted:
                self._old_noted = True
                old = "without checksums" if exc.args[0] is None else f"format {exc.args[0]}"
                self.note(
                    f"robocosim: note: the cache {self.folder} holds entries of an earlier "
                    f"robocosim ({old}; this one writes format {CACHE_FORMAT}): running them again"
                )
            return None
        except _Mismatch as exc:
            self.note(
                f"robocosim: note: cache entry {self.folder / run_id}.* "
                f"({_task_label(exc.args[0])}) is damaged or edited (its content does not "
                f"match its checksum): running it again"
            )
        except Exception as exc:  # noqa: BLE001 - truncated zip, bad JSON, missing keys, ...
            what = str(exc).strip().splitlines()
            self.note(
                f"robocosim: note: cache entry {self.folder / run_id}.* is damaged "
                f"({type(exc).__name__}{': ' + what[0] if what else ''}): running it again"
            )
        for f in (j, z):
            f.unlink(missing_ok=True)
        return None

    def put(self, run_id: str, result: dict, description: dict) -> None:
        if result.get("transient"):
            return  # the environment's failure, not a property of the configuration
        keep = {k: v for k, v in result.items() if k not in ("plot", "compare")}
        arrays = {f"plot:{k}": v for k, v in (result.get("plot") or {}).items()}
        arrays.update({f"compare:{k}": v for k, v in (result.get("compare") or {}).items()})
        tmp = self.folder / f"{run_id}.tmp{os.getpid()}"
        npz_sha = None
        if arrays:
            buf = io.BytesIO()
            np.savez(buf, **arrays)
            npz_sha = hashlib.sha256(buf.getvalue()).hexdigest()
            tmp.write_bytes(buf.getvalue())
            os.replace(tmp, self.folder / f"{run_id}.npz")
        body = {
            "format": CACHE_FORMAT,
            "result": _jsonable(keep),
            "task": _jsonable(description),
            "npz": bool(arrays),
            "npz_sha256": npz_sha,
        }
        body = json.loads(json.dumps(body))  # as read back (tuples as lists, ...)
        tmp.write_text(json.dumps(dict(body, checksum=_checksum(body)), indent=1))
        os.replace(tmp, self.folder / f"{run_id}.json")


def _params_label(params: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in params.items())


def _status(result: dict) -> str:
    row = result.get("row")
    if row is None:
        return "stable" if not result.get("error") else "failed"
    return row["status"]
