"""Result files: the CSV's exact round trip (bit for bit), npz and parquet, --format and the
printed sizes."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from orchestration.output.tables import read_results, write_csv, write_table


def _hard_values() -> np.ndarray:
    rng = np.random.default_rng(7)
    bits = rng.integers(0, 2**64, 20000, dtype=np.uint64).view(np.float64)
    special = [
        0.1,
        1 / 3,
        -0.0,
        0.0,
        5e-324,
        2.2250738585072014e-308,
        1.7976931348623157e308,
        1e22,
        1e16,
        1e17,
        9.999999999999999e16,
        1e-7,
        1e-4,
        1e-5,
        0.30000000000000004,
        0.001,
        -99.5,
        123456789012345678.0,
    ]
    scaled = rng.standard_normal(20000) * 10.0 ** rng.integers(-30, 30, 20000)
    x = np.concatenate([bits, special, scaled])
    return x[np.isfinite(x)]


def _table(columns: dict[str, np.ndarray]) -> np.ndarray:
    n = len(next(iter(columns.values())))
    out = np.empty(n, dtype=[(k, v.dtype) for k, v in columns.items()])
    for k, v in columns.items():
        out[k] = v
    return out


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and np.array_equal(a.view(np.uint64), b.view(np.uint64))


@pytest.mark.parametrize("without_orjson", [False, True])
def test_float_csv_reads_back_bit_for_bit(tmp_path, monkeypatch, without_orjson):
    if without_orjson:
        monkeypatch.setitem(sys.modules, "orjson", None)  # import orjson raises ImportError
    x = _hard_values()
    n = len(x) // 3 * 3
    sig = _table({"time": x[:n:3].copy(), "a.x": x[1:n:3].copy(), "a.y": x[2:n:3].copy()})
    write_csv(sig, tmp_path / "results.csv")
    back = read_results(tmp_path)
    for name in sig.dtype.names:
        assert _same_bits(back[name], sig[name]), name
    # and by NumPy, as a user's notebook reads it
    data = np.genfromtxt(tmp_path / "results.csv", delimiter=",", names=True, deletechars="")
    assert _same_bits(data["a.y"], sig["a.y"])
    lines = (tmp_path / "results.csv").read_text().splitlines()
    assert lines[0] == "time,a.x,a.y" and len(lines) == n // 3 + 1


def test_non_finite_values_and_the_fallback_write_the_same_values(tmp_path, monkeypatch):
    sig = _table({"time": np.arange(20000.0), "v": np.linspace(-1, 1, 20000)})
    sig["v"][[3, 19000]] = [np.nan, -np.inf]
    sig["v"][19001] = np.inf
    write_csv(sig, tmp_path / "fast.csv")
    monkeypatch.setitem(sys.modules, "orjson", None)
    write_csv(sig, tmp_path / "slow.csv")
    fast, slow = (tmp_path / "fast.csv").read_text(), (tmp_path / "slow.csv").read_text()
    a, b = (
        [float(v) for line in text.splitlines()[1:] for v in line.split(",")]
        for text in (fast, slow)
    )
    assert np.array_equal(np.array(a), np.array(b), equal_nan=True)
    rows = fast.splitlines()
    assert rows[4] == "3.0,nan" and rows[19001] == "19000.0,-inf" and rows[19002] == "19001.0,inf"
    assert rows[1] == "0.0,-1.0"


def _typed() -> tuple[np.ndarray, dict]:
    sig = _table(
        {
            "time": np.array([0.0, 0.5, 1.0]),
            "c.count": np.array([1, -2, 3], "i4"),
            "c.on": np.array([True, False, True]),
            "c.text": np.array(["a", 'b, "q"', ""], "U6"),
            "c.x": np.array([0.1, np.nan, -5e-324]),
        }
    )
    types = {
        "time": "Real",
        "c.count": "Integer",
        "c.on": "Boolean",
        "c.text": "String",
        "c.x": "Real",
    }
    return sig, types


@pytest.mark.parametrize("fmt", ["csv", "npz", "parquet"])
def test_every_format_reads_back_as_written(tmp_path, fmt):
    if fmt == "parquet":
        pytest.importorskip("pyarrow")
    sig, types = _typed()
    (tmp_path / "metadata.json").write_text(json.dumps({"column_types": types}))
    path = write_table(sig, tmp_path, fmt)
    assert path.name == f"results.{fmt}"
    back = read_results(tmp_path)
    assert back.dtype.names == sig.dtype.names
    for name in sig.dtype.names:
        if sig.dtype[name].kind == "f":
            assert _same_bits(back[name], sig[name]), name
        else:
            assert np.array_equal(back[name], sig[name]), name


def _run(*args, env_path=None):
    import os

    env = dict(os.environ)
    if env_path:
        env["PYTHONPATH"] = str(env_path) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run(
        [sys.executable, "-m", "orchestration", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )


@pytest.mark.slow
def test_run_writes_npz_and_prints_the_sizes(tmp_path, built_fmus):
    fmu_dir = next(iter(built_fmus.values())).parent
    out = tmp_path / "res"
    r = _run(
        "run",
        "--stop-time",
        "0.05",
        "--fmu-dir",
        str(fmu_dir),
        "--output",
        str(out),
        "--format",
        "npz",
        "--figure-format",
        "svg",
    )
    assert r.returncode == 0, r.stderr
    assert (out / "results.npz").is_file() and not (out / "results.csv").exists()
    size = (out / "results.npz").stat().st_size
    (line,) = [ln for ln in r.stdout.splitlines() if ln.startswith("outputs in ")]
    assert f"results.npz {size / 1000:.1f} kB" in line and "metadata.json" in line
    assert "9 figures (svg)" in line
    assert len(list((out / "figures").glob("*.svg"))) == 9
    back = read_results(out)
    assert len(back) == 51 and back["time"][-1] == 0.05
    assert json.loads((out / "metadata.json").read_text())["results_file"] == "results.npz"
    # the same folder again as CSV: the npz of the run before goes
    r = _run(
        "run",
        "--stop-time",
        "0.02",
        "--fmu-dir",
        str(fmu_dir),
        "--output",
        str(out),
        "--no-figures",
    )
    assert r.returncode == 0, r.stderr
    assert not (out / "results.npz").exists() and len(read_results(out)) == 21


def test_parquet_without_pyarrow_is_one_line_naming_it(tmp_path, built_fmus):
    fake = tmp_path / "site"
    (fake / "pyarrow").mkdir(parents=True)
    (fake / "pyarrow" / "__init__.py").write_text("raise ImportError('no pyarrow here')\n")
    fmu_dir = next(iter(built_fmus.values())).parent
    r = _run(
        "run",
        "--stop-time",
        "0.05",
        "--fmu-dir",
        str(fmu_dir),
        "--output",
        str(tmp_path / "res"),
        "--format",
        "parquet",
        env_path=fake,
    )
    assert r.returncode == 2
    assert "pyarrow" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "res").exists()  # refused before the run


@pytest.mark.slow
def test_the_csv_written_while_the_run_steps_is_write_csvs(tmp_path, built_fmus):
    """``run`` streams results.csv during the run: byte for byte what write_csv writes of the
    same rows (those of an npz run)."""
    from pathlib import Path

    fmu_dir = str(Path(built_fmus["RobotPlant"]).parent)
    for fmt in ("csv", "npz"):
        r = subprocess.run(
            [sys.executable, "-m", "orchestration", "run", "--stop-time", "20", "--no-figures"]
            + ["--fmu-dir", fmu_dir, "--format", fmt, "--output", str(tmp_path / fmt)],
            capture_output=True,
            text=True,
        )
        assert r.returncode == 0, r.stderr
    units = json.loads((tmp_path / "npz" / "metadata.json").read_text())["units"]
    write_csv(read_results(tmp_path / "npz"), tmp_path / "direct.csv", units)
    streamed = (tmp_path / "csv" / "results.csv").read_bytes()
    assert streamed.count(b"\n") == 20002  # header + 20 001 rows: more than two blocks streamed
    assert streamed == (tmp_path / "direct.csv").read_bytes()
