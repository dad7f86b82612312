"""What a co-simulation returns: the recorded signals and the run's metadata."""

from __future__ import annotations

import platform
from dataclasses import dataclass, field

import numpy as np


@dataclass
class CoSimResult:
    """Recorded signals (structured array, ``time`` first) and metadata."""

    signals: np.ndarray
    metadata: dict = field(default_factory=dict)
    error: str | None = None


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    import fmpy

    from orchestration import __version__

    try:  # from the metadata: importing pythonfmu would cost more than the run of a short system
        pythonfmu = version("pythonfmu")
    except PackageNotFoundError:
        pythonfmu = "not installed"
    return {
        "robocosim": __version__,
        "fmpy": fmpy.__version__,
        "pythonfmu": pythonfmu,
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
