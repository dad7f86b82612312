"""Result figures in the spirit of the paper's Figs. 7-12 (PNG, headless Agg backend).

Matplotlib is imported when figures are drawn, not with this module: ``robocosim run`` looks up
:data:`REQUIRED` here to decide whether the columns allow figures at all.
"""

from __future__ import annotations

import pathlib
from typing import Callable

import numpy as np

__all__ = ["write_figures"]

DPI = 120
MM = 1e3  # m -> mm

# Fields each figure needs (the time axis is checked for every figure).
REQUIRED: dict[str, tuple[str, ...]] = {
    "path.png": ("controller.x_d", "controller.y_d", "plant.x_D", "plant.y_D"),
    "force.png": ("plant.F_n", "controller.F_d", "controller.e_F"),
    "surface.png": ("plant.z_s", "plant.z_D", "plant.penetration"),
    "normal_deviation.png": ("controller.delta",),
    "control_components.png": tuple(f"controller.U_{k}{i}" for k in ("PD", "comp", "lambda", "robust")
                                    for i in (1, 2, 3)),
    "errors.png": ("controller.e_x", "controller.e_y", "controller.e_F"),
    "weights.png": ("controller.W_tau_norm", "controller.W_n_norm"),
    "joint_moments.png": ("controller.u1", "controller.u2", "controller.u3"),
}


class _Signals:
    """Field access returning float arrays with non-finite values replaced by NaN (plot gaps)."""

    def __init__(self, signals: np.ndarray) -> None:
        self._s = signals

    def __call__(self, name: str, scale: float = 1.0) -> np.ndarray:
        y = np.asarray(self._s[name], dtype=float) * scale
        return np.where(np.isfinite(y), y, np.nan)


def _line(ax, t: np.ndarray, y: np.ndarray, label: str, desired: bool = False) -> None:
    ax.plot(t, y, "--" if desired else "-", label=label, lw=1.2)


def _finish(ax, ylabel: str, xlabel: str = "time [s]") -> None:
    if ax.get_shared_x_axes().get_siblings(ax) != [ax] and not ax.get_subplotspec().is_last_row():
        xlabel = ""  # shared time axis: label only the bottom row
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if len(ax.get_lines()) > 1:
        ax.legend(loc="best", fontsize="small")


def _path(fig, t, s) -> None:
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(s("controller.x_d"), s("controller.y_d"), "--", label="desired")
    ax1.plot(s("plant.x_D"), s("plant.y_D"), "-", label="realised")
    ax1.set_aspect("equal", adjustable="datalim")
    _finish(ax1, "y [m]", "x [m]")
    _line(ax2, t, s("controller.x_d"), "x_d", True)
    _line(ax2, t, s("plant.x_D"), "x_D")
    _line(ax2, t, s("controller.y_d"), "y_d", True)
    _line(ax2, t, s("plant.y_D"), "y_D")
    _finish(ax2, "position [m]")


def _force(fig, t, s) -> None:
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    _line(ax1, t, s("controller.F_d"), "F_d (desired)", True)
    _line(ax1, t, s("plant.F_n"), "F_n (measured)")
    _finish(ax1, "normal force [N]")
    _line(ax2, t, s("controller.e_F"), "e_F")
    _finish(ax2, "force error e_F [N]")


def _surface(fig, t, s) -> None:
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    z_s = s("plant.z_s")
    finite = z_s[np.isfinite(z_s)]
    z0 = finite[0] if finite.size else 0.0
    _line(ax1, t, (z_s - z0) * MM, "z_s (surface)", True)
    _line(ax1, t, (s("plant.z_D") - z0) * MM, "z_D (tool)")
    _finish(ax1, "height rel. to initial z_s [mm]")
    _line(ax2, t, s("plant.penetration", MM), "penetration")
    _finish(ax2, "deformation [mm]")


