"""Tests for orchestration.figures.write_figures."""

from __future__ import annotations

import numpy as np
import pytest

from orchestration.figures import REQUIRED, write_figures

FILES = ["path.png", "force.png", "surface.png", "normal_deviation.png",
         "control_components.png", "errors.png", "weights.png", "joint_moments.png"]


def _fields() -> list[str]:
    names: list[str] = []
    for fields in REQUIRED.values():
        names += [f for f in fields if f not in names]
    return ["time"] + names


def _signals(drop: str | None = None, n: int = 200) -> np.ndarray:
    names = [f for f in _fields() if f != drop]
    out = np.zeros(n, dtype=np.dtype([(f, "f8") for f in names]))
    t = np.linspace(0.0, 10.0, n)
    out["time"] = t
    for k, f in enumerate(names[1:], start=1):
        out[f] = 0.01 * k * np.sin(0.5 * k * t) + 0.001 * k
    if "controller.x_d" in names:
        out["controller.x_d"] = 0.4 + 0.1 * np.cos(0.6 * t)
        out["controller.y_d"] = 0.1 * np.sin(0.6 * t)
        out["plant.x_D"] = out["controller.x_d"] + 0.002 * np.sin(3 * t)
        out["plant.y_D"] = out["controller.y_d"] + 0.002 * np.cos(3 * t)
    if "controller.F_d" in names:
        out["controller.F_d"] = 10.0
    out["plant.F_n"] = 10.0 + np.sin(2 * t)
    out["plant.z_s"] = 0.2 + 0.005 * np.sin(t)
    out["plant.z_D"] = out["plant.z_s"] - 0.001
    out["plant.penetration"] = 0.001
    return out


def test_writes_all_figures(tmp_path):
    out_dir = tmp_path / "figs"
    paths = write_figures(_signals(), out_dir, title="synthetic run")
    assert paths == [out_dir / f for f in FILES]
    for p in paths:
        assert p.is_file()
        data = p.read_bytes()
        assert data.startswith(b"\x89PNG")
        assert len(data) > 5000, p.name


def test_missing_field_raises(tmp_path):
    with pytest.raises(KeyError, match="controller.F_d") as info:
        write_figures(_signals(drop="controller.F_d"), tmp_path)
    assert "force.png" in str(info.value)
    assert not list(tmp_path.iterdir())


def test_non_finite_values_plot(tmp_path):
    sig = _signals()
    sig["plant.F_n"][50:120] = np.nan
    sig["plant.F_n"][150:] = np.inf
    sig["controller.delta"][:] = np.nan
    paths = write_figures(sig, tmp_path)
    assert [p.name for p in paths] == FILES
    assert all(p.read_bytes().startswith(b"\x89PNG") for p in paths)