def _normal_deviation(fig, t, s) -> None:
    ax = fig.subplots()
    _line(ax, t, s("controller.delta", MM), "delta")
    _finish(ax, "normal deviation delta [mm]")


def _control_components(fig, t, s) -> None:
    axes = fig.subplots(4, 2, sharex=True)
    rows = (("PD", "PD"), ("comp", "compensation"), ("lambda", "interaction-force comp."),
            ("robust", "robust"))
    for (key, name), (ax_t, ax_n) in zip(rows, axes):
        _line(ax_t, t, s(f"controller.U_{key}1"), f"U_{key}1")
        _line(ax_t, t, s(f"controller.U_{key}2"), f"U_{key}2")
        _finish(ax_t, f"{name} [N]")
        _line(ax_n, t, s(f"controller.U_{key}3"), f"U_{key}3")
        _finish(ax_n, f"{name} [N]")
    axes[0, 0].set_title("tangential")
    axes[0, 1].set_title("normal")


def _errors(fig, t, s) -> None:
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    _line(ax1, t, s("controller.e_x", MM), "e_x")
    _line(ax1, t, s("controller.e_y", MM), "e_y")
    _finish(ax1, "tangential error [mm]")
    _line(ax2, t, s("controller.e_F"), "e_F")
    _finish(ax2, "force error e_F [N]")


def _weights(fig, t, s) -> None:
    ax = fig.subplots()
    _line(ax, t, s("controller.W_tau_norm"), "||W_tau||")
    _line(ax, t, s("controller.W_n_norm"), "||W_n||")
    _finish(ax, "weight norm [-]")


def _joint_moments(fig, t, s) -> None:
    ax = fig.subplots()
    for i in (1, 2, 3):
        _line(ax, t, s(f"controller.u{i}"), f"u{i}")
    _finish(ax, "joint moment [N m]")


_FIGURES: dict[str, tuple[Callable, tuple[float, float]]] = {
    "path.png": (_path, (11, 5)),
    "force.png": (_force, (8, 6)),
    "surface.png": (_surface, (8, 6)),
    "normal_deviation.png": (_normal_deviation, (8, 4)),
    "control_components.png": (_control_components, (11, 10)),
    "errors.png": (_errors, (8, 6)),
    "weights.png": (_weights, (8, 4)),
    "joint_moments.png": (_joint_moments, (8, 4)),
}


def write_figures(signals: np.ndarray, out_dir: str | pathlib.Path,
                  title: str = "") -> list[pathlib.Path]:
    """Write the result figures as PNG files.

    Parameters
    ----------
    signals : numpy.ndarray
        Structured array of results: field ``time`` (s) and fields
        ``plant.<name>`` / ``controller.<name>`` in SI units.
    out_dir : str or pathlib.Path
        Output directory; created if missing.
    title : str, optional
        Suptitle of every figure (none if empty).

    Returns
    -------
    list of pathlib.Path
        The written files, in the order ``path.png``, ``force.png``,
        ``surface.png``, ``normal_deviation.png``, ``control_components.png``,
        ``errors.png``, ``weights.png``, ``joint_moments.png``.

    Raises
    ------
    KeyError
        If a field a figure needs is missing (checked before anything is written).

    Notes
    -----
    Non-finite values (e.g. a diverged run) are left out of the plots.
    """
    names = set(signals.dtype.names or ())
    for fname, fields in REQUIRED.items():
        for field in ("time",) + fields:
            if field not in names:
                raise KeyError(f"field {field!r} needed for figure {fname!r} is missing "
                               f"from the signals")
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = _Signals(signals)
    t = s("time")
    written: list[pathlib.Path] = []
    for fname, (draw, size) in _FIGURES.items():
        fig = plt.figure(figsize=size, dpi=DPI, layout="constrained")
        try:
            draw(fig, t, s)
            if title:
                fig.suptitle(title)
            path = out / fname
            fig.savefig(path, dpi=DPI)
        finally:
            plt.close(fig)
        written.append(path)
    return written
